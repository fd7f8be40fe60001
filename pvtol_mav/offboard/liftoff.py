"""Lift-off and ground contact: when the vehicle really left the ground, and when it is back on it in flight.

A real vehicle sits on the ground for seconds after arming (motor spool-up; ArduCopter's land detector lets go
~2.5 s after the first climb demand): the take-off reference must start at lift-off, not at arming. Lift-off is
a height ``height_m`` above where the vehicle stood when armed (the estimate, not a landed-state flag: PX4's and
ArduPilot's land detectors declare "in air" on thrust alone). Ground contact in flight is the autopilot's own
landed state (EXTENDED_SYS_STATE ON_GROUND) or a height far below the reference, held for ``hold_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

LANDED_ON_GROUND = 1


@dataclass
class Liftoff:
    height_m: float
    ground_up_m: float = 0.0
    lifted_at_s: float | None = None

    def update(self, t_s: float, up_m: float) -> bool:
        """True from the first sample ``height_m`` above the ground (and from then on)."""
        if self.lifted_at_s is None and up_m - self.ground_up_m >= self.height_m:
            self.lifted_at_s = t_s
        return self.lifted_at_s is not None


@dataclass
class GroundContact:
    """In flight: on the ground for ``hold_s`` by the autopilot's landed state, or below 20 % of a reference
    that is at least ``min_ref_m`` up."""

    hold_s: float
    min_ref_m: float = 0.1
    _since: float | None = None

    def update(self, t_s: float, up_m: float, ref_up_m: float, landed_state: int) -> bool:
        low = ref_up_m >= self.min_ref_m and up_m < 0.2 * ref_up_m
        on_ground = (landed_state == LANDED_ON_GROUND and ref_up_m >= self.min_ref_m) or low
        if not on_ground:
            self._since = None
            return False
        if self._since is None:
            self._since = t_s
        return t_s - self._since >= self.hold_s

    def reset(self) -> None:
        self._since = None
