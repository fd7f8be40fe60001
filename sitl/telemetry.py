"""Building the messages the emulated autopilot streams, from the (measured) state and the autopilot."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.base import Autopilot
from sitl.geometry import euler_from_quat
from sitl.plants.base import RigidState

MAV_TYPE_QUADROTOR: int = mavlink.MAV_TYPE_QUADROTOR
MAV_STATE_STANDBY: int = mavlink.MAV_STATE_STANDBY
MAV_STATE_ACTIVE: int = mavlink.MAV_STATE_ACTIVE
MAVLINK_VERSION = 3  # HEARTBEAT's mavlink_version (the protocol's, not in pymavlink's enums)
# SYS_STATUS's sensors: gyro, accelerometer, magnetometer, barometer, GPS, motor outputs, RC receiver, AHRS
SENSORS: int = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    | mavlink.MAV_SYS_STATUS_AHRS
)
EARTH_RADIUS_M = 6_378_137.0

# default intervals [s]; SET_MESSAGE_INTERVAL changes them
DEFAULT_INTERVALS: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 0.02,
    "ATTITUDE_QUATERNION": 0.02,
    "LOCAL_POSITION_NED": 0.02,
    "GLOBAL_POSITION_INT": 0.1,
    "EXTENDED_SYS_STATE": 0.2,
    "RC_CHANNELS": 0.2,
    "HOME_POSITION": 2.0,
    "BATTERY_STATUS": 1.0,
    "VFR_HUD": 0.25,
    "ATTITUDE_TARGET": 0.1,
    "DISTANCE_SENSOR": 0.0,  # sent only by a flavour with a rangefinder (PX4 SIH's)
}
ARDUPILOT_EXTRA = {"EKF_STATUS_REPORT": 0.5}
# PX4's onboard link streams ESTIMATOR_STATUS at 1 Hz and DISTANCE_SENSOR at 10 Hz (mavlink_main.cpp,
# MODE_ONBOARD); MANUAL_CONTROL (its manual_control_setpoint) only when asked for
PX4_EXTRA = {"ESTIMATOR_STATUS": 1.0, "MANUAL_CONTROL": 0.0, "DISTANCE_SENSOR": 0.1}
STICKS_LOST_S = 0.5  # PX4's COM_RC_LOSS_T: no stick input for this long and it publishes no manual_control_setpoint
PREARM_CHECK: int = mavlink.MAV_SYS_STATUS_PREARM_CHECK
# estimator flags as the real autopilots set them (notes/real-sitl.md): ArduPilot's EKF without a rangefinder
# 0x33f (never POS_VERT_AGL 0x40), 0xa7 while aligning; PX4's EKF2 0x37f with GPS, 0xe4 while dead-reckoning
EKF_FLAGS = {"ardupilot": (0x33F, 0xA7), "px4": (0x37F, 0xE4)}


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float


PX4_HOME = Home(47.397742, 8.545594, 488.0)  # PX4 SITL's default
ARDUPILOT_HOME = Home(-35.363261, 149.165230, 584.0)  # ArduPilot SITL's CMAC


def global_position(home: Home, pos_ned: tuple[float, float, float]) -> tuple[int, int, int, int]:
    """(lat e7, lon e7, alt mm AMSL, relative alt mm) for a NED offset from home (flat earth)."""
    n, e, d = pos_ned
    lat = home.lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return int(lat * 1e7), int(lon * 1e7), int((home.alt_m - d) * 1000), int(-d * 1000)


def build(name: str, mav: Any, s: RigidState, ap: Autopilot, t_s: float, home: Home, extra: dict[str, Any]) -> Any:
    """The message ``name`` as it is now, or None when the autopilot would not send it (e.g. no position yet)."""
    ms = int(t_s * 1000) & 0xFFFFFFFF
    if name == "HEARTBEAT":
        status = MAV_STATE_ACTIVE if ap.armed else MAV_STATE_STANDBY
        return mav.heartbeat_encode(MAV_TYPE_QUADROTOR, ap.TABLE.mav_autopilot, ap.base_mode(), ap.custom_mode(),
                                    status, MAVLINK_VERSION)
    if name == "SYS_STATUS":
        sensors = SENSORS
        health = sensors | (PREARM_CHECK if extra.get("prearm_ok", True) else 0)
        # ArduPilot marks the pre-arm bit present and enabled (arming checks on); PX4 only sets its health bit
        present = sensors | (PREARM_CHECK if ap.TABLE.name == "ardupilot" else 0)
        return mav.sys_status_encode(present, present, health, 200, 16200, -1, 90, 0, 0, 0, 0, 0, 0)
    if name == "ATTITUDE":
        r, p, y = euler_from_quat(s.q)
        wx, wy, wz = s.rates_frd_rad_s
        return mav.attitude_encode(ms, r, p, y, wx, wy, wz)
    if name == "ATTITUDE_QUATERNION":
        wx, wy, wz = s.rates_frd_rad_s
        return mav.attitude_quaternion_encode(ms, *s.q, wx, wy, wz, [0.0, 0.0, 0.0, 0.0])
    if name == "LOCAL_POSITION_NED":
        if not extra.get("position_valid", True):
            return None
        return mav.local_position_ned_encode(ms, *s.pos_ned_m, *s.vel_ned_m_s)
    if name == "GLOBAL_POSITION_INT":
        if not extra.get("position_valid", True):
            return None
        lat, lon, alt, rel = global_position(home, s.pos_ned_m)
        cvx, cvy, cvz = (int(v * 100) for v in s.vel_ned_m_s)
        hdg = int((math.degrees(euler_from_quat(s.q)[2]) % 360.0) * 100)
        return mav.global_position_int_encode(ms, lat, lon, alt, rel, cvx, cvy, cvz, hdg)
    if name == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(0, ap.landed_state)
    if name == "RC_CHANNELS":  # the RC input as it comes in, before the autopilot's calibration
        mode_us = extra.get("mode_channel_us", 1000)
        return mav.rc_channels_encode(ms, 18, *(ap.rc_pulse(n, mode_us) for n in range(1, 19)), 255)
    if name == "MANUAL_CONTROL":  # PX4: manual_control_setpoint, the sticks its modes fly (RC or joystick)
        pl = ap.pilot
        if t_s - pl.t_s > STICKS_LOST_S:
            return None
        return mav.manual_control_encode(getattr(ap, "sysid", 1), round(1000 * pl.pitch), round(1000 * pl.roll),
                                         round(1000 * pl.throttle), round(1000 * pl.yaw), 0)  # fmt: skip
    if name == "HOME_POSITION":
        return mav.home_position_encode(
            int(home.lat_deg * 1e7), int(home.lon_deg * 1e7), int(home.alt_m * 1000), 0.0, 0.0, 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        )  # fmt: skip
    if name == "BATTERY_STATUS":
        return mav.battery_status_encode(0, 0, 0, 2500, [4050, 4050, 4050, 4050] + [65535] * 6, -1, -1, -1, 90)
    if name == "VFR_HUD":
        vx, vy, vz = s.vel_ned_m_s
        hdg = int(math.degrees(euler_from_quat(s.q)[2]) % 360.0)
        thr = int(100 * extra.get("collective", 0.0))
        return mav.vfr_hud_encode(math.hypot(vx, vy), math.hypot(vx, vy), hdg, thr, home.alt_m - s.pos_ned_m[2], -vz)
    if name == "ATTITUDE_TARGET":
        sp = ap.offboard_sp
        if sp is None or sp.q is None:
            return None
        rates = sp.rates_frd_rad_s or (0.0, 0.0, 0.0)
        return mav.attitude_target_encode(ms, 0, list(sp.q), *rates, sp.collective)
    if name == "DISTANCE_SENSOR":  # SIH's: the true slant range, whole cm (PX4's stream truncates m * 100)
        rng = extra.get("range")
        if rng is None:
            return None
        d_m, lo_m, hi_m = rng
        cm = 65535 if d_m > hi_m else int(max(d_m, lo_m) * 100.0)  # out of range: UINT16_MAX, as SIH sends it
        return mav.distance_sensor_encode(ms, int(lo_m * 100), int(hi_m * 100), cm, mavlink.MAV_DISTANCE_SENSOR_LASER,
                                          0, mavlink.MAV_SENSOR_ROTATION_PITCH_270, 0, 0.0, 0.0,
                                          [0.0, 0.0, 0.0, 0.0], 0)  # fmt: skip
    if name in ("EKF_STATUS_REPORT", "ESTIMATOR_STATUS"):
        good, early = EKF_FLAGS[ap.TABLE.name]
        flags = extra.get("estimator_flags", good if extra.get("position_valid", True) else early)
        if name == "EKF_STATUS_REPORT":
            return mav.ekf_status_report_encode(flags, 0.1, 0.1, 0.1, 0.1, 0.0)
        return mav.estimator_status_encode(int(t_s * 1e6), flags, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.5, 0.5)
    raise KeyError(name)
