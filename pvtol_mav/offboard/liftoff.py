"""Lift-off, ground contact and touchdown: when the vehicle really left the ground, when it is back on it in flight,
and when a landing has put it down.

A real vehicle sits on the ground for seconds after arming (motor spool-up; ArduCopter's land detector lets go
~2.5 s after the first climb demand): the take-off reference must start at lift-off, not at arming. Lift-off is
a height ``height_m`` above where the vehicle stood when armed (the estimate, not a landed-state flag: PX4's and
ArduPilot's land detectors declare "in air" on thrust alone). Ground contact in flight is the autopilot's own
landed state (EXTENDED_SYS_STATE ON_GROUND) or a height far below the reference, held for ``hold_s``.
Touchdown, after the landing's reference has ended: the autopilot's ON_GROUND, or the estimate still (``Touchdown``).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20.common import MAV_LANDED_STATE_ON_GROUND

LANDED_ON_GROUND = MAV_LANDED_STATE_ON_GROUND
STILL_M_S = 0.1  # [m/s] slower than this vertically: still
LOW_M = 0.05  # [m] below this on the estimate: down
LOW_STILL_S = 0.5  # down and still this long: a touchdown
STILL_TOUCHDOWN_S = 1.5  # still this long at any height: a touchdown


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


@dataclass
class Touchdown:
    """After the landing's reference has ended: the autopilot says ON_GROUND; or the estimate is below ``LOW_M``
    and still for ``LOW_STILL_S``; or still for ``STILL_TOUCHDOWN_S`` at any height (an estimate that reads high on
    the ground: PX4 SIH's 0.3-0.6 m with its range aid off). The flight's settle then confirms it."""

    _low_since: float | None = None
    _still_since: float | None = None

    def update(self, t_s: float, up_m: float, v_down_m_s: float, landed_state: int) -> bool:
        if landed_state == LANDED_ON_GROUND:
            return True
        if abs(v_down_m_s) >= STILL_M_S:
            self._low_since = self._still_since = None
            return False
        if self._still_since is None:
            self._still_since = t_s
        if up_m >= LOW_M:
            self._low_since = None
            return t_s - self._still_since >= STILL_TOUCHDOWN_S
        if self._low_since is None:
            self._low_since = t_s
        return t_s - self._low_since >= LOW_STILL_S
