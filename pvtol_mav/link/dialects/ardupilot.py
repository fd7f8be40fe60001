"""ArduPilot Copter: GUIDED_NOGPS (20); ``thrust`` is a climb rate unless GUID_OPTIONS bit 3 (then a thrust,
which ArduPilot itself divides by cos(tilt): the service must not compensate twice)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20.common import MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

from pvtol_mav.link.dialects.base import MSG_EKF_STATUS_REPORT, Dialect
from pvtol_mav.link.dialects.sticks import ARDUPILOT_RC
from pvtol_mav.link.samples import VehicleStatus

MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 20: "GUIDED_NOGPS"}
GUIDED_NOGPS = 20
GUID_OPTION_THRUST = 8


class ArduPilotDialect(Dialect):
    name = "ardupilot"
    hover_param = "MOT_THST_HOVER"
    bytewise_ints = False
    estimator_message = "EKF_STATUS_REPORT"
    estimator_msg_id = MSG_EKF_STATUS_REPORT
    inner_params = ("ATC_INPUT_TC", "ATC_ANG_RLL_P", "ATC_RAT_RLL_P", "ATC_RAT_RLL_I", "ATC_RAT_RLL_D",
                    "ATC_RATE_FF_ENAB")  # fmt: skip
    rc_convention = ARDUPILOT_RC  # RC_CHANNELS with RCMAP_* and RCn_* (it streams no MANUAL_CONTROL)

    def __init__(self) -> None:
        self.use_thrust = False
        self.speed_up_m_s = 2.5
        self.speed_down_m_s = 1.5

    @property
    def tilt_compensated_by_autopilot(self) -> bool:  # type: ignore[override]
        return self.use_thrust

    def is_offboard(self, status: VehicleStatus) -> bool:
        return status.custom_mode in (4, GUIDED_NOGPS)

    def mode_name(self, status: VehicleStatus) -> str:
        return MODES.get(status.custom_mode, f"mode{status.custom_mode}")

    async def enter_offboard(self, link: Any) -> None:
        await link.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED_NOGPS)

    async def land(self, link: Any) -> None:
        await link.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)

    async def hold(self, link: Any) -> None:
        await link.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2)  # ALT_HOLD: needs no position

    async def configure(self, link: Any) -> list[str]:
        options = int(await link.read_param("GUID_OPTIONS"))
        self.use_thrust = bool(options & GUID_OPTION_THRUST)
        self.speed_up_m_s = await link.read_param("WPNAV_SPEED_UP") / 100.0
        self.speed_down_m_s = await link.read_param("WPNAV_SPEED_DN") / 100.0
        if self.use_thrust:
            return ["ArduPilot GUID_OPTIONS bit 3 set: thrust sent as collective thrust; ArduPilot applies its "
                    "own angle boost, so the service sends r1 + 1 without dividing by cos(roll)"]  # fmt: skip
        return [f"ArduPilot GUID_OPTIONS bit 3 clear: thrust is a climb rate (0.5 holds; up to "
                f"{self.speed_up_m_s:g} m/s up, {self.speed_down_m_s:g} m/s down): the altitude law's output is "
                "sent as a climb-rate demand and ArduPilot's own altitude loop flies it"]  # fmt: skip

    def thrust_field(self, collective: float, climb_rate_m_s: float) -> float:
        if self.use_thrust:
            return collective
        if climb_rate_m_s >= 0:
            return min(1.0, 0.5 + climb_rate_m_s / (2.0 * self.speed_up_m_s))
        return max(0.0, 0.5 + climb_rate_m_s / (2.0 * self.speed_down_m_s))

    def attitude_p(self, params: dict[str, float]) -> float | None:
        """AC_AttitudeControl shapes the attitude target with the time constant ATC_INPUT_TC (its rate feed-forward
        on, ATC_RATE_FF_ENAB): the roll follows a setpoint like a first-order lag of gain 1 / ATC_INPUT_TC; without
        the shaping (TC 0 or feed-forward off) the angle loop ATC_ANG_RLL_P does."""
        tc, ff = params.get("ATC_INPUT_TC"), params.get("ATC_RATE_FF_ENAB", 1.0)
        if tc is not None and tc > 0.01 and ff:
            return min(30.0, 1.0 / tc)
        p = params.get("ATC_ANG_RLL_P")
        return p if p is not None and 0.5 <= p <= 30.0 else None
