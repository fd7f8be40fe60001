"""The take-off after lift-off: the reference re-planned from the vehicle when it runs ahead of it.

Measured on ArduCopter's SITL (its dataflash log beside the service's): after its spool-up the vehicle sits on
the ground while the thrust exceeds its weight, building upward speed without moving (the simulator holds it
until it would rise 1 mm in one physics step), then leaves at ~1.2 m/s — a leap, with the take-off ramp still
at a few cm/s. Tracking the ramp from there, the law's error starts at the leap's speed, and the vehicle passed
the take-off height by 8-9 cm — with half the altitude loop's gain, the thrust then being mapped as PX4's raw
command (``thrust_model_factor``): mapped linearly, as ArduPilot's thrust is, 2.1 cm; re-planned too, 0.9 cm
(one flight each, GUID_OPTIONS 8). :class:`TakeoffShaper` re-plans the rest of the take-off from the vehicle's
height and climb rate whenever it climbs faster than the reference by ``takeoff.replan_dv_m_s`` (the estimate
lags the leap: several re-plans follow one another while it catches up), to rest at the take-off height without
passing it (``control/replan.py``). Only where the law flies the altitude: where ArduCopter flies a climb rate
with its own altitude loop, a re-planned reference's climb rate is what it keeps flying (on its SITL the leap then
overshot 8.9 cm instead of 8.2; on the built-in SITL 7.9 instead of 3.4), and its own loop brings the leap back
to its target. Only low (below ``LOW_FRACTION`` of the take-off height) and a few times
(``MAX_REPLANS``): a reference re-planned from a vehicle that does not follow it (an autopilot flying a target
of its own) would follow the vehicle instead — seen on ArduCopter flying a climb rate, re-planned on every
tick: 42 cm past the take-off height.

With ``thrust`` a climb rate, ArduCopter integrates the demand into an altitude target of its own (through its
jerk-limited shaping) from the moment its land detector lets go (EXTENDED_SYS_STATE leaves ON_GROUND): the
spool-up's climb demand, held for the seconds the vehicle sits, puts that target tens of centimetres above the
vehicle at lift-off (0.44 m measured with 0.3 m/s, in its dataflash log's CTUN.DAlt), and ArduCopter flies there
whatever the service asks next. :class:`ClimbWindup` counts what was asked and not climbed, and the controller
takes it back after lift-off within ``takeoff.unwind_s`` (ArduCopter's jerk-limited shaping lets only part of a
fast take-back through: within 0.4 s its desired climb rate never went negative, and the take-off overshot 5.9 cm;
within 1 s, 4.3 cm; and the smaller the spool-up's demand, the less there is to take back: 0.27 m at 0.1 m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.mission import Mission

LOW_FRACTION = 0.5
MAX_REPLANS = 6
BRAKE_MARGIN = 1.25  # the deceleration asked beyond the one that stops at the take-off height: the estimate's lag
BRAKE_FRACTION = 0.3  # a leap braked at once when stopping it at the take-off height needs this much of decel_m_s2
BRAKE_END_M_S = 0.2  # braking ends below this climb rate [m/s] (or once a re-plan's deceleration stops it)
# no brake over a longer round trip [s]: the thrust floor reaches the vehicle that much late and its release too
# (at 250 ms each way a brake near the take-off height, the vehicle catching up with the ramp it lagged, held the
# floor 0.4 s and the vehicle then fell 1 m, the hover's altitude RMS 35 cm); the re-plans go on
BRAKE_RTT_MAX_S = 0.1


@dataclass
class TakeoffShaper:
    """When to re-plan the take-off. ``dv_m_s``: the climb rate above the reference's that calls for it [m/s];
    ``decel_m_s2``: the re-planned path's deceleration bound; ``min_gap_s``: between two re-plans [s]."""

    dv_m_s: float
    decel_m_s2: float
    min_gap_s: float = 0.05
    enabled: bool = True  # the law flies the altitude (not where the autopilot's own loop flies a climb rate)
    brake_max_m_s2: float = 8.0  # a leap's brake: the deceleration bound (the thrust floor's, or less)
    replans: int = 0
    braking: bool = False  # a leap is being braked
    brake_m_s2: float | None = None  # this tick's brake [m/s^2] (None: the law flies)
    round_trip_s: float = 0.0  # the link's round trip as measured (the loop's)
    _brake_v: float = 0.0  # the climb rate at the last braking tick [m/s]
    _last_s: float = -math.inf

    def ahead(self, t_s: float, v_up_m_s: float, ref_v_up_m_s: float) -> bool:
        """True when the vehicle climbs so much faster than the reference that the rest of the take-off should
        start from where it is (and counts it)."""
        if v_up_m_s - ref_v_up_m_s <= self.dv_m_s or t_s - self._last_s < self.min_gap_s:
            return False
        if self.replans >= MAX_REPLANS:
            return False
        self._last_s = t_s
        self.replans += 1
        return True

    def stop_decel(self, alt_m: float, st: PlaneState) -> float:
        """The deceleration [m/s^2] that stops the vehicle's climb at ``alt_m`` (inf: it is there, climbing)."""
        v, gap = st.v_up_m_s, alt_m - st.up_m
        if v <= 0.0:
            return 0.0
        return v * v / (2.0 * gap) if gap > 0.005 else math.inf

    def reshape(self, mission: Mission, t_m: float, st: PlaneState, ff: FeedForward) -> bool:
        """In the take-off at mission time ``t_m`` [s]: re-plan the mission's take-off from ``st`` if the vehicle
        runs ahead of the reference ``ff``; True if it did. A leap the re-planned take-off could not stop at the
        take-off height (``decel_m_s2``) is braked first (:attr:`brake_m_s2` set: the thrust's deceleration this
        tick, the law's output set aside), and re-planned from where the brake leaves it."""
        sc = mission.scaling
        self.brake_m_s2 = None
        if not self.enabled:
            return False
        alt = mission.spec.takeoff_alt_m
        need = self.stop_decel(alt, st)
        if self.braking:
            if st.v_up_m_s > BRAKE_END_M_S and need > BRAKE_FRACTION * self.decel_m_s2:
                # while the estimate still catches up with the leap (its climb rate rising) the need it gives is
                # short of the truth's: the full brake
                rising = st.v_up_m_s >= self._brake_v
                self._brake_v = st.v_up_m_s
                self.brake_m_s2 = self.brake_max_m_s2 if rising else min(self.brake_max_m_s2, BRAKE_MARGIN * need)
                return False
            self.braking = False
            mission.replan_takeoff(t_m, st.up_m, max(0.0, st.v_up_m_s), self.decel_m_s2)
            return True
        # braked: a leap no re-plan could stop at the take-off height, or, above the height where re-plans end (a
        # low take-off's leap is seen there), one that would need a good part of the re-plans' deceleration
        high = st.up_m > LOW_FRACTION * alt
        brake = need > self.decel_m_s2 or (high and need > BRAKE_FRACTION * self.decel_m_s2)
        brake = brake and self.round_trip_s <= BRAKE_RTT_MAX_S
        if high and not brake:
            return False
        if not self.ahead(st.t_s, st.v_up_m_s, float(ff.y_r_dot) * sc.length_m / sc.time_s):
            return False
        if brake:
            self.braking, self._brake_v = True, st.v_up_m_s
            self.brake_m_s2 = self.brake_max_m_s2
            return False
        mission.replan_takeoff(t_m, st.up_m, st.v_up_m_s, self.decel_m_s2)
        return True


@dataclass
class ClimbWindup:
    """Climb-rate meaning: what the autopilot's own altitude target ran ahead of the vehicle on the ground [m]."""

    unwind_s: float
    asked_m: float = 0.0  # climb demanded since the autopilot started integrating it
    rise0_m: float | None = None  # the height when it started
    ahead_m: float = 0.0  # still to take back, after lift-off

    def spooling(self, climb_m_s: float, dt_s: float, up_m: float, integrating: bool) -> None:
        """A spool-up tick: ``integrating``: the autopilot flies its altitude target now (its landed state left
        ON_GROUND, or it does not report one)."""
        if not integrating or dt_s <= 0:
            return
        if self.rise0_m is None:
            self.rise0_m = up_m
        self.asked_m += climb_m_s * dt_s

    def lifted(self, up_m: float) -> float:
        """At lift-off: what the autopilot's target is ahead of the vehicle [m], to be taken back."""
        risen = 0.0 if self.rise0_m is None else up_m - self.rise0_m
        self.ahead_m = max(0.0, self.asked_m - risen)
        self.asked_m, self.rise0_m = 0.0, None
        return self.ahead_m

    def take_back(self, dt_s: float) -> float:
        """The climb rate [m/s] to subtract from this tick's demand: the rest decays with ``unwind_s``."""
        if self.ahead_m <= 0.0 or dt_s <= 0:
            return 0.0
        step = self.ahead_m * min(1.0, dt_s / self.unwind_s)
        self.ahead_m -= step
        return step / dt_s
