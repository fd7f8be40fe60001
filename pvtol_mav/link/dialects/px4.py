"""PX4: OFFBOARD (main mode 6) entered by DO_SET_MODE once setpoints stream; ``thrust`` is the raw collective."""

from __future__ import annotations

from typing import Any

from pvtol_mav.link.dialects.base import MSG_MANUAL_CONTROL, MSG_RC_CHANNELS, Dialect
from pvtol_mav.link.dialects.sticks import PX4_RC
from pvtol_mav.link.samples import VehicleStatus

MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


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

    async def enter_offboard(self, link: Any) -> None:
        await link.command(176, 1, 6, 0)

    async def land(self, link: Any) -> None:
        await link.command(176, 1, 4, 6)  # AUTO.LAND

    async def hold(self, link: Any) -> None:
        await link.command(176, 1, 4, 3)  # AUTO.LOITER
