"""Lift-off, ground contact and touchdown: when the vehicle really left the ground, when it is back on it in flight,
and when a landing has put it down.

A real vehicle sits on the ground for seconds after arming (motor spool-up; ArduCopter's land detector lets go
~2.5 s after the first climb demand): the take-off reference must start at lift-off, not at arming. Lift-off is
a height ``height_m`` above where the vehicle stood when armed (the estimate, not a landed-state flag: PX4's and
ArduPilot's land detectors declare "in air" on thrust alone). A lift-off again after a ground contact needs the
autopilot not to say ON_GROUND as well: a GPS-grade height (PX4 SIH's EKF2, 0.2 m std: the built-in's ``gps``
preset) that wanders up by the lift-off height on the vehicle still sitting is then not taken for one (seen: a
"lift-off" with the vehicle on the ground, a second contact, the flight landed). Real land detectors let go on the
thrust, before the vehicle leaves, so that never holds a real lift-off back; the first lift-off is left to the
estimate alone, as the take-off's leap handling is tuned to it (the built-in's land detector lets go only at 5 cm
true height: a leap's lift-off seen later, its hover 1.5 cm RMS instead of 1.0). Ground contact in flight is the
autopilot's own
landed state (EXTENDED_SYS_STATE ON_GROUND), or a height far below the reference held for ``hold_s``; a lift-off
again after it starts from where the vehicle sits, its collective ramping on from the hover's.
Touchdown, after the landing's reference has ended: the autopilot's ON_GROUND, or the estimate still (``Touchdown``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink.dialects.v20.common import MAV_LANDED_STATE_ON_GROUND

if TYPE_CHECKING:
    from pvtol_mav.link.samples import PositionSample

LANDED_ON_GROUND = MAV_LANDED_STATE_ON_GROUND
LEAP_CLIMB_M_S = 0.25  # ArduCopter (thrust meaning): a lift-off climbs this fast too (docs/guide/flight.md)
STILL_M_S = 0.1  # [m/s] slower than this vertically: still
LOW_M = 0.05  # [m] below this on the estimate: down
LOW_STILL_S = 0.5  # down and still this long: a touchdown
STILL_TOUCHDOWN_S = 1.5  # still this long at any height: a touchdown


@dataclass
class Liftoff:
    """``gated``: only while the autopilot's landed state is not ON_GROUND (a lift-off again after a contact)."""

    height_m: float
    ground_up_m: float = 0.0
    gated: bool = False
    min_climb_m_s: float = 0.0  # ... and climbing at least this fast (an estimate that creeps up is no lift-off)
    lifted_at_s: float | None = None

    def update(self, t_s: float, up_m: float, landed_state: int = 0, v_up_m_s: float = 0.0) -> bool:
        """True from the first sample ``height_m`` above the ground (``gated``: while the autopilot's
        ``landed_state`` is not ON_GROUND; 0: not reported; ``min_climb_m_s``: climbing ``v_up_m_s`` that
        fast), and from then on."""
        held = self.gated and landed_state == LANDED_ON_GROUND
        slow = self.min_climb_m_s > 0.0 and v_up_m_s < self.min_climb_m_s
        if self.lifted_at_s is None and up_m - self.ground_up_m >= self.height_m and not held and not slow:
            self.lifted_at_s = t_s
        return self.lifted_at_s is not None


@dataclass
class GroundContact:
    """In flight, the reference at least ``min_ref_m`` up: on the ground by the autopilot's landed state (at once:
    its land detector has held its verdict already, ~1 s on both autopilots, and PX4 disarms ``COM_DISARM_LAND``,
    2 s, after it), or below 20 % of the reference for ``hold_s``."""

    hold_s: float
    min_ref_m: float = 0.1
    _since: float | None = None

    def update(self, t_s: float, up_m: float, ref_up_m: float, landed_state: int) -> bool:
        if ref_up_m < self.min_ref_m:
            self._since = None
            return False
        if landed_state == LANDED_ON_GROUND:
            return True
        if up_m >= 0.2 * ref_up_m:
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


GROUND_WINDOW_S = 10.0  # [s] the height estimate watched on the ground before arming, at most this long
GROUND_MIN_S = 1.5  # [s] ... and at least this long for a verdict
GROUND_SMOOTH_S = 0.5  # [s] averaged over this, so that white noise (a tracker's 5 mm) is not counted
# a height estimate that moves this share of the take-off height on the ground: said (0.25 said it of 3 of 5 default
# 1 m flights on the built-in's gps preset, which flew well: a 1 m hover is ~4 std of its error off the ground)
GROUND_WANDER_SHARE = 0.4


@dataclass
class GroundWander:
    """How far the height estimate moves while the vehicle sits still, disarmed, before arming: its error then,
    the vehicle not moving. A GPS- or baro-grade height (PX4 SIH's EKF2 with its range aid off: 0.17-0.22 m std,
    correlated over ~3 s; the built-in's ``gps`` preset) moves tens of centimetres within seconds; a take-off
    to a height of that order is flown on it into the ground. ``verdict`` says so before arming, and what to
    change."""

    samples: list[tuple[float, float]] = field(default_factory=list)  # (t [s], up [m])

    def add(self, t_s: float, up_m: float) -> None:
        if self.samples and t_s <= self.samples[-1][0]:
            return
        self.samples.append((t_s, up_m))
        while self.samples and self.samples[0][0] < t_s - GROUND_WINDOW_S:
            self.samples.pop(0)

    def clear(self) -> None:
        self.samples.clear()

    def watch(self, pos: PositionSample, ready: bool) -> None:
        """A position sample on the ground before arming: watched once the autopilot's estimate is good (``ready``),
        not while it converges."""
        if ready:
            self.add(pos.t_boot_s, -pos.down_m)
        else:
            self.clear()

    def moved_m(self) -> tuple[float, float] | None:
        """The smoothed height's range [m] and the span watched [s] (None: too short a span)."""
        s = self.samples
        if len(s) < 3 or s[-1][0] - s[0][0] < GROUND_MIN_S:
            return None
        means, j, acc = [], 0, 0.0
        for i, (t, up) in enumerate(s):  # the mean of the last GROUND_SMOOTH_S at each sample
            acc += up
            while s[j][0] < t - GROUND_SMOOTH_S:
                acc -= s[j][1]
                j += 1
            if t - s[0][0] >= GROUND_SMOOTH_S:
                means.append(acc / (i - j + 1))
        if not means:
            return None
        return max(means) - min(means), s[-1][0] - s[0][0]

    def verdict(self, takeoff_alt_m: float) -> str | None:
        """What to say before arming when the height estimate moves too much for the take-off height (None:
        nothing to say)."""
        seen = self.moved_m()
        if seen is None or seen[0] < GROUND_WANDER_SHARE * takeoff_alt_m:
            return None
        moved, span = seen
        return (f"the height estimate moved {100 * moved:.0f} cm in {span:.1f} s with the vehicle sitting still: a "
                f"take-off to {100 * takeoff_alt_m:.0f} cm on it may touch the ground; take off higher "
                f"(mission.takeoff_alt_m) or give the autopilot a height that holds (a rangefinder height: PX4 "
                f"EKF2_HGT_REF 2, ArduPilot EK3_SRC1_POSZ 2; motion capture or vision)")  # fmt: skip
