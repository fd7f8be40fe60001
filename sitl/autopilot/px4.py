"""PX4 flavour: modes encoded as ``main << 16 | sub << 24``, OFFBOARD only with a recent setpoint, loss after
COM_OF_LOSS_T, ``thrust`` as the raw normalised collective."""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.base import Autopilot
from sitl.autopilot.rc import PITCH, ROLL, THROTTLE, YAW, px4_channel, px4_rc_params
from sitl.autopilot.setpoint import addressed_to_us, finite, unit_quaternion
from sitl.autopilot.vocabulary import (
    ATTITUDE_IGNORE,
    COMPID,
    IGNORE_PITCH_RATE,
    IGNORE_ROLL_RATE,
    IGNORE_YAW_RATE,
    LANDED_ON_GROUND,
    TEMPORARILY_REJECTED,
    THROTTLE_IGNORE,
    THRUST_BODY_SET,
    Behaviour,
    EventKind,
    FlavourTable,
    Param,
    StickSource,
)
from sitl.inner_loop import InnerLoopParams, InnerSetpoint
from sitl.params import ParamSpec, ParamTable
from sitl.plants.base import RigidState
from sitl.plants.quad import PX4_SIH_QUAD
from sitl.px4_events import (
    AUTO_PREFLIGHT,
    EXTERNAL_COMMAND,
    FAILSAFE,
    FAILSAFE_ACTION,
    LANDING,
    NAVIGATION_MODE,
    EventSender,
)

MAV_AUTOPILOT_PX4: int = mavlink.MAV_AUTOPILOT_PX4
ARM_NO_OFFBOARD_SIGNAL = "Arming denied: no offboard signal"
OFFBOARD_MODE_GROUP, HEALTH_SYSTEM = 1 << 14, 20  # navigation_mode_group_t of NAVIGATION_STATE_OFFBOARD (14)
DISARM_REASONS = {"offboard loss": FAILSAFE, "auto-disarm after landing": LANDING,
                  "auto-disarm: no take-off": AUTO_PREFLIGHT}  # fmt: skip

# name -> (main, sub)
MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.LOITER": (4, 3),
    "AUTO.LAND": (4, 6),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
BEHAVIOUR: dict[str, Behaviour] = {
    "MANUAL": "stabilized",
    "STABILIZED": "stabilized",
    "ALTCTL": "althold",
    "POSCTL": "poshold",
    "AUTO.LOITER": "poshold",
    "AUTO.LAND": "land",
    "OFFBOARD": "offboard",
}
# COM_OBL_RC_ACT -> mode (None: disarm)
LOSS_ACTIONS: dict[int, str | None] = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "STABILIZED",
    3: "AUTO.LAND",  # return: no mission layer here, it lands where it is
    4: "AUTO.LAND",
    5: "AUTO.LOITER",
    6: None,
    7: None,
}


# The inner loop of PX4 v1.15 on the SIH quad, in the built-in loop's units (angular acceleration per rate error):
# mc_rate_control's MC_ROLLRATE_P 0.15, _I 0.2, _D 0.003 (MC_ROLLRATE_K 1) act on a normalised torque; the control
# allocator scales a unit roll torque to +-0.707 per rotor (ControlAllocationPseudoInverse.cpp: column norm^2 =
# rotors / 2), which SIH turns into SIH_L_ROLL 0.2 m * SIH_T_MAX 5 N * 4 * 0.707 = 2.83 N m, 113 rad/s^2 on SIH_IXX
# 0.025 kg m^2. MC_ROLL_P 6.5; gyro and D-term filters IMU_GYRO_CUTOFF 40 Hz (a 2nd-order Butterworth,
# LowPassFilter2p) and IMU_DGYRO_CUTOFF 30 Hz (an AlphaFilter on the unfiltered rates' derivative:
# sensors/vehicle_angular_velocity/VehicleAngularVelocity.hpp). The loop runs at SIH's rate, min(IMU_GYRO_RATEMAX
# 800, IMU_INTEG_RATE 250) = 250 Hz in the SITL (simulator_sih/sih.cpp lockstep_loop; the parameters in the real
# SITL's ulog); the rate loop on the gyro of the same step (vehicle_angular_velocity: timestamp = timestamp_sample),
# the attitude loop on an attitude as late as EKF2's vehicle_attitude is in the boot (PX4_ATTITUDE_LAG below:
# ``attitude_delay_samples`` 0, 1 or 2, PX4_SIH_INNER_LOOP holding the most common, 0). Noise-free the built-in's
# 10-degree roll step then overshoots 9.6, 11.3, 13.1 % (0.16 s rise), the real SIH's by lag 8.5-11.0 % (median
# 9.05 %, 18 boots), 10.4-14.8 % (11.9 %, 10 boots), 14.6-14.7 % (2 boots): docs/fidelity.md, "The roll step".
# SIH's numbers from the plant: SIH_L_ROLL is the X-frame arm over sqrt(2), SIH_T_MAX, SIH_IXX
_Q = PX4_SIH_QUAD
_PX4_TORQUE_PER_UNIT = (_Q.arm_m / math.sqrt(2.0)) * _Q.thrust_max_n * 4 * math.sqrt(0.5) / _Q.inertia_kg_m2[0]
PX4_SIH_INNER_LOOP = InnerLoopParams.from_autopilot(
    6.5,
    (0.15, 0.2, 0.003),
    _PX4_TORQUE_PER_UNIT,
    40.0,
    30.0,
    loop_hz=250.0,
    attitude_delay_samples=0,
    gyro_filter_poles=2,
    d_on_raw_rates=True,
)
# The attitude's lag is the real SIH's boot's (docs/fidelity.md, "The roll step"): sensors/vehicle_imu publishes
# its integral in the step of the gyro sample or, once its accel and gyro queues have slipped apart (VehicleIMU::Run
# publishes when both integrators are ready), one or two steps later, and EKF2's vehicle_attitude with it
# (timestamp - timestamp_sample 0, 4 or 8 ms in the ulog, one value all through each flight, flipping now and then
# on the ground, more often on a loaded machine); the fraction of boots whose roll step had each lag (18, 10 and 2 of
# 30 boots, 10 of them beside two busy loops: the 8 ms lag only there):
PX4_ATTITUDE_LAG: tuple[float, float, float] = (0.6, 0.33, 0.07)


def px4_attitude_lag(seed: int) -> int:
    """The attitude's lag (0, 1 or 2 steps) of the boot ``seed``, drawn as the real SIH's boots fall."""
    u, p = random.Random(f"{seed}/px4-attitude-lag").random(), PX4_ATTITUDE_LAG
    return 0 if u < p[0] else 1 if u < p[0] + p[1] else 2


def px4_sih_inner_loop(lag: int) -> InnerLoopParams:
    """PX4's inner loop on SIH with EKF2's attitude ``lag`` steps late (0, 1 or 2)."""
    return dataclasses.replace(PX4_SIH_INNER_LOOP, attitude_delay_samples=lag)


def px4_params(hover: float, range_aid: bool = False) -> ParamTable:
    """``range_aid``: EKF2's conditional range aid is on (the ``px4-stock`` estimate: PX4's default,
    ``EKF2_RNG_CTRL`` 1); off, 0 (the ``gps`` estimate)."""
    return ParamTable(
        [
            ParamSpec("EKF2_RNG_CTRL", 1 if range_aid else 0, is_int=True, lo=0, hi=2, doc="range aid"),
            ParamSpec("MPC_THR_HOVER", round(hover, 3), lo=0.1, hi=0.8, doc="hover thrust"),
            ParamSpec("COM_OF_LOSS_T", 1.0, lo=0.0, hi=60.0, doc="offboard loss timeout [s]"),
            ParamSpec("COM_OBL_RC_ACT", 4, is_int=True, lo=0, hi=7, doc="offboard loss action"),
            ParamSpec("COM_DISARM_LAND", 2.0, lo=-1.0, hi=20.0, doc="disarm after landing [s]"),
            ParamSpec("COM_DISARM_PRFLT", 10.0, lo=-1.0, hi=20.0, doc="disarm without take-off [s]"),
            ParamSpec("MPC_LAND_SPEED", 0.7, lo=0.2, hi=2.0, doc="landing speed [m/s]"),
            ParamSpec("MPC_TILTMAX_AIR", 45.0, lo=20.0, hi=89.0, doc="max tilt [deg]"),
            ParamSpec("MC_ROLL_P", 6.5, lo=0.0, hi=12.0),
            ParamSpec("MC_PITCH_P", 6.5, lo=0.0, hi=12.0),
            ParamSpec("MC_ROLLRATE_MAX", 220.0, lo=0.0, hi=1800.0),
            ParamSpec("MC_ROLLRATE_P", 0.15, lo=0.01, hi=0.5),  # PX4 v1.15 defaults (mc_rate_control)
            ParamSpec("MC_ROLLRATE_I", 0.2, lo=0.0, hi=10.0),
            ParamSpec("MC_ROLLRATE_D", 0.003, lo=0.0, hi=0.01),
            ParamSpec("MC_ROLLRATE_K", 1.0, lo=0.01, hi=5.0),
            ParamSpec("THR_MDL_FAC", 0.0, lo=0.0, hi=1.0, doc="thrust model factor"),
            ParamSpec("MAV_SYS_ID", 1, is_int=True, lo=1, hi=250),
            # SIH's downward rangefinder, exact, published at 50 Hz (simulator_sih/sih.cpp send_dist_snsr)
            ParamSpec("SIH_DISTSNSR_MIN", 0.0, lo=0.0, hi=10.0, doc="rangefinder min [m]"),
            ParamSpec("SIH_DISTSNSR_MAX", 100.0, lo=0.0, hi=1000.0, doc="rangefinder max [m]"),
            *px4_rc_params(),  # the RC map and calibration as its SITL has them (sitl.autopilot.rc)
        ],
        bytewise_ints=True,
    )


@dataclass
class Px4Autopilot(Autopilot):
    """``px4_events``: what it says goes out as PX4 v1.15's events (EVENT) as well, the STATUSTEXTs only to ground
    stations (the runner's); None: STATUSTEXT only, on every link, as before."""

    # a refused arming is TEMPORARILY_REJECTED, as PX4's commander answers it
    TABLE: ClassVar[FlavourTable] = FlavourTable(
        "px4", MAV_AUTOPILOT_PX4, TEMPORARILY_REJECTED, "POSCTL", "AUTO.LAND", "AUTO.LOITER", BEHAVIOUR,
        offboard_timeout_s=Param("COM_OF_LOSS_T"), land_speed_m_s=Param("MPC_LAND_SPEED"),
        stick_tilt_max_deg=Param("MPC_MAN_TILT_MAX"), disarm_after_landing_s=Param("COM_DISARM_LAND"),
        disarm_preflight_s=Param("COM_DISARM_PRFLT"),
    )  # fmt: skip
    sysid: int = 1
    compid: int = COMPID
    px4_events: EventSender | None = None
    _next_checks_s: float = 0.0
    _stick_source: StickSource | None = None  # COM_RC_IN_MODE 2 and 3: the first of "rc" and "joystick" to come

    # ---- what PX4 says as events (commander: Commander.cpp, HealthAndArmingChecks; sitl.px4_events) -----------
    def _say(self, now_s: float, name: str, *args: int) -> None:
        if self.px4_events is not None:
            self.px4_events.send(now_s, name, *args)

    def tick(self, now_s: float, state: RigidState) -> None:
        super().tick(now_s, state)
        if self.px4_events is not None and now_s >= self._next_checks_s:
            self._next_checks_s = now_s + 0.1  # the commander runs its arming checks at 10 Hz
            checks = "ready" if self.boot is None else self.boot.stage(now_s).checks
            self.px4_events.checks(now_s, checks)

    def set_mode(self, mode: str, now_s: float, state: RigidState, reason: str = "") -> str | None:
        refusal = super().set_mode(mode, now_s, state, reason)
        if refusal is not None:
            main, sub = MODES[mode]
            self._say(now_s, "commander_modeswitch_not_avail", (main << 16) | (sub << 24), NAVIGATION_MODE[mode])
        return refusal

    def arm(self, now_s: float, force: bool, state: RigidState) -> str | None:
        was = self.armed
        refusal = super().arm(now_s, force, state)
        if refusal == ARM_NO_OFFBOARD_SIGNAL:
            self._say(now_s, "check_modes_offboard_signal", OFFBOARD_MODE_GROUP, HEALTH_SYSTEM)
        if refusal is not None:
            self._say(now_s, "commander_arm_denied_resolve_failures")
        elif not was:
            self._say(now_s, "commander_armed_by", EXTERNAL_COMMAND)
        return refusal

    def disarm(self, now_s: float, force: bool, reason: str = "") -> str | None:
        was = self.armed
        refusal = super().disarm(now_s, force, reason)
        if refusal is not None:
            self._say(now_s, "commander_disarm_denied_not_landed")
        elif was:
            self._say(now_s, "commander_disarmed_by", DISARM_REASONS.get(reason, EXTERNAL_COMMAND))
        return refusal

    def event(self, now_s: float, kind: EventKind, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        super().event(now_s, kind, text, severity)
        if kind == "takeoff":
            self._say(now_s, "commander_takeoff_detected")
        elif kind == "landing":
            self._say(now_s, "commander_landing_detected")

    def custom_mode(self) -> int:
        main, sub = MODES[self.mode]
        return (main << 16) | (sub << 24)

    def base_mode(self) -> int:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        kind = BEHAVIOUR[self.mode]
        if kind in ("stabilized", "althold", "poshold"):
            flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if kind in ("poshold", "offboard", "land"):
            flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode.startswith("AUTO"):
            flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return int(flags)

    def decode(self, main: int, sub: int) -> str | None:
        for name, (m, s) in MODES.items():
            if m == main and (s == sub or (m != 4 and sub == 0) or (m == 4 and s == sub)):
                return name
        return None

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return self.decode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> str | None:
        if not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return self.decode(int(p2), int(p3))

    # ---- the pilot's sticks as PX4 reads them (sitl.autopilot.rc) --------------------------------------------
    def _takes(self, source: StickSource) -> bool:
        """COM_RC_IN_MODE: 0 RC only (with a calibration, RC_CHAN_CNT > 0), 1 joystick only, 2 and 3 the first
        source to come (3 keeps it until reboot; 2's fallback when it is lost is not modelled), 4 none."""
        mode = int(self.params["COM_RC_IN_MODE"])
        if source == "rc" and self.params["RC_CHAN_CNT"] <= 0:
            return False
        if mode in (2, 3):
            self._stick_source = self._stick_source or source
            return self._stick_source == source
        return (mode, source) in ((0, "rc"), (1, "joystick"))

    def _channel(self, function: str) -> float:
        """``get_rc_value`` of RC_MAP_<function>: 0 unmapped."""
        p = self.params
        n = int(p[f"RC_MAP_{function}"])
        if n == 0:
            return 0.0
        return px4_channel(self.rc_pulse(n), p[f"RC{n}_MIN"], p[f"RC{n}_TRIM"], p[f"RC{n}_MAX"], p[f"RC{n}_REV"],
                           p[f"RC{n}_DZ"])  # fmt: skip

    def sticks_from_rc(self, now_s: float) -> None:
        """``manual_control_setpoint`` from RC, where PX4 takes RC: pitch forward + (high pulse, RCn_REV 1)."""
        if not self._takes("rc"):
            return
        p = self.pilot
        p.roll, p.pitch, p.yaw = self._channel(ROLL), self._channel(PITCH), self._channel(YAW)
        p.throttle = (self._channel(THROTTLE) + 1.0) / 2.0
        p.t_s = now_s

    def manual_control(self, x: int, y: int, z: int, r: int, now_s: float) -> None:
        """A joystick's MANUAL_CONTROL, where PX4 takes one: x pitch forward +, y roll, z throttle, r yaw."""
        if not self._takes("joystick"):
            return
        p = self.pilot
        p.pitch, p.roll, p.yaw = x / 1000.0, y / 1000.0, r / 1000.0
        p.throttle = min(1.0, max(0.0, z / 1000.0))
        p.t_s = now_s

    def althold_lean_rad(self, stick: float) -> float:
        """ALTCTL (FlightTaskManualAltitude, StickTiltXY): the stick scales an acceleration of up to
        tan(MPC_MAN_TILT_MAX) g, so the lean is atan(stick tan(max)) (7.97 deg for a fifth of the stick; the real
        SIH's ALTCTL: 7.94); STABILIZED is linear."""
        return math.atan(stick * math.tan(self.stick_tilt_max_rad()))

    def check_mode_change(self, mode: str, now_s: float) -> str | None:
        if mode == "OFFBOARD" and not self.offboard_available(now_s):
            return "Switching to Offboard is currently not available: no setpoints streaming"
        return None

    def offboard_available(self, now_s: float) -> bool:
        """As PX4 v1.15 decides it (commander/HealthAndArmingChecks/checks/offboardCheck.cpp): the last setpoint is
        younger than COM_OF_LOSS_T; no rate over a window (one setpoint then the switch, MAVSDK's pattern, is
        enough). Position and velocity setpoints, which would also need a valid local position, are not taken."""
        return self.setpoint_recent(now_s, self.params["COM_OF_LOSS_T"])

    def check_arm(self, now_s: float) -> str | None:
        refusal = self.boot_refusal(now_s)
        if refusal is not None:
            return refusal
        if self.landed_state != LANDED_ON_GROUND:
            return "Arming denied: not landed"
        if self.mode == "OFFBOARD" and not self.offboard_available(now_s):
            return ARM_NO_OFFBOARD_SIGNAL
        if self.mode == "AUTO.LAND":
            return "Arming denied: not in an armable mode"
        return None

    def offboard_lost(self, now_s: float) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        target = LOSS_ACTIONS.get(action, "AUTO.LAND")
        self.event(now_s, "failsafe", f"Failsafe activated: no offboard signal, action {action}",
                   severity=mavlink.MAV_SEVERITY_CRITICAL)
        self._say(now_s, "commander_failsafe_enter_generic", self.custom_mode(), FAILSAFE_ACTION[target])
        self.count("failsafe_offboard_loss")
        if target is None:
            self.disarm(now_s, force=True, reason="offboard loss")
            return
        self.force_mode(target, now_s, "failsafe")

    def attitude_target(self, msg: Any, state: RigidState, now_s: float) -> InnerSetpoint | str:
        if not addressed_to_us(msg, self.sysid, self.compid):
            return "addressed to another system"
        mask = msg.type_mask
        tb = getattr(msg, "thrust_body", None)  # a MAVLink 2 extension; older dialects do not carry it
        if mask & THRUST_BODY_SET and tb is not None:
            if not finite(*tb):
                return "non-finite thrust_body"
            thrust = -tb[2]
        elif mask & THROTTLE_IGNORE:
            return "no thrust (THROTTLE_IGNORE without THRUST_BODY_SET)"
        else:
            thrust = msg.thrust
        if not finite(thrust):
            return "non-finite thrust"
        thrust = min(1.0, max(0.0, thrust))
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        if not mask & ATTITUDE_IGNORE:
            q = unit_quaternion(msg.q)
            if q is None:
                return "quaternion not unit or not finite"
            # PX4 uses only the yaw rate as a feed-forward beside an attitude
            yaw_ff = 0.0 if mask & IGNORE_YAW_RATE or not finite(rates[2]) else rates[2]
            return InnerSetpoint(q, thrust, (0.0, 0.0, yaw_ff))
        ignored = (mask & IGNORE_ROLL_RATE, mask & IGNORE_PITCH_RATE, mask & IGNORE_YAW_RATE)
        if all(ignored):
            return "attitude and all body rates ignored"
        if not finite(*rates):
            return "non-finite body rates"
        r = tuple(0.0 if ign else v for ign, v in zip(ignored, rates, strict=True))
        return InnerSetpoint(None, thrust, (r[0], r[1], r[2]))
