"""ArduCopter's vertical position controller and land detector, as the ArduPilot flavour flies its climb rates.

``UController`` is ``AC_PosControl``'s U (up) axis as ArduCopter 4.7 runs it every loop
(``libraries/AC_AttitudeControl/AC_PosControl.cpp``): a climb-rate demand shaped into a desired
position/velocity/acceleration (``set_pos_target_U_from_climb_rate_m`` -> ``input_vel_accel_U_m``: jerk- and
acceleration-limited, ``AP_Math/control.cpp`` ``shape_vel_accel``, ``update_pos_vel_accel``), then
``update_U_controller``: position P through the square-root controller (``AC_P_1D``, its error clamped so the
velocity stays within the speed limits, dragging the target along), velocity P on the error through a 5 Hz filter
(``AC_PID_Basic``), acceleration PI on the error through a 20 Hz filter (``AC_PID``: the throttle in thousandths,
its integrator held against a saturated motor), plus the hover throttle, the angle boost
(``AC_AttitudeControl_Multi::get_throttle_boosted``) and the motors' 2 Hz throttle filter
(``POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ``, ``AP_MotorsMulticopter::update_throttle_filter``). Gains are the Copter
defaults of ``AC_PosControl.cpp`` (``PSC_POSZ_P`` 1, ``PSC_VELZ_P`` 5, ``PSC_ACCZ_P/I`` 0.5/1, ``_IMAX`` 800,
``_FLTE`` 20 Hz), limits those ``ModeGuided``/``ModeLand`` set (``WPNAV_SPEED_UP/DN``, ``WPNAV_ACCEL_Z`` 100 cm/s²,
``PSC_JERK_Z`` 5 m/s³).

``LandDetector`` is ``Copter::update_land_detector`` (``ArduCopter/land_detector.cpp``): landed once the motors sit
at their lower throttle limit, the earth-frame acceleration (1 Hz filtered) is under 1 m/s² and the vertical speed
under 1 m/s for ``LAND_DETECTOR_TRIGGER_SEC`` 1 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.plants.base import RigidState

G = 9.80665


def lowpass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """AP's first-order filter gain (``calc_lowpass_alpha_dt``); 1 (no filter) for a cut-off of 0."""
    if cutoff_hz <= 0.0 or dt_s <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """``AP_Math/control.cpp`` ``sqrt_controller``: linear near zero, ``sqrt(2 a e)`` beyond ``a / p^2``."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error else 0.0
    else:
        linear = second_ord_lim / (p * p)
        if error > linear:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear / 2.0))
        elif error < -linear:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear / 2.0))
        else:
            rate = error * p
    if dt_s > 0.0:
        bound = abs(error) / dt_s
        rate = min(bound, max(-bound, rate))
    return rate


def inv_sqrt_controller(output: float, p: float, d_max: float) -> float:
    """The error for which :func:`sqrt_controller` gives ``output`` (``AP_Math`` ``inv_sqrt_controller``)."""
    if d_max > 0.0 and p == 0.0:
        return output * abs(output) / (2.0 * d_max)
    if d_max <= 0.0 and p > 0.0:
        return output / p
    if d_max <= 0.0 and p <= 0.0:
        return 0.0
    linear_velocity = d_max / p
    if abs(output) < linear_velocity:
        return output / p
    linear_dist = d_max / (p * p)
    stopping = linear_dist / 2.0 + output * output / (2.0 * d_max)
    return stopping if output > 0.0 else -stopping


@dataclass
class UController:
    """AC_PosControl's vertical axis (up positive). :meth:`init` on taking control, :meth:`update` every loop."""

    hover_throttle: float
    pos_p: float = 1.0  # PSC_POSZ_P [1/s]
    vel_p: float = 5.0  # PSC_VELZ_P [1/s]
    vel_filt_hz: float = 5.0  # PSC_VELZ_FLTE
    acc_p: float = 0.5  # PSC_ACCZ_P [throttle/1000 per cm/s^2]
    acc_i: float = 1.0  # PSC_ACCZ_I
    acc_imax: float = 800.0  # PSC_ACCZ_IMAX [throttle/1000]
    acc_filt_hz: float = 20.0  # PSC_ACCZ_FLTE
    accel_max_m_s2: float = 1.0  # WPNAV_ACCEL_Z 100 cm/s^2 (the shaping's and the correction's limit)
    jerk_max_m_s3: float = 5.0  # PSC_JERK_Z
    speed_up_m_s: float = 2.5  # WPNAV_SPEED_UP
    speed_down_m_s: float = 1.5  # WPNAV_SPEED_DN
    throttle_filter_hz: float = 2.0  # POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ
    # the state: desired position/velocity/acceleration, the filters, the integrator, the motors' filtered
    # throttle and which limit it sits at (+1 upper, -1 lower)
    pos_desired_m: float = 0.0
    vel_desired_m_s: float = 0.0
    accel_desired_m_s2: float = 0.0
    throttle_in: float = 0.0  # the last un-boosted throttle demand (AC_AttitudeControl::get_throttle_in)
    throttle: float = 0.0  # the motors' filtered throttle
    limit: int = 0
    active: bool = False
    _pos_error: float = 0.0
    _vel_error_cms: float = 0.0
    _acc_error_cmss: float = 0.0
    _integrator: float = 0.0
    _reset_filters: bool = True
    _consts_key: tuple[float, ...] = ()
    _consts: tuple[float, ...] = ()

    def init(self, state: RigidState, throttle_in: float | None = None) -> None:
        """``init_U_controller``: targets at the estimate, the integrator set so the output is ``throttle_in``."""
        up, climb = -state.pos_ned_m[2], -state.vel_ned_m_s[2]
        meas = self._measured_accel(state)
        if throttle_in is not None:
            self.throttle_in = throttle_in
        self.pos_desired_m = up
        self.vel_desired_m_s = climb
        self.accel_desired_m_s2 = min(self.accel_max_m_s2, max(-self.accel_max_m_s2, meas))
        self._integrator = (self.throttle_in - self.hover_throttle) * 1000.0 - self.acc_p * (
            self.accel_desired_m_s2 - meas
        ) * 100.0
        self._vel_error_cms = 0.0
        self._reset_filters = True
        self.active = True

    def set_throttle(self, throttle_in: float) -> None:
        """The throttle demanded while the controller does not run (zero on the ground, a thrust mode's): the
        motors fly it, and an :meth:`init` starts from it."""
        self.throttle_in = self.throttle = min(1.0, max(0.0, throttle_in))
        self.limit = -1 if self.throttle <= 0.0 else (1 if self.throttle >= 1.0 else 0)
        self.active = False

    @staticmethod
    def _measured_accel(state: RigidState) -> float:
        return -state.accel_ned_m_s2[2]  # get_measured_accel_U_mss: -(accel_ef.z + g)

    def update(self, dt_s: float, climb_rate_m_s: float, state: RigidState, *, ignore_descent_limit: bool = False,
               cos_tilt: float = 1.0) -> float:  # fmt: skip
        """One loop at ``climb_rate_m_s`` (up positive): the throttle out of the motors' filter."""
        if not self.active:
            self.init(state)
        up, climb = -state.pos_ned_m[2], -state.vel_ned_m_s[2]
        meas = self._measured_accel(state)
        # input_vel_accel_U_m (land_at_climb_rate_m turns off the lower limit for the target's descent)
        limit = max(self.limit, 0) if ignore_descent_limit else self.limit
        jerk, err_min, err_max, vel_alpha, acc_alpha = self._constants(dt_s)
        self._advance(dt_s, limit)
        vel_in = min(self.speed_up_m_s, max(-self.speed_down_m_s, climb_rate_m_s))
        amax = self.accel_max_m_s2
        amin = -min(amax, 7.5)
        vel_error = vel_in - self.vel_desired_m_s
        kpa = jerk / amax if vel_error > 0.0 else jerk / -amin
        accel_target = min(amax, max(amin, sqrt_controller(vel_error, kpa, jerk, dt_s)))
        step = jerk * dt_s
        self.accel_desired_m_s2 += min(step, max(-step, accel_target - self.accel_desired_m_s2))
        # update_U_controller: the position P (AC_P_1D: its error bounded by the speed limits, the target with it)
        self._pos_error = min(err_max, max(err_min, self.pos_desired_m - up))
        self.pos_desired_m = up + self._pos_error
        vel_target = sqrt_controller(self._pos_error, self.pos_p, amax, 0.0) + self.vel_desired_m_s
        # the velocity P, on the error through PSC_VELZ_FLTE (AC_PID_Basic), in cm/s
        vel_err = (vel_target - climb) * 100.0
        if self._reset_filters:
            self._vel_error_cms = vel_err
        else:
            self._vel_error_cms += vel_alpha * (vel_err - self._vel_error_cms)
        accel_tgt = self.vel_p * self._vel_error_cms * 0.01 + self.accel_desired_m_s2
        # the acceleration PI (AC_PID, FLTE on the error), in cm/s^2 -> throttle/1000
        acc_err = (accel_tgt - meas) * 100.0
        if self._reset_filters:
            self._acc_error_cmss = acc_err
            self._reset_filters = False
        else:
            self._acc_error_cmss += acc_alpha * (acc_err - self._acc_error_cmss)
        imax = max(self.acc_imax, self.hover_throttle * 1000.0)
        e = self._acc_error_cmss
        if self.limit == 0 or (self._integrator > 0.0 > e) or (self._integrator < 0.0 < e):
            self._integrator = min(imax, max(-imax, self._integrator + e * self.acc_i * dt_s))
        thr = (self.acc_p * e + self._integrator) * 0.001 + self.hover_throttle
        self.throttle_in = thr
        return self.output(dt_s, thr, cos_tilt)

    def _constants(self, dt_s: float) -> tuple[float, ...]:
        """The jerk limit, the position error's bounds and the filters' gains for ``dt_s`` and the limits now
        (recomputed only when one of them changes)."""
        key = (dt_s, self.jerk_max_m_s3, self.accel_max_m_s2, self.acc_filt_hz, self.speed_down_m_s,
               self.speed_up_m_s, self.pos_p, self.vel_filt_hz)  # fmt: skip
        if key != self._consts_key:
            amax = self.accel_max_m_s2
            self._consts_key = key
            self._consts = (
                min(self.jerk_max_m_s3, min(G, amax) * 2.0 * math.pi * self.acc_filt_hz / 5.0),
                inv_sqrt_controller(-self.speed_down_m_s, self.pos_p, amax),
                inv_sqrt_controller(self.speed_up_m_s, self.pos_p, amax),
                lowpass_alpha(dt_s, self.vel_filt_hz),
                lowpass_alpha(dt_s, self.acc_filt_hz),
            )
        return self._consts

    def output(self, dt_s: float, throttle_in: float, cos_tilt: float = 1.0) -> float:
        """``set_throttle_out(thr, true, 2 Hz)`` and the motors' filter: the throttle they fly, its limit noted."""
        boost = throttle_in * min(1.0, max(0.0, 10.0 * cos_tilt)) / min(1.0, max(0.1, cos_tilt))
        self.throttle += lowpass_alpha(dt_s, self.throttle_filter_hz) * (boost - self.throttle)
        self.limit = 0
        if self.throttle <= 0.0:
            self.throttle, self.limit = 0.0, -1
        elif self.throttle >= 1.0:
            self.throttle, self.limit = 1.0, 1
        return self.throttle

    def _advance(self, dt_s: float, limit: int) -> None:
        """``update_pos_vel_accel``: the desired position and velocity forward by ``dt_s``, not towards a limit the
        motors sit at while the error points there."""
        dpos = self.vel_desired_m_s * dt_s + 0.5 * self.accel_desired_m_s2 * dt_s * dt_s
        if not (dpos * limit > 0.0 and self._pos_error * limit > 0.0):
            self.pos_desired_m += dpos
        dvel = self.accel_desired_m_s2 * dt_s
        if dvel * limit > 0.0 and self._vel_error_cms * limit > 0.0:
            v = self.vel_desired_m_s
            dvel = min(abs(v), max(-abs(v), dvel)) if v * limit < 0.0 else 0.0
        self.vel_desired_m_s += dvel


@dataclass
class LandDetector:
    """``Copter::update_land_detector`` for a multicopter without landing gear or rangefinder."""

    trigger_s: float = 1.0  # LAND_DETECTOR_TRIGGER_SEC
    accel_max_m_s2: float = 1.0  # LAND_DETECTOR_ACCEL_MAX
    vel_z_max_m_s: float = 1.0  # LAND_DETECTOR_VEL_Z_MAX
    accel_cutoff_hz: float = 1.0  # LAND_DETECTOR_ACCEL_LPF_CUTOFF
    _accel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _count_s: float = 0.0

    def reset(self) -> None:
        self._count_s = 0.0

    def update(self, dt_s: float, state: RigidState, at_lower_limit: bool) -> bool:
        """True once the vehicle counts as landed."""
        k = lowpass_alpha(dt_s, self.accel_cutoff_hz)
        a = state.accel_ned_m_s2
        f = self._accel
        self._accel = (f[0] + k * (a[0] - f[0]), f[1] + k * (a[1] - f[1]), f[2] + k * (a[2] - f[2]))
        still = math.sqrt(sum(x * x for x in self._accel)) <= self.accel_max_m_s2
        if at_lower_limit and still and abs(state.vel_ned_m_s[2]) < self.vel_z_max_m_s:
            self._count_s += dt_s
        else:
            self._count_s = 0.0
        return self._count_s >= self.trigger_s
