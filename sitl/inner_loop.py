"""The autopilot's inner loop in front of every plant: attitude P -> rate PID -> angular-acceleration demand.

Like PX4's mc_att_control / mc_rate_control and ArduPilot's AC_AttitudeControl: the attitude error (as a rotation
vector) times ``att_p`` gives a rate setpoint, limited to ``rate_max``; a rate PID turns the rate error into an
angular acceleration demand, which the plant's mixer realises. Tilt is limited to ``tilt_max_rad`` before the
attitude loop. Body-rate feed-forward is added when the setpoint carries one (ArduPilot), and a rate-only setpoint
skips the attitude loop (PX4 with ATTITUDE_IGNORE). ArduPilot's rate PID (``AC_PID::update_all``) differs from
PX4's in three ways the loop can take: a low-pass on the rate target (``target_cutoff_hz``, ATC_RAT_RLL_FLTT), the D
term on the error's derivative, not the measurement's (``d_on_error``), and a two-pole gyro filter
(``gyro_filter_poles``, AP_InertialSensor's LowPassFilter2p at INS_GYRO_FILTER). PX4's (SIH) runs at 250 Hz
(``loop_hz``) on an attitude 0-2 samples old as the real boot's (``attitude_delay_samples``), its gyro filter
two-pole too, its D term on the unfiltered rates (``d_on_raw_rates``).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from sitl.geometry import Quat, Vec3, attitude_error, limit_tilt
from sitl.plants.base import Actuation, RigidState


@dataclass(frozen=True, slots=True)
class InnerSetpoint:
    """What the flight mode asks of the inner loop.

    ``q`` None means a rate-only setpoint (``rates_frd_rad_s`` then required). ``rates_frd_rad_s`` with ``q`` is a
    feed-forward. ``collective`` is the raw thrust command [0..1]. ``integrate_on_ground``: the rate integrators run
    while the vehicle still rests on the ground (ArduCopter once its take-off has begun), not only in the air."""

    q: Quat | None
    collective: float
    rates_frd_rad_s: Vec3 | None = None
    integrate_on_ground: bool = False


@dataclass(frozen=True, slots=True)
class InnerLoopParams:
    att_p: Vec3 = (6.5, 6.5, 2.8)  # [1/s], PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    rate_max_rad_s: Vec3 = (3.84, 3.84, 3.49)  # 220, 220, 200 deg/s
    rate_p: Vec3 = (22.0, 22.0, 8.0)  # [1/s]: angular acceleration per rate error
    rate_i: Vec3 = (8.0, 8.0, 2.0)  # [1/s^2]
    rate_d: Vec3 = (0.3, 0.3, 0.0)  # [-]
    i_limit_rad_s2: float = 6.0
    tilt_max_rad: float = math.radians(45.0)
    gyro_cutoff_hz: float = 0.0  # low-pass on the measured rates the loop feeds back (0: none)
    d_cutoff_hz: float = 0.0  # low-pass on the rate derivative of the D term (0: none)
    gyro_filter_poles: int = 1  # 1: first-order gyro low-pass; 2: a Butterworth biquad (ArduPilot's LowPassFilter2p)
    target_cutoff_hz: float = 0.0  # first-order low-pass on the rate setpoint (ArduPilot ATC_RAT_*_FLTT; 0: none)
    d_on_error: bool = False  # the D term on d(error)/dt (ArduPilot's AC_PID), not on -d(rate)/dt (PX4)
    # PX4 (sensors/vehicle_angular_velocity): the D term the derivative of the unfiltered rates (then through the
    # ``d_cutoff_hz`` AlphaFilter), not of the gyro-filtered ones
    d_on_raw_rates: bool = False
    # the autopilot's loop rate [Hz]: it samples the state and holds its output between samples (0: every physics
    # step); its attitude loop sees the attitude ``attitude_delay_samples`` samples old
    loop_hz: float = 0.0
    attitude_delay_samples: int = 0

    def __post_init__(self) -> None:
        if self.gyro_filter_poles not in (1, 2):
            raise ValueError(f"InnerLoopParams.gyro_filter_poles must be 1 or 2, got {self.gyro_filter_poles!r}")

    @classmethod
    def from_autopilot(
        cls,
        att_p: float,
        pid: Vec3,
        torque_per_unit_rad_s2: float,
        gyro_cutoff_hz: float,
        d_cutoff_hz: float,
        **rate_loop: Any,
    ) -> InnerLoopParams:
        """Roll and pitch from an autopilot's rate PID ``pid`` (P, I, D on a normalised torque) and the angular
        acceleration a unit of that torque gives on the plant [rad/s^2]; yaw keeps the default. ``rate_loop``: the
        rate PID's form (``gyro_filter_poles``, ``target_cutoff_hz``, ``d_on_error``)."""
        kp, ki, kd = (g * torque_per_unit_rad_s2 for g in pid)
        return cls(
            att_p=(att_p, att_p, 2.8), rate_p=(kp, kp, 8.0), rate_i=(ki, ki, 2.0), rate_d=(kd, kd, 0.0),
            gyro_cutoff_hz=gyro_cutoff_hz, d_cutoff_hz=d_cutoff_hz, **rate_loop,
        )  # fmt: skip


@dataclass
class InnerLoop:
    params: InnerLoopParams = field(default_factory=InnerLoopParams)
    _integ: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _prev_rates: Vec3 = (0.0, 0.0, 0.0)
    _rates_f: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _d_f: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _biquad: list[list[float]] = field(default_factory=lambda: [[0.0, 0.0] for _ in range(3)])  # delay elements
    _target_f: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _prev_err: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _prev_raw: Vec3 = (0.0, 0.0, 0.0)
    last_rate_sp: Vec3 = (0.0, 0.0, 0.0)
    _clock: float = 0.0  # [s] since the last sample (loop_hz)
    _held: Actuation = field(default_factory=lambda: Actuation(0.0, (0.0, 0.0, 0.0), False))
    _attitudes: deque[Quat] = field(default_factory=deque)

    def __post_init__(self) -> None:
        self._attitudes = deque(maxlen=self.params.attitude_delay_samples + 1)

    def reset(self) -> None:
        self._integ = [0.0, 0.0, 0.0]
        self._target_f = [0.0, 0.0, 0.0]
        self._prev_err = [0.0, 0.0, 0.0]

    def _filtered(self, dt_s: float, w: Vec3) -> Vec3:
        """The rates through the gyro low-pass (``gyro_cutoff_hz``), as the autopilot's rate loop sees them."""
        cutoff = self.params.gyro_cutoff_hz
        if cutoff <= 0.0:
            return w
        f = self._rates_f
        if self.params.gyro_filter_poles == 2:
            b0, a1, a2 = _biquad(dt_s, cutoff)
            for i in range(3):
                d = self._biquad[i]
                d0 = w[i] - d[0] * a1 - d[1] * a2
                f[i] = b0 * (d0 + 2.0 * d[0] + d[1])
                d[1], d[0] = d[0], d0
        else:
            k = _lowpass_k(dt_s, cutoff)
            for i in range(3):
                f[i] += (w[i] - f[i]) * k
        return (f[0], f[1], f[2])

    def update(self, dt_s: float, state: RigidState, sp: InnerSetpoint | None, armed: bool) -> Actuation:
        """One physics step: the actuation for the plant. Disarmed or no setpoint -> motors off, integrators
        reset. With ``loop_hz`` the loop runs when a sample falls due (its own time step), its output held in
        between."""
        p = self.params
        if p.loop_hz <= 0.0:
            return self._update(dt_s, state, sp, armed)
        self._clock += dt_s
        period = 1.0 / p.loop_hz
        if self._clock + 1e-9 < period:
            return self._held
        self._clock -= period
        self._held = self._update(period, state, sp, armed)
        return self._held

    def _update(self, dt_s: float, state: RigidState, sp: InnerSetpoint | None, armed: bool) -> Actuation:
        if not armed or sp is None:
            self.reset()
            self._prev_rates, self._prev_raw = self._filtered(dt_s, state.rates_frd_rad_s), state.rates_frd_rad_s
            return Actuation(0.0, (0.0, 0.0, 0.0), armed)
        p = self.params
        if sp.q is not None:
            q_sp = limit_tilt(sp.q, p.tilt_max_rad)
            q = state.q
            if p.attitude_delay_samples > 0:
                self._attitudes.append(q)
                q = self._attitudes[0]
            e = attitude_error(q, q_sp)
            ff = sp.rates_frd_rad_s or (0.0, 0.0, 0.0)
            rate_sp = [p.att_p[i] * e[i] + ff[i] for i in range(3)]
        else:
            rate_sp = list(sp.rates_frd_rad_s or (0.0, 0.0, 0.0))
        for i in range(3):
            lim = p.rate_max_rad_s[i]
            rate_sp[i] = min(lim, max(-lim, rate_sp[i]))
        if p.target_cutoff_hz > 0.0:
            k, tf = _lowpass_k(dt_s, p.target_cutoff_hz), self._target_f
            for i in range(3):
                tf[i] += (rate_sp[i] - tf[i]) * k
                rate_sp[i] = tf[i]
        self.last_rate_sp = (rate_sp[0], rate_sp[1], rate_sp[2])
        raw = state.rates_frd_rad_s
        w = self._filtered(dt_s, raw)
        alpha = [0.0, 0.0, 0.0]
        # no integration while resting on the ground, as the real controllers do (no wind-up before take-off)
        integrate = not state.on_ground or sp.integrate_on_ground
        for i in range(3):
            err = rate_sp[i] - w[i]
            if integrate:
                self._integ[i] = min(
                    p.i_limit_rad_s2, max(-p.i_limit_rad_s2, self._integ[i] + p.rate_i[i] * err * dt_s)
                )
            if p.d_on_error:  # d = -d(error)/dt: the term below is then AC_PID's + kd d(error)/dt
                d = (self._prev_err[i] - err) / dt_s if dt_s > 0 else 0.0
                self._prev_err[i] = err
            elif p.d_on_raw_rates:
                d = (raw[i] - self._prev_raw[i]) / dt_s if dt_s > 0 else 0.0
            else:
                d = (w[i] - self._prev_rates[i]) / dt_s if dt_s > 0 else 0.0
            if p.d_cutoff_hz > 0.0:
                self._d_f[i] += (d - self._d_f[i]) * _lowpass_k(dt_s, p.d_cutoff_hz)
                d = self._d_f[i]
            alpha[i] = p.rate_p[i] * err + self._integ[i] - p.rate_d[i] * d
        self._prev_rates, self._prev_raw = w, raw
        return Actuation(min(1.0, max(0.0, sp.collective)), (alpha[0], alpha[1], alpha[2]), True)


@functools.lru_cache(maxsize=16)
def _biquad(dt_s: float, cutoff_hz: float) -> tuple[float, float, float]:
    """A two-pole Butterworth low-pass at ``cutoff_hz`` sampled every ``dt_s``, as ArduPilot's ``LowPassFilter2p``
    (``DigitalBiquadFilter::compute_params``) and PX4's ``math::LowPassFilter2p`` compute it: ``b0`` (``b1 = 2 b0``,
    ``b2 = b0``), ``a1``, ``a2``."""
    ohm = math.tan(math.pi * cutoff_hz * dt_s)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    return ohm * ohm / c, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c


@functools.lru_cache(maxsize=16)
def _lowpass_k(dt_s: float, cutoff_hz: float) -> float:
    """The gain of a first-order low-pass at ``cutoff_hz`` stepped by ``dt_s`` (cached: the step is fixed)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
