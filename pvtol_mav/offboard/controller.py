"""One control tick: plane state -> chapter state -> (u1, u2) -> setpoint, with pitch and yaw from the hold loops
or the pilot's sticks. No I/O and no clock: the flight calls it on each telemetry sample with the vehicle time."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pvtol_mav.control.estimators import DerivativeEstimator, FilteredDerivative, make_estimator
from pvtol_mav.control.gains import Gains
from pvtol_mav.control.pvtol import FeedForward, pvtol_control_scalar
from pvtol_mav.model.units import Scaling
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.setpoint import InnerLoopModel, Setpoint, build_setpoint, collective_for, quaternion
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.takeoff import ClimbWindup
from pvtol_mav.offboard.trim import Trim
from pvtol_mav.offboard.velbias import VelocityBias

G = 9.80665
STICKS_STALE_S = 1.0  # [vehicle s] sticks not heard of for this long read centred (a lost stream holds no pitch)


@dataclass
class Sticks:
    """The pilot's sticks as the autopilot reads them (``link/dialects/sticks.py``): pitch forward + (nose down),
    yaw right +, in [-1, 1]; ``t_s`` [vehicle s] when last heard of."""

    pitch: float = 0.0
    yaw: float = 0.0
    t_s: float = -math.inf


@dataclass(frozen=True)
class Tick:
    """What one tick computed, for the log and the report."""

    t_s: float
    state: PlaneState
    x: tuple[float, ...]  # the chapter state used by the laws (estimated velocities)
    u1: float
    u2: float
    ref_lat_m: float
    ref_up_m: float
    setpoint: Setpoint


SETTLE_S = 1.0  # the collective's ramp to the minimum after a touchdown seen on the estimate [s]
FALL_M_S = 0.3  # ... and the downward speed that says the vehicle was still in the air [m/s]
LIFT_SEEN_M_S = 0.03  # spooling, the autopilot's estimate climbing this fast: its thrust exceeds the weight [m/s]
LIFT_LAG_S = 0.25  # ... which the ramp did this long before (the estimate's lag) [s]

class Controller:
    """The laws as an offboard controller for one flight."""

    def __init__(
        self,
        spec: FlightSpec,
        hover: float,
        level_thrust: bool,
        climb_to_thrust: Callable[[float], float] | None = None,
        inner: InnerLoopModel | None = None,
        thrust_linear: bool = False,
    ) -> None:
        """``level_thrust``: the autopilot compensates tilt itself. ``climb_to_thrust``: the autopilot reads
        ``thrust`` as a climb rate (ArduPilot by default); this maps a climb rate [m/s] to that field.
        ``inner``: the autopilot's roll loop (from its parameters); default: the configuration's.
        ``thrust_linear``: the autopilot's thrust field is linear in thrust (ArduPilot's thrust meaning): the
        model factor where the configuration says ``"auto"``."""
        self.spec = spec
        self.inner = inner or spec.vehicle.inner
        self.scaling = Scaling(spec.vehicle.length_scale_m)
        # the mission's and the estimator's units: those of the first set, whatever set flies (use_gains)
        self.base_scaling = self.scaling
        self._last: tuple[tuple[float, ...], FeedForward] | None = None  # the last tick's (base units)
        self.hover = hover
        self.level_thrust = level_thrust
        self.climb_to_thrust = climb_to_thrust
        f = spec.vehicle.thrust_model_factor
        self.model_factor = float(f) if f != "auto" else (1.0 if thrust_linear else 0.0)
        self.windup = ClimbWindup(spec.takeoff.unwind_s)  # climb-rate meaning (takeoff.py)
        self.gains = spec.control.gains
        self.estimator: DerivativeEstimator | None = None
        self.gyro_roll_rate = False  # with an estimator: the roll and its rate as the autopilot gives them
        if spec.control.estimator not in ("auto", "autopilot"):
            self.estimator = make_estimator(spec.control.estimator, spec.control.period_s / self.scaling.time_s)
        self._last_t: float | None = None
        self.yaw_sp: float | None = None
        self.sticks = Sticks()
        # hover thrust estimated online and a roll trim (trim.py): the chapter's law has no integrator
        g = self.gains
        self.climb_kp = g.a2 / g.a1 / self.scaling.time_s  # [1/s]: the altitude loop's first-order part
        self.trim = Trim(spec.trim, self.scaling.length_m, spec.vehicle.hover_thrust == "estimate", self.climb_kp)
        self.estimate_hover = self.trim.estimate_hover
        # the autopilot's lateral velocity less its slow disagreement with its positions' rate (velbias.py)
        self.velocity_bias = VelocityBias(spec.control.velocity_bias_s)
        self._airborne = False  # lifted off and not back on the ground (lifted_off, on_ground)
        self._integrate = False  # the trims integrate (hover, trajectory, a new target): for_phase
        self._learn_hover = False  # the hover thrust and roll trim are learnt (airborne, not landing): for_phase
        self._brake_m_s2: float | None = None  # a leap braked at this deceleration (takeoff.py): for_phase
        # ArduCopter's spool-up (docs/guide/flight.md, "Lift-off"): the hover bounded by the ramp where the
        # estimate first climbed, and the attitude the ground holds the vehicle at asked for meanwhile
        self.arducopter_spool = False
        self._lift_seen_u1: float | None = None  # ... the ramp's u1 then (None: not seen)
        self._ceiling: float | None = None  # ... and the hover thrust scale it bounds through the take-off
        self._takeoff = False  # in the take-off: for_phase

    @property
    def airborne(self) -> bool:
        """Lifted off (``lifted_off``) and not back on the ground (``on_ground``)."""
        return self._airborne

    def on_ground(self) -> None:
        """The vehicle stands on the ground (armed, or back on it in flight): nothing is learnt until lift-off."""
        self._airborne = False
        self._lift_seen_u1 = self._ceiling = None

    def for_phase(self, *, integrate: bool, learn_hover: bool, brake_m_s2: float | None = None,
                  takeoff: bool = False) -> None:  # fmt: skip
        """What the next ticks do beside the laws: ``integrate`` the trims, ``learn_hover`` the hover thrust and
        roll trim; ``brake_m_s2``: a leap off the ground braked at this deceleration [m/s^2] (None: not braking);
        ``takeoff``: in the take-off (the hover thrust held under what lifted the vehicle)."""
        self._integrate, self._learn_hover, self._brake_m_s2 = integrate, learn_hover, brake_m_s2
        self._takeoff = takeoff

    def set_sticks(self, pitch: float | None, yaw: float | None, t_s: float) -> None:
        """The pilot's sticks as the autopilot reads them, in [-1, 1] (None: that stick not read), at ``t_s``."""
        if pitch is not None:
            self.sticks.pitch = pitch
        if yaw is not None:
            self.sticks.yaw = yaw
        if pitch is not None or yaw is not None:
            self.sticks.t_s = t_s

    def use_position_rates(self, st: PlaneState) -> None:
        """From now on the velocities come from the positions (the ``filtered`` estimator), which takes over
        from the autopilot's in ``st`` without a jump (``control.estimator = "auto"``): the tick of ``st`` reads
        them back as they are. The roll rate stays the autopilot's (its gyro's, which no position drift touches;
        differentiating the roll would put the attitude estimate's noise into the setpoint)."""
        x = self._base_state(st)
        est = FilteredDerivative(self.spec.control.period_s / self.base_scaling.time_s)
        est.seed((x[0], x[2], x[4]), (x[1], x[3], x[5]))
        self.estimator, self._last_t, self.gyro_roll_rate = est, st.t_s, True

    def reset(self) -> None:
        if self.estimator is not None:
            self.estimator.reset()
        self.velocity_bias.reanchor()
        self._last_t = None

    def use_gains(self, gains: Gains, length_m: float) -> None:
        """Fly ``gains`` at the length scale ``length_m`` [m] from the next tick on (the gain schedule,
        ``schedule.py``): the estimator and the mission stay in the first set's units, their figures converted."""
        self.gains = gains
        self.scaling = Scaling(length_m)
        self.climb_kp = gains.a2 / gains.a1 / self.scaling.time_s
        self.trim.rescale(length_m, self.climb_kp)

    def _to_current(self, x: tuple[float, ...], scaling: Scaling | None = None) -> tuple[float, ...]:
        """A chapter state in the base units in ``scaling``'s (default: the current set's)."""
        b, c = self.base_scaling, scaling or self.scaling
        if b is c:
            return x
        kl, kt = b.length_m / c.length_m, c.time_s / b.time_s
        return (x[0] * kl, x[1] * kl * kt, x[2] * kl, x[3] * kl * kt, x[4], x[5] * kt)

    def _ff_current(self, ff: FeedForward, scaling: Scaling | None = None) -> FeedForward:
        """The mission's feed-forward (base units) in ``scaling``'s (default: the current set's)."""
        b, c = self.base_scaling, scaling or self.scaling
        if b is c:
            return ff
        kl, kt = b.length_m / c.length_m, c.time_s / b.time_s
        f = float
        return FeedForward(f(ff.x_r) * kl, f(ff.x_r_dot) * kl * kt, ff.phi_r, f(ff.phi_r_dot) * kt,
                           f(ff.phi_r_ddot) * kt * kt, f(ff.y_r) * kl, f(ff.y_r_dot) * kl * kt,
                           f(ff.y_r_ddot) * kl * kt * kt)  # fmt: skip

    def jump_to(self, gains: Gains, length_m: float) -> tuple[float, float]:
        """What a change to ``gains`` at ``length_m`` would change in the last tick's setpoint: the thrust
        (|delta u1|, thrust/weight) and the roll setpoint [rad]; (inf, inf) before a tick."""
        if self._last is None:
            return math.inf, math.inf
        xb, ffb = self._last
        out = []
        for g, sc in ((self.gains, self.scaling), (gains, Scaling(length_m))):
            x = self._to_current(xb, sc)
            u1, u2 = pvtol_control_scalar(x, g, self._ff_current(ffb, sc), self.spec.control.eps)  # type: ignore[arg-type]
            out.append((float(u1), float(u2) / sc.time_s**2))
        roll = abs(out[0][1] - out[1][1]) / (self.inner.rate_bandwidth * self.inner.att_p)
        return abs(out[0][0] - out[1][0]) * self.trim.thrust_scale, roll

    def chapter_state(self, st: PlaneState) -> tuple[float, ...]:
        """The chapter's state of ``st`` in the current set's units (the estimator stepped once)."""
        return self._to_current(self._base_state(st))

    def _base_state(self, st: PlaneState) -> tuple[float, ...]:
        x = st.chapter(self.base_scaling)
        if self.trim.roll_rad:
            x = (*x[:4], x[4] + self.trim.roll_rad, x[5])
        if self.estimator is None:
            b = self.velocity_bias.bias_m_s
            # x' = -v T0 / L0: the velocity less its bias
            bs = self.base_scaling
            return (x[0], x[1] + b * bs.time_s / bs.length_m, *x[2:]) if b else x
        dt = None if self._last_t is None else (st.t_s - self._last_t) / self.base_scaling.time_s
        self._last_t = st.t_s
        q_hat, v_hat = self.estimator.update(np.array([x[0], x[2], x[4]]), dt if dt and dt > 0 else None)
        if self.gyro_roll_rate:  # estimator "auto" after the switch: the roll rate stays the gyro's
            return (float(q_hat[0]), float(v_hat[0]), float(q_hat[1]), float(v_hat[1]), x[4], x[5])
        return (float(q_hat[0]), float(v_hat[0]), float(q_hat[1]), float(v_hat[1]), float(q_hat[2]), float(v_hat[2]))

    def pitch_yaw(self, st: PlaneState, dt_s: float) -> tuple[float, float]:
        p = self.spec.pilot
        if self.yaw_sp is None:
            self.yaw_sp = st.yaw_rad
        if p.mode == "sticks":
            fresh = st.t_s - self.sticks.t_s <= STICKS_STALE_S
            pitch_stick, yaw_stick = (self.sticks.pitch, self.sticks.yaw) if fresh else (0.0, 0.0)
            self.yaw_sp += math.radians(p.max_yaw_rate_deg_s) * yaw_stick * dt_s
            return -math.radians(p.max_pitch_deg) * pitch_stick, self.yaw_sp  # forward: nose down
        # hold the plane: a P-D on the along-track position, as an acceleration -> pitch (nose down = forward)
        a = -p.along_kp * st.along_m - p.along_kd * st.v_along_m_s
        pitch = -math.atan2(a, G)
        lim = math.radians(p.max_pitch_deg)
        return min(lim, max(-lim, pitch)), self.yaw_sp

    @property
    def hover_estimate(self) -> float:
        """The hover collective as now estimated (``hover`` when not estimating)."""
        return collective_for(self.trim.thrust_scale, self.hover, self.model_factor)

    def tick(self, st: PlaneState, ff: FeedForward, ref_lat_m: float, ref_up_m: float, dt_s: float) -> Tick:
        if self.estimator is None:
            self.velocity_bias.update(st.lat_m, st.v_lat_m_s, dt_s)
        xb = self._base_state(st)
        self._last = (xb, ff)
        x, ff = self._to_current(xb), self._ff_current(ff)
        u1, u2 = pvtol_control_scalar(x, self.gains, ff, self.spec.control.eps)  # type: ignore[arg-type]
        if self._brake_m_s2 is not None and self.climb_to_thrust is None:
            # a leap off the ground braked at once: the thrust that decelerates the vehicle so (the floor's at most)
            u1 = (1.0 - self._brake_m_s2 / G) / math.cos(min(abs(st.roll_rad), self.gains.p))
        T0 = self.scaling.time_s
        learn = self._airborne and self._learn_hover
        self.trim.update(st.lat_m - ref_lat_m, ref_up_m - st.up_m, dt_s, self._airborne and self._integrate, learn,
                         learn and not self._takeoff, st.v_lat_m_s)  # fmt: skip
        if self._takeoff and self._ceiling is not None:
            # no more hover than what was seen to lift the vehicle: an estimate running ahead of a vehicle still
            # held on the ground (ArduCopter's SITL) is no hover thrust to learn
            self.trim.thrust_scale = min(self.trim.thrust_scale, self._ceiling)
        u1 *= self.trim.thrust_scale
        pitch_sp, yaw_sp = self.pitch_yaw(st, dt_s)
        veh = self.spec.vehicle
        field = None
        if self.climb_to_thrust is not None:
            # the autopilot flies a climb rate: the reference's rate plus the altitude loop's first-order part, less
            # what it was asked on the ground and could not climb (takeoff.py)
            L0 = self.scaling.length_m
            climb = float(ff.y_r_dot) * L0 / T0 + self.climb_kp * (ref_up_m - st.up_m) + self.trim.climb_m_s
            field = self.climb_to_thrust(climb - self.windup.take_back(dt_s))
        sp = build_setpoint(
            u1=u1, u2_rad_s2=u2 / T0**2, roll_rad=st.roll_rad, roll_rate_rad_s=st.roll_rate_rad_s,
            pitch_sp_rad=pitch_sp, yaw_sp_rad=yaw_sp, hover=self.hover, model_factor=self.model_factor,
            limits=veh.limits, inner=self.inner, level_thrust=self.level_thrust, p_rad=self.gains.p,
            thrust_field=field,
        )  # fmt: skip
        return Tick(st.t_s, st, x, u1, u2, ref_lat_m, ref_up_m, sp)

    def spool_u1(self, t_since_arm_s: float) -> float:
        """The spool-up ramp's thrust/weight ``t_since_arm_s`` [s] after arming (before the thrust scale)."""
        tk = self.spec.takeoff
        return min(tk.spool_u1_max, tk.spool_u1_start + tk.spool_u1_rate * max(0.0, t_since_arm_s))

    def lifted_off(self, t_since_arm_s: float, up_m: float = 0.0) -> None:
        """Lift-off bounds the hover thrust from above: the ramp's ``u1`` then, less what a lag-free vehicle
        needs beyond hover to climb the lift-off height on that ramp (``(6 h r^2 / g)^(1/3)``; 0.08 for 4 cm at
        0.15/s). Spool-up and land-detector delays only make the bound looser, never wrong. Climb-rate meaning:
        what the autopilot's altitude target ran ahead on the ground is taken back from now on (``takeoff.py``)."""
        self._airborne = True
        if self.climb_to_thrust is not None:
            self.windup.lifted(up_m)
            return
        if not self.estimate_hover:
            return
        tk = self.spec.takeoff
        excess = (6.0 * tk.liftoff_height_m * tk.spool_u1_rate**2 / G) ** (1.0 / 3.0)
        # the collective then, as a share of the model's hover collective: the hover is at most that, less the excess
        bound = self.spool_u1(t_since_arm_s) - excess
        if self._lift_seen_u1 is not None:
            bound = min(bound, self._lift_seen_u1)
        bound *= self.trim.thrust_scale
        if bound > 0.5:
            self.trim.thrust_scale = max(0.7, min(self.trim.thrust_scale, bound))
        if self._lift_seen_u1 is not None:
            self._ceiling = self.trim.thrust_scale

    def spool(self, st: PlaneState, t_since_arm_s: float, dt_s: float, integrating: bool = True) -> Setpoint:
        """Before lift-off: level (roll trim only), pitch and yaw held, the collective ramping up from
        ``takeoff.spool_u1_start`` of the hover thrust (climb-rate autopilots: a constant gentle climb demand,
        counted from when the autopilot is ``integrating`` it), until the vehicle leaves the ground. Nothing
        integrates here meanwhile."""
        tk, veh = self.spec.takeoff, self.spec.vehicle
        u1 = self.spool_u1(t_since_arm_s) * self.trim.thrust_scale
        spooling = t_since_arm_s > LIFT_LAG_S  # the ramp under way (before it, no thrust: a climb is noise)
        if self.arducopter_spool and self._lift_seen_u1 is None and spooling and st.v_up_m_s >= LIFT_SEEN_M_S:
            self._lift_seen_u1 = self.spool_u1(t_since_arm_s - LIFT_LAG_S)
        pitch_sp, yaw_sp = self.pitch_yaw(st, dt_s)
        field = None
        if self.climb_to_thrust is not None:
            field = self.climb_to_thrust(tk.liftoff_climb_m_s)
            self.windup.spooling(tk.liftoff_climb_m_s, dt_s, st.up_m, integrating)
        ratio = u1 * (math.cos(st.roll_rad) if self.level_thrust else 1.0)
        lim = veh.limits
        c = min(lim.thrust_max, max(lim.thrust_min, collective_for(ratio, self.hover, self.model_factor)))
        roll = -self.trim.roll_rad
        if self.arducopter_spool:
            # the attitude the ground holds it at: no error for ArduCopter's rate integrators to wind up on the ground
            roll, pitch_sp = st.roll_rad, st.pitch_rad
        return Setpoint(quaternion(roll, pitch_sp, yaw_sp), c if field is None else field, 0.0, roll, pitch_sp,
                        yaw_sp, c)  # fmt: skip

    def idle(self, st: PlaneState) -> Setpoint:
        """Level at the current heading, minimum thrust: what streams before take-off and after touchdown."""
        return self.idle_at(st.yaw_rad)

    def settle(self, st: PlaneState, t_s: float, from_collective: float) -> Setpoint:
        """After a touchdown seen on the estimate (thrust meaning): level at the held heading, the collective
        down from ``from_collective`` to the minimum over ``SETTLE_S`` [s] (``t_s`` since it began). A vehicle on
        the ground does not move; one still in the air falls, and the flight sees it (``FALL_M_S``)."""
        lim = self.spec.vehicle.limits
        k = min(1.0, max(0.0, t_s / SETTLE_S))
        c = min(lim.thrust_max, max(lim.thrust_min, from_collective + (lim.thrust_min - from_collective) * k))
        yaw = self.yaw_sp if self.yaw_sp is not None else st.yaw_rad
        return Setpoint(quaternion(0.0, 0.0, yaw), c, 0.0, 0.0, 0.0, yaw, c)

    def neutral_at(self, yaw_rad: float) -> Setpoint:
        """Level at ``yaw_rad``, at the (estimated) hover thrust — or a zero climb rate in climb-rate semantics."""
        lim = self.spec.vehicle.limits
        hover = min(lim.thrust_max, max(lim.thrust_min, self.hover_estimate))
        field = self.climb_to_thrust(0.0) if self.climb_to_thrust is not None else hover
        yaw = self.yaw_sp if self.yaw_sp is not None else yaw_rad
        return Setpoint(quaternion(0.0, 0.0, yaw), field, 0.0, 0.0, 0.0, yaw, hover)

    def idle_at(self, yaw_rad: float) -> Setpoint:
        if self.yaw_sp is None:
            self.yaw_sp = yaw_rad
        lim = self.spec.vehicle.limits
        field = 0.0 if self.climb_to_thrust is not None else lim.thrust_min
        return level_idle(self.yaw_sp, field, lim.thrust_min)


def level_idle(yaw_rad: float, field: float, collective: float) -> Setpoint:
    """Level at ``yaw_rad`` with the thrust field ``field``: the setpoint of a vehicle on the ground."""
    return Setpoint(quaternion(0.0, 0.0, yaw_rad), field, 0.0, 0.0, 0.0, yaw_rad, collective)
