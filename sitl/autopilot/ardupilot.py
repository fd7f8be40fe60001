"""ArduPilot Copter flavour: mode numbers as custom_mode, SET_ATTITUDE_TARGET only in GUIDED / GUIDED_NOGPS,
``thrust`` as a climb rate (0.5 holds) unless GUID_OPTIONS bit 3, then collective thrust with ArduPilot's own
angle boost; GUID_TIMEOUT; arming only once the EKF has converged."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sitl.autopilot.base import (
    ATTITUDE_IGNORE,
    IGNORE_PITCH_RATE,
    IGNORE_ROLL_RATE,
    IGNORE_YAW_RATE,
    THROTTLE_IGNORE,
    Autopilot,
)
from sitl.autopilot.setpoint import addressed_to_us, finite, unit_quaternion
from sitl.geometry import body_z_ned
from sitl.inner_loop import InnerSetpoint
from sitl.params import ParamSpec, ParamTable
from sitl.plants.base import RigidState

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ALT_HOLD": 2,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "GUIDED_NOGPS": 20,
}
BEHAVIOUR = {
    "STABILIZE": "stabilized",
    "ALT_HOLD": "althold",
    "GUIDED": "offboard",
    "LOITER": "poshold",
    "RTL": "land",  # no mission layer: returns where it is, i.e. lands
    "LAND": "land",
    "GUIDED_NOGPS": "offboard",
}
NEEDS_POSITION = ("GUIDED", "LOITER", "RTL")
GUID_OPTION_THRUST = 8


def ardupilot_params(hover: float) -> ParamTable:
    return ParamTable(
        [
            ParamSpec("MOT_THST_HOVER", round(hover, 3), lo=0.125, hi=0.6875, doc="hover thrust"),
            ParamSpec("GUID_TIMEOUT", 3.0, lo=0.1, hi=5.0, doc="attitude target timeout [s]"),
            ParamSpec("GUID_OPTIONS", 0, is_int=True, lo=0, hi=1023, doc="bit 3 (8): thrust, not climb rate"),
            ParamSpec("WPNAV_SPEED_UP", 250.0, lo=10.0, hi=1000.0, doc="[cm/s]"),
            ParamSpec("WPNAV_SPEED_DN", 150.0, lo=10.0, hi=500.0, doc="[cm/s]"),
            ParamSpec("LAND_SPEED", 50.0, lo=30.0, hi=200.0, doc="[cm/s]"),
            ParamSpec("DISARM_DELAY", 10, is_int=True, lo=0, hi=127, doc="[s]"),
            ParamSpec("ANGLE_MAX", 3000, is_int=True, lo=1000, hi=8000, doc="[cdeg]"),
            # the roll loop as ArduCopter's defaults have it (AC_AttitudeControl_Multi); the inner loop here is
            # a P -> PID of its own: these are reported, as a real ArduCopter reports them
            ParamSpec("ATC_INPUT_TC", 0.15, lo=0.0, hi=1.0, doc="attitude input shaping time constant [s]"),
            ParamSpec("ATC_ANG_RLL_P", 4.5, lo=3.0, hi=12.0),
            ParamSpec("ATC_RAT_RLL_P", 0.135, lo=0.01, hi=0.5),
            ParamSpec("ATC_RAT_RLL_I", 0.135, lo=0.01, hi=2.0),
            ParamSpec("ATC_RAT_RLL_D", 0.0036, lo=0.0, hi=0.05),
            ParamSpec("ATC_RATE_FF_ENAB", 1, is_int=True, lo=0, hi=1),
            ParamSpec("SYSID_THISMAV", 1, is_int=True, lo=1, hi=255),
        ],
        bytewise_ints=False,
    )


@dataclass
class _GuidedTarget:
    q: tuple[float, float, float, float] | None
    rates: tuple[float, float, float] | None
    value: float  # climb-rate command or thrust
    use_thrust: bool


@dataclass
class ArduPilotAutopilot(Autopilot):
    sysid: int = 1
    compid: int = 1
    ekf_ready_s: float = 2.0
    _target: _GuidedTarget | None = None

    def __post_init__(self) -> None:
        self.mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
        super().__post_init__()

    def initial_mode(self) -> str:
        return "STABILIZE"

    def ekf_ready(self, now_s: float) -> bool:
        return now_s >= self.ekf_ready_s

    def custom_mode(self) -> int:
        return MODES[self.mode]

    def base_mode(self) -> int:
        return 0xD9 if self.armed else 0x59

    def _by_number(self, number: int) -> str | None:
        for name, n in MODES.items():
            if n == number:
                return name
        return None

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        return self._by_number(int(custom_mode))

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> str | None:
        return self._by_number(int(p2))

    def offboard_modes(self) -> tuple[str, ...]:
        return ("GUIDED", "GUIDED_NOGPS")

    def land_mode(self) -> str:
        return "LAND"

    def hold_mode(self) -> str:
        return "LOITER"

    def behaviour(self, mode: str) -> str:
        return BEHAVIOUR[mode]

    def check_mode_change(self, mode: str, now_s: float) -> str | None:
        if mode in NEEDS_POSITION and not self.ekf_ready(now_s):
            return f"Mode change to {mode} failed: requires position"
        return None

    def check_arm(self, now_s: float) -> str | None:
        if not self.ekf_ready(now_s):
            return "PreArm: EKF3 not ready: waiting for the filter to converge"
        if self.mode in ("LAND", "RTL"):
            return "Arm: Mode not armable"
        return None

    def offboard_timeout_s(self) -> float:
        return self.params["GUID_TIMEOUT"]

    def offboard_lost(self, now_s: float) -> None:
        # ArduPilot does not leave the mode: after GUID_TIMEOUT it levels and holds its altitude (zero climb)
        if self._target is not None:
            self.event(now_s, "failsafe", "Guided attitude target timed out: level, zero climb rate", severity=4)
            self.count("failsafe_guided_timeout")
            self._target = None

    def disarm_after_landing_s(self) -> float:
        return 0.5 if self.behaviour(self.mode) == "land" else float(self.params["DISARM_DELAY"])

    def land_speed_m_s(self) -> float:
        return self.params["LAND_SPEED"] / 100.0

    def tilt_max_rad(self) -> float:
        return math.radians(self.params["ANGLE_MAX"] / 100.0)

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

    def offboard_setpoint(self, dt_s: float, now_s: float, state: RigidState) -> InnerSetpoint | None:
        assert self._hold is not None
        t = self._target
        if t is None:
            # no target yet, or timed out: level attitude at the current heading, zero climb rate
            sp = self._hold.setpoint(dt_s, state, climb_rate_m_s=0.0, level=True)
            return sp
        if t.use_thrust:
            q = t.q if t.q is not None else state.q
            cos_tilt = max(0.5, body_z_ned(q)[2])  # ArduPilot's angle boost, limited as it limits it
            return InnerSetpoint(t.q, min(1.0, t.value / cos_tilt), t.rates)
        if t.value >= 0.5:
            climb = (t.value - 0.5) * 2.0 * self.params["WPNAV_SPEED_UP"] / 100.0
        else:
            climb = (t.value - 0.5) * 2.0 * self.params["WPNAV_SPEED_DN"] / 100.0
        alt = self._hold.setpoint(dt_s, state, climb_rate_m_s=climb, hold_xy=False)
        if t.q is None:
            return InnerSetpoint(None, alt.collective, t.rates)
        return InnerSetpoint(t.q, alt.collective, t.rates)
