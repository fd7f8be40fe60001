"""PX4: OFFBOARD (main mode 6) entered by DO_SET_MODE once setpoints stream; ``thrust`` is the raw collective."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20.common import MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

from pvtol_mav.link.dialects.base import (
    MSG_MANUAL_CONTROL,
    MSG_RC_CHANNELS,
    UNUSED_STREAMS,
    Dialect,
    read_optional,
)
from pvtol_mav.link.dialects.sticks import PX4_RC
from pvtol_mav.link.samples import VehicleStatus

MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


# EKF2_RNG_CTRL 1 (PX4's default): measured on PX4 v1.15 SIH against its truth (docs/fidelity.md, "PX4 SIH's estimate
# with stock parameters"), the height estimate sank 0.02-0.10 m/s while the range aid was on
RANGE_AID_ADVICE = (
    "PX4's conditional range aid is on (EKF2_RNG_CTRL 1): on PX4 SIH its height estimate sank 0.02-0.10 m/s against "
    "the truth while it was on (a '1 m' hover flown at 1.3-2.6 m); unless the rangefinder is trusted, set "
    "EKF2_RNG_CTRL 0 (param set EKF2_RNG_CTRL 0). The touchdown is checked by the thrust's settle either way"
)
RANGE_AID_HELD = (
    "PX4's conditional range aid is on (EKF2_RNG_CTRL 1): on PX4 SIH its height estimate sank 0.02-0.10 m/s against "
    "the truth while it was on; below {m:g} m the service holds its height on the rangefinder itself "
    "(control.range_height_m), above it set EKF2_RNG_CTRL 0 (param set EKF2_RNG_CTRL 0)"
)

# what PX4 v1.15 SIH streams on its offboard port (14540, MAVLink mode "onboard") from boot and no flight reads,
# beside UNUSED_STREAMS: some 330 messages a second in all, half of them these (docs/performance/index.md)
PX4_UNUSED_STREAMS = {**UNUSED_STREAMS, 24: "GPS_RAW_INT", 29: "SCALED_PRESSURE", 36: "SERVO_OUTPUT_RAW",
                      42: "MISSION_CURRENT", 85: "POSITION_TARGET_LOCAL_NED", 105: "HIGHRES_IMU",
                      132: "DISTANCE_SENSOR", 141: "ALTITUDE", 241: "VIBRATION", 331: "ODOMETRY",
                      12901: "OPEN_DRONE_ID_LOCATION", 12904: "OPEN_DRONE_ID_SYSTEM"}  # fmt: skip


class Px4Dialect(Dialect):
    name = "px4"
    hover_param = "MPC_THR_HOVER"
    tilt_compensated_by_autopilot = False
    bytewise_ints = True
    inner_params = ("MC_ROLL_P", "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_ROLLRATE_K")
    # its modes fly manual_control_setpoint (RC or joystick, as COM_RC_IN_MODE says), streamed as MANUAL_CONTROL;
    # RC_CHANNELS with RC_MAP_* and RCn_* where it reads RC
    rc_convention = PX4_RC
    stick_messages = (MSG_RC_CHANNELS, MSG_MANUAL_CONTROL)
    unused_streams = PX4_UNUSED_STREAMS
    quiet_by_default = True  # PX4 streams all this unasked; ArduPilot next to nothing (its SRn_ rates)

    def attitude_p(self, params: dict[str, float]) -> float | None:
        """mc_att_control: roll-rate setpoint = MC_ROLL_P x attitude error."""
        p = params.get("MC_ROLL_P")
        return p if p is not None and 0.5 <= p <= 30.0 else None

    def is_offboard(self, status: VehicleStatus) -> bool:
        return (status.custom_mode >> 16) & 0xFF == 6

    def mode_name(self, status: VehicleStatus) -> str:
        main, sub = (status.custom_mode >> 16) & 0xFF, (status.custom_mode >> 24) & 0xFF
        name = MAIN.get(main, f"main{main}")
        return f"{name}.{AUTO_SUB.get(sub, sub)}" if main == 4 else name

    async def configure(self, link: Any) -> list[str]:
        """What in PX4's set-up the flight's figures depend on: its conditional range aid (said before arming)."""
        found = await read_optional(link, ("EKF2_RNG_CTRL",))
        return [RANGE_AID_ADVICE] if int(found.get("EKF2_RNG_CTRL", 0)) == 1 else []

    async def enter_offboard(self, link: Any) -> None:
        await link.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)

    async def land(self, link: Any) -> None:
        await link.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 6)  # AUTO.LAND

    async def hold(self, link: Any) -> None:
        await link.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)  # AUTO.LOITER
