"""ArduPilot Copter: GUIDED_NOGPS (20); ``thrust`` is a climb rate unless GUID_OPTIONS bit 3 (then a thrust,
which ArduPilot itself divides by cos(tilt): the service must not compensate twice)."""

from __future__ import annotations

from typing import Any

from pvtol_mav.link.dialects.base import Dialect
from pvtol_mav.link.samples import VehicleStatus

MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 20: "GUIDED_NOGPS"}
GUIDED_NOGPS = 20
GUID_OPTION_THRUST = 8


class ArduPilotDialect(Dialect):
    name = "ardupilot"
    hover_param = "MOT_THST_HOVER"
    bytewise_ints = False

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
        await link.command(176, 1, GUIDED_NOGPS)

    async def land(self, link: Any) -> None:
        await link.command(176, 1, 9)

    async def hold(self, link: Any) -> None:
        await link.command(176, 1, 2)  # ALT_HOLD: needs no position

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

    def estimate_ready(self, seen: dict[str, Any]) -> bool:
        ekf = seen.get("EKF_STATUS_REPORT")
        return super().estimate_ready(seen) and ekf is not None and ekf.flags & 0x37F == 0x37F
