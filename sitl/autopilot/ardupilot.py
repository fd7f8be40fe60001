"""ArduPilot Copter flavour: mode numbers as custom_mode, SET_ATTITUDE_TARGET only in GUIDED / GUIDED_NOGPS,
``thrust`` as a climb rate (0.5 holds) unless GUID_OPTIONS bit 3, then collective thrust with ArduPilot's own
angle boost; GUID_TIMEOUT; arming only as far as the boot (``sitl.boot``) allows."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.ac_poscontrol import LandDetector, UController, sqrt_controller

# its parameters and inner loop, where they were before
from sitl.autopilot.ardupilot_tuning import ARDUPILOT_INNER_LOOP as ARDUPILOT_INNER_LOOP
from sitl.autopilot.ardupilot_tuning import ardupilot_params as ardupilot_params
from sitl.autopilot.base import Autopilot
from sitl.autopilot.rc import PITCH, ROLL, THROTTLE, YAW, manual_override, norm_input_dz
from sitl.autopilot.setpoint import addressed_to_us, finite, unit_quaternion
from sitl.autopilot.vocabulary import (
    ATTITUDE_IGNORE,
    COMPID,
    FAILED,
    IGNORE_PITCH_RATE,
    IGNORE_ROLL_RATE,
    IGNORE_YAW_RATE,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    THROTTLE_IGNORE,
    Behaviour,
    FlavourTable,
    Param,
)
from sitl.geometry import Quat, Vec3, attitude_error, body_z_ned, quat_normalize
from sitl.inner_loop import InnerSetpoint
from sitl.plants.base import RigidState

MAV_AUTOPILOT_ARDUPILOTMEGA: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
# Copter::motors_output: the motor interlock stays off for ARMING_DELAY_SEC after arming (ap.in_arming_delay), so
# the motors cannot spool up before it (its log: MOTORS_INTERLOCK_ENABLED 2.0 s after "Arming motors")
ARMING_DELAY_S = 2.0
MODES: dict[str, int] = {  # custom_mode: COPTER_MODE
    "STABILIZE": mavlink.COPTER_MODE_STABILIZE,
    "ALT_HOLD": mavlink.COPTER_MODE_ALT_HOLD,
    "GUIDED": mavlink.COPTER_MODE_GUIDED,
    "LOITER": mavlink.COPTER_MODE_LOITER,
    "RTL": mavlink.COPTER_MODE_RTL,
    "LAND": mavlink.COPTER_MODE_LAND,
    "GUIDED_NOGPS": mavlink.COPTER_MODE_GUIDED_NOGPS,
}
BEHAVIOUR: dict[str, Behaviour] = {
    "STABILIZE": "stabilized",
    "ALT_HOLD": "althold",
    "GUIDED": "offboard",
    "LOITER": "poshold",
    "RTL": "land",  # no mission layer: returns where it is, i.e. lands
    "LAND": "land",
    "GUIDED_NOGPS": "offboard",
}
# HEARTBEAT's base_mode as ArduCopter sends it whatever the mode: custom mode, guided, stabilize, manual input
# (0x59), and safety armed (0xD9)
DISARMED_BASE_MODE: int = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                           | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                           | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)  # fmt: skip
ARMED_BASE_MODE: int = DISARMED_BASE_MODE | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
NEEDS_POSITION = ("GUIDED", "LOITER", "RTL")
GUID_OPTION_THRUST = 8


@dataclass
class _GuidedTarget:
    q: tuple[float, float, float, float] | None
    rates: tuple[float, float, float] | None
    value: float  # climb-rate command or thrust
    use_thrust: bool


@dataclass
class ArduPilotAutopilot(Autopilot):
    # a refused arming is FAILED, as ArduCopter answers it
    TABLE: ClassVar[FlavourTable] = FlavourTable(
        "ardupilot", MAV_AUTOPILOT_ARDUPILOTMEGA, FAILED, "STABILIZE", "LAND", "LOITER", BEHAVIOUR,
        offboard_timeout_s=Param("GUID_TIMEOUT"), land_speed_m_s=Param("LAND_SPEED", 100.0),  # [cm/s]
        stick_tilt_max_deg=Param("ANGLE_MAX", 100.0),  # [cdeg]
    )  # fmt: skip
    sysid: int = 1
    compid: int = COMPID
    # GUIDED_NOGPS take-off as ArduCopter flies it (ModeGuided::angle_control_run): the first positive climb rate
    # or thrust on the ground spools the motors up at zero throttle for MOT_SPOOL_TIME, then clears land_complete
    # and starts the vertical controller (``UController``) from zero throttle (init_U_controller)
    # the attitude target's input shaping (AC_AttitudeControl: ATC_INPUT_TC), first order; 0: none
    input_shaping: bool = True
    land_complete: bool = True  # ArduCopter's ap.land_complete: set by its land detector, cleared by a take-off
    _target: _GuidedTarget | None = None
    _spool_t: float | None = None
    _shaped_q: Quat | None = None
    _shaped_rate: Vec3 = (0.0, 0.0, 0.0)
    _uc: UController | None = None
    _land: LandDetector | None = None
    _tick_t: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self._uc = UController(self.params["MOT_THST_HOVER"])
        self._land = LandDetector()

    def custom_mode(self) -> int:
        return MODES[self.mode]

    def base_mode(self) -> int:
        return ARMED_BASE_MODE if self.armed else DISARMED_BASE_MODE

    def _by_number(self, number: int) -> str | None:
        for name, n in MODES.items():
            if n == number:
                return name
        return None

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        return self._by_number(int(custom_mode))

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> str | None:
        return self._by_number(int(p2))

    # ---- the pilot's sticks as ArduCopter reads them (sitl.autopilot.rc) -------------------------------------
    def _norm(self, function: str) -> float:
        """``RC_Channel::norm_input_dz`` of the RCMAP_<function> channel."""
        p = self.params
        n = int(p[f"RCMAP_{function}"])
        return norm_input_dz(self.rc_pulse(n), int(p[f"RC{n}_MIN"]), int(p[f"RC{n}_MAX"]), int(p[f"RC{n}_TRIM"]),
                             bool(p[f"RC{n}_REVERSED"]), int(p[f"RC{n}_DZ"]))  # fmt: skip

    def sticks_from_rc(self, now_s: float) -> None:
        """Roll right +; pitch: ``norm_input_dz`` + is nose up (``rc_input_to_roll_pitch_rad``), forward is its
        negative; yaw right +; throttle the channel's share of its range."""
        p, n = self.pilot, int(self.params["RCMAP_THROTTLE"])
        p.roll, p.pitch, p.yaw = self._norm(ROLL), -self._norm(PITCH), self._norm(YAW)
        lo, hi = self.params[f"RC{n}_MIN"], self.params[f"RC{n}_MAX"]
        p.throttle = min(1.0, max(0.0, (self.rc_pulse(n) - lo) / (hi - lo))) if hi > lo else 0.0
        p.t_s = now_s

    def manual_control(self, x: int, y: int, z: int, r: int, now_s: float) -> None:
        """``GCS_MAVLINK::handle_manual_control``: each axis an RC override of its mapped channel (pitch reversed:
        x forward becomes a low pulse); INT16_MAX releases the channel."""
        overrides: dict[int, int | None] = {}
        for function, value, offset, scaler, rev in ((ROLL, y, 1000, 2000.0, False), (PITCH, x, 1000, 2000.0, True),
                                                     (THROTTLE, z, 0, 1000.0, False), (YAW, r, 1000, 2000.0, False)):
            n = int(self.params[f"RCMAP_{function}"])
            lo, hi = int(self.params[f"RC{n}_MIN"]), int(self.params[f"RC{n}_MAX"])
            overrides[n] = None if value == 32767 else manual_override(value, offset, scaler, lo, hi, rev)
        self.rc_override(overrides, now_s)

    def check_mode_change(self, mode: str, now_s: float) -> str | None:
        if mode in NEEDS_POSITION and not self.has_position(now_s):
            return f"Mode change to {mode} failed: requires position"
        return None

    def check_arm(self, now_s: float) -> str | None:
        refusal = self.boot_refusal(now_s)
        if refusal is not None:
            return refusal
        if self.mode in NEEDS_POSITION and not self.has_position(now_s):
            return "Arm: Mode requires position"
        if self.mode in ("LAND", "RTL"):
            return "Arm: Mode not armable"
        return None

    def offboard_lost(self, now_s: float) -> None:
        # ArduPilot does not leave the mode: after GUID_TIMEOUT it levels and holds its altitude (zero climb)
        if self._target is not None:
            self.event(now_s, "failsafe", "Guided attitude target timed out: level, zero climb rate",
                       severity=mavlink.MAV_SEVERITY_WARNING)
            self.count("failsafe_guided_timeout")
            self._target = None

    def disarm_after_landing_s(self) -> float:
        return 0.5 if self.behaviour(self.mode) == "land" else float(self.params["DISARM_DELAY"])

    def attitude_target(self, msg: Any, state: RigidState, now_s: float) -> InnerSetpoint | str:
        if not addressed_to_us(msg, self.sysid, self.compid):
            return "addressed to another system"
        if self.behaviour(self.mode) != "offboard":
            return f"not in a guided mode ({self.mode})"
        mask = msg.type_mask
        if mask & THROTTLE_IGNORE:
            return "THROTTLE_IGNORE is not supported"
        ignored = (bool(mask & IGNORE_ROLL_RATE), bool(mask & IGNORE_PITCH_RATE), bool(mask & IGNORE_YAW_RATE))
        if any(ignored) and not all(ignored):
            return "body rates must be all given or all ignored"
        rates = None
        if not all(ignored):
            rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
            if not finite(*rates):
                return "non-finite body rates"
        q = None
        if not mask & ATTITUDE_IGNORE:
            q = unit_quaternion(msg.q)
            if q is None:
                return "quaternion not unit within 1e-3"
        elif rates is None:
            return "attitude and body rates all ignored"
        if not finite(msg.thrust):
            return "non-finite thrust"
        use_thrust = bool(int(self.params["GUID_OPTIONS"]) & GUID_OPTION_THRUST)
        self._target = _GuidedTarget(q, rates, min(1.0, max(0.0, msg.thrust)), use_thrust)
        # the inner setpoint is built each step (the climb-rate meaning needs the current state)
        return InnerSetpoint(q, 0.0, rates)

    def _vertical(self) -> UController:
        """The vertical controller with the limits the modes set (set_max_speed_accel_U_cm from WPNAV_*)."""
        uc = self._uc
        assert uc is not None
        uc.hover_throttle = self.params["MOT_THST_HOVER"]
        uc.speed_up_m_s = self.params["WPNAV_SPEED_UP"] / 100.0
        uc.speed_down_m_s = self.params["WPNAV_SPEED_DN"] / 100.0
        uc.accel_max_m_s2 = self.params["WPNAV_ACCEL_Z"] / 100.0
        return uc

    def setpoint(self, dt_s: float, now_s: float, state: RigidState) -> InnerSetpoint | None:
        uc = self._vertical()
        if not self.armed:
            uc.set_throttle(0.0)
            return None
        if now_s - self._armed_t < ARMING_DELAY_S and self.behaviour(self.mode) != "offboard":
            uc.set_throttle(0.0)  # the motor interlock is still off
            return InnerSetpoint(None, 0.0, (0.0, 0.0, 0.0))
        if self.behaviour(self.mode) == "land":
            return self._land_setpoint(dt_s, state, self.has_position(now_s))
        sp = super().setpoint(dt_s, now_s, state)
        if sp is not None and not (self.behaviour(self.mode) == "offboard" and uc.active):
            uc.set_throttle(sp.collective)  # a mode without the vertical controller: its throttle, for a later init
        return sp

    def _land_setpoint(self, dt_s: float, state: RigidState, position: bool) -> InnerSetpoint:
        """LAND as ModeLand flies it: holding its position (gps_run) or level without one (nogps_run),
        Mode::land_run_vertical_control's descent; zero throttle once the land detector says landed
        (make_safe_ground_handling)."""
        assert self._hold is not None
        level = self._hold.setpoint(dt_s, state, climb_rate_m_s=0.0, level=not position)
        uc = self._uc
        assert uc is not None
        if self.land_complete:
            uc.set_throttle(0.0)
            return InnerSetpoint(level.q, 0.0)
        low = max(self.params["LAND_ALT_LOW"], 100.0)
        alt_cm = -state.pos_ned_m[2] * 100.0
        high = self.params["LAND_SPEED_HIGH"]
        fastest = -high if high > 0.0 else -self.params["WPNAV_SPEED_DN"]
        slowest = -abs(self.params["LAND_SPEED"])
        fastest = min(fastest, slowest)
        rate = sqrt_controller(low - alt_cm, uc.pos_p, self.params["WPNAV_ACCEL_Z"], dt_s)
        rate = min(slowest, max(fastest, rate))
        thr = uc.update(dt_s, rate / 100.0, state, ignore_descent_limit=low > alt_cm, cos_tilt=_cos_tilt(state))
        return InnerSetpoint(level.q, thr)

    def offboard_setpoint(self, dt_s: float, now_s: float, state: RigidState) -> InnerSetpoint | None:
        assert self._hold is not None and self._uc is not None
        uc = self._uc  # its limits set by setpoint()
        t = self._target
        if t is None:
            # no target yet, or timed out: level attitude at the current heading, zero climb rate
            self._shaped_q = None
            q: Quat | None = self._hold.setpoint(dt_s, state, climb_rate_m_s=0.0, level=True).q
            rates: Vec3 | None = None
            climb, thrust = 0.0, None
        else:
            q, ff = self._shape(dt_s, t.q, state)
            rates = t.rates if t.rates is not None or q is None else ff
            thrust = t.value if t.use_thrust else None
            if t.use_thrust:
                climb = 0.0
            elif t.value >= 0.5:
                climb = (t.value - 0.5) * 2.0 * self.params["WPNAV_SPEED_UP"] / 100.0
            else:
                climb = (t.value - 0.5) * 2.0 * self.params["WPNAV_SPEED_DN"] / 100.0
        positive = (thrust if thrust is not None else climb) > 0.0
        if self.land_complete:
            if not positive or not self._spooled(now_s, state):
                # on the ground: zero throttle (make_safe_ground_handling), or spooling up at zero throttle
                uc.set_throttle(0.0)
                return InnerSetpoint(q, 0.0, rates)
        else:
            self._spool_t = None
        if thrust is not None:
            cos_tilt = max(0.5, body_z_ned(q if q is not None else state.q)[2])  # angle boost, limited as ArduPilot
            uc.set_throttle(thrust)
            return InnerSetpoint(q, min(1.0, thrust / cos_tilt), rates)
        collective = uc.update(dt_s, climb, state, cos_tilt=_cos_tilt(state))
        # once spooled up ArduCopter clears land_complete and runs its full attitude controller, rate integrators
        # and all (ModeGuided::angle_control_run; they are reset only in make_safe_ground_handling): on the ground
        # they wind up on whatever keeps the estimate from its target until the vehicle lifts off
        return InnerSetpoint(q, collective, rates, integrate_on_ground=True)

    def _spooled(self, now_s: float, state: RigidState) -> bool:
        """On the ground asked to climb: once the arming delay is over, spool up for MOT_SPOOL_TIME, then clear
        land_complete and start the vertical controller from zero throttle (True from then on)."""
        if self._spool_t is None:
            self._spool_t = max(now_s, self._armed_t + ARMING_DELAY_S)
        if now_s - self._spool_t < self.params["MOT_SPOOL_TIME"]:
            return False
        self._spool_t = None
        self.land_complete = False
        self.landed_state = LANDED_IN_AIR  # GCS_MAVLINK_Copter::landed_state: ON_GROUND only while land_complete
        assert self._land is not None
        self._land.reset()
        assert self._uc is not None
        self._uc.init(state, 0.0)  # its limits set by setpoint()
        return True

    def disarm(self, now_s: float, force: bool, reason: str = "") -> str | None:
        refusal = super().disarm(now_s, force, reason)
        if not self.armed:
            self.land_complete = True
            self._spool_t = None
        return refusal

    def update_landed(self, now_s: float, state: RigidState) -> None:
        """ArduCopter's ``ap.land_complete`` and the landed state it reports (GCS_MAVLINK_Copter::landed_state:
        ON_GROUND while it is set, so from the end of a take-off's spool-up on, still on the ground, IN_AIR). Once
        cleared, its land detector sets it again (motors at their lower limit, still, for 1 s); while it is set,
        the shared detector sees a vehicle flown off the ground in a mode without ArduCopter's take-off path."""
        dt_s = 0.0 if self._tick_t is None else max(0.0, now_s - self._tick_t)
        self._tick_t = now_s
        uc, land = self._uc, self._land
        assert uc is not None and land is not None
        if not self.armed or self.land_complete:
            super().update_landed(now_s, state)
            if not self.armed:
                self.land_complete = True
            elif self.landed_state != LANDED_ON_GROUND:
                self.land_complete = False
                land.reset()
            return
        if not self._took_off and not state.on_ground and state.pos_ned_m[2] < -0.05:
            self.lifted_off(now_s)
        landing = self.behaviour(self.mode) == "land"
        self._landed_since = None
        self.landed_state = LANDED_LANDING if landing else LANDED_IN_AIR
        if land.update(dt_s, state, uc.limit < 0):
            self.land_complete = True
            uc.set_throttle(0.0)
            self._landed_since = now_s
            self.landed_state = LANDED_ON_GROUND
            if self._took_off:
                self.event(now_s, "landing", "landed")

    def _shape(self, dt_s: float, q: Quat | None, state: RigidState) -> tuple[Quat | None, Vec3 | None]:
        """The attitude target through ArduCopter's input shaping (AC_AttitudeControl::input_shaping_angle): the
        shaped target turns at ``error / ATC_INPUT_TC``, its rate changing at most by ATC_ACCEL_R/P/Y_MAX; that rate
        is fed forward to the rate loop (ATC_RATE_FF_ENAB). The sqrt_controller's square-root region (errors above
        ``accel * tc^2``, 25 deg on roll) is left out."""
        tc = self.params["ATC_INPUT_TC"]
        if q is None or not self.input_shaping or tc <= 0.0 or dt_s <= 0.0:
            self._shaped_q = None
            return q, None
        if self._shaped_q is None:
            self._shaped_q, self._shaped_rate = state.q, state.rates_frd_rad_s
        e = attitude_error(self._shaped_q, q)
        limits = (self.params["ATC_ACCEL_R_MAX"], self.params["ATC_ACCEL_P_MAX"], self.params["ATC_ACCEL_Y_MAX"])
        rate = []
        for i in range(3):
            step = math.radians(limits[i] / 100.0) * dt_s
            want = e[i] / tc
            rate.append(self._shaped_rate[i] + min(step, max(-step, want - self._shaped_rate[i])))
        wx, wy, wz = rate
        h = 0.5 * dt_s
        qw, qx, qy, qz = self._shaped_q
        self._shaped_q = quat_normalize((
            qw + h * (-qx * wx - qy * wy - qz * wz),
            qx + h * (qw * wx + qy * wz - qz * wy),
            qy + h * (qw * wy - qx * wz + qz * wx),
            qz + h * (qw * wz + qx * wy - qy * wx),
        ))  # fmt: skip
        self._shaped_rate = (wx, wy, wz)
        return self._shaped_q, self._shaped_rate


def _cos_tilt(state: RigidState) -> float:
    """The cosine of the vehicle's tilt (the body z axis against the vertical), for the angle boost."""
    return body_z_ned(state.q)[2]
