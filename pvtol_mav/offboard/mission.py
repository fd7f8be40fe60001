"""The mission as references for the laws: take-off ramp, hover, a lateral trajectory, landing ramp.

Times are vehicle seconds from the start of the take-off; the references are built in SI and handed to the laws
in the chapter's normalised units (``x = -lat / L0``, ``y = up / L0``, ``t = t_s / T0``).
"""

from __future__ import annotations

from dataclasses import dataclass

from pvtol_mav.control.laws import roll_feedforward_scalar
from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.control.reference import Constant, Profile, Sinusoid, Step, Trajectory, Waypoints
from pvtol_mav.control.replan import FromState, Spliced, approach_duration
from pvtol_mav.model.units import Scaling
from pvtol_mav.offboard.spec import MissionSpec
from pvtol_mav.offboard.states import Phase

LAND_TARGET_M = -0.15  # the landing ramp aims below the ground, so that touchdown happens


@dataclass(frozen=True)
class MissionWindow:
    """One of the mission's phases and when it runs [mission s]."""

    name: Phase
    start_s: float
    end_s: float


class Mission:
    def __init__(self, spec: MissionSpec, scaling: Scaling) -> None:
        self.spec = spec
        self.scaling = scaling
        t = 0.0
        phases = [MissionWindow(Phase.TAKEOFF, t, t := t + spec.takeoff_ramp_s),
                  MissionWindow(Phase.HOVER, t, t := t + spec.hover_s)]  # fmt: skip
        if spec.trajectory != "none":
            phases.append(MissionWindow(Phase.TRAJECTORY, t, t := t + spec.trajectory_s))
        phases.append(MissionWindow(Phase.LAND, t, t := t + spec.land_ramp_s))
        self.phases = phases
        self.t_land_start = phases[-1].start_s
        self.final_lateral_m = self._final_lateral()
        self.trajectory = Trajectory(self._lateral(), self._altitude())

    def phase_at(self, t_s: float) -> Phase:
        for ph in self.phases:
            if t_s < ph.end_s:
                return ph.name
        return Phase.TOUCHDOWN

    def _final_lateral(self) -> float:
        s = self.spec
        if s.trajectory == "step":
            return s.step_m
        if s.trajectory == "waypoints":
            return s.waypoints[-1][1]
        return 0.0

    def _lateral(self) -> Profile:
        """The lateral reference, in normalised chapter units (x = -lat / L0)."""
        s, L0, T0 = self.spec, self.scaling.length_m, self.scaling.time_s
        t_traj = self.phases[1].end_s
        if s.trajectory == "step":
            if s.step_ramp_s > 0:
                return Waypoints((t_traj / T0, (t_traj + s.step_ramp_s) / T0), (0.0, -s.step_m / L0))
            return Step(0.0, -s.step_m / L0, t_traj / T0)
        if s.trajectory == "waypoints":
            times = (t_traj / T0, *((t_traj + w[0]) / T0 for w in s.waypoints))
            values = (0.0, *(-w[1] / L0 for w in s.waypoints))
            return Waypoints(times, values)
        if s.trajectory == "sinusoid":
            # whole periods within the trajectory phase, starting and ending at 0, faded in and out
            return Sinusoid(-s.sine_amplitude_m / L0, s.sine_period_s / T0, t_traj / T0,
                            t_stop=(t_traj + s.sine_whole_periods_s) / T0, fade=s.sine_fade_s / T0)  # fmt: skip
        return Constant(0.0)

    def _altitude(self) -> Profile:
        s, L0, T0 = self.spec, self.scaling.length_m, self.scaling.time_s
        t_land = self.t_land_start
        return Waypoints(
            (0.0, s.takeoff_ramp_s / T0, t_land / T0, (t_land + s.land_ramp_s) / T0),
            (0.0, s.takeoff_alt_m / L0, s.takeoff_alt_m / L0, LAND_TARGET_M / L0),
        )

    def replan_takeoff(self, t_s: float, up_m: float, v_up_m_s: float, max_decel_m_s2: float) -> float:
        """The rest of the take-off from the vehicle's height ``up_m`` [m] and climb rate ``v_up_m_s`` [m/s] at
        mission time ``t_s`` [s], to rest at the take-off height (``control/replan.py``); the mission after it is
        unchanged. Returns the mission time at which the vehicle is planned to be at rest there [s]."""
        s, L0, T0 = self.spec, self.scaling.length_m, self.scaling.time_s
        nominal = max(0.5, s.takeoff_ramp_s - t_s)
        dur = approach_duration(s.takeoff_alt_m - up_m, v_up_m_s, max_decel_m_s2, nominal)
        dur = max(0.05, min(dur, self.t_land_start - t_s))
        seg = FromState(t_s / T0, (t_s + dur) / T0, up_m / L0, v_up_m_s * T0 / L0, s.takeoff_alt_m / L0)
        # the segment holds the take-off height after its end, until the ramp it replaces is there too
        t_switch = max(t_s + dur, s.takeoff_ramp_s)
        self.trajectory = Trajectory(self.trajectory.lateral, Spliced(seg, self._altitude(), t_switch / T0))
        return t_s + dur

    def at(self, t_s: float) -> tuple[FeedForward, float, float]:
        """The laws' reference at mission time ``t_s`` [s], and the reference lateral and up positions [m]."""
        return reference_at(self.trajectory, t_s, self.scaling)

    def time_at_height(self, up_m: float) -> float:
        """The mission time [s] on the take-off ramp at which the reference is ``up_m`` high (0 at or below the
        ground, the ramp's end above the take-off height): where the mission starts when the vehicle lifts off
        at ``up_m``. The ramp rises monotonically, so bisection."""
        lo, hi = 0.0, self.spec.takeoff_ramp_s
        if up_m <= 0.0:
            return lo
        if up_m >= self.spec.takeoff_alt_m:
            return hi
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self.reference_si(mid)[1] < up_m:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def reference_si(self, t_s: float) -> tuple[float, float]:
        """(lateral [m], up [m]) of the reference at ``t_s``."""
        _, lat, up = self.at(t_s)
        return lat, up


def reference_at(traj: Trajectory, t_s: float, scaling: Scaling) -> tuple[FeedForward, float, float]:
    """A trajectory (normalised) at ``t_s`` [s]: the feed-forward as floats, and lateral and up [m]."""
    x, y = traj.at(float(t_s / scaling.time_s))
    phi_r, phi_r_dot, phi_r_ddot = roll_feedforward_scalar(x[2], x[3], x[4], y[2], y[3], y[4])
    ff = FeedForward(x[0], x[1], phi_r, phi_r_dot, phi_r_ddot, y[0], y[1], y[2])
    return ff, -x[0] * scaling.length_m, y[0] * scaling.length_m
