"""A PX4 in memory for the sequence's phases: a link whose autopilot answers what the service sends at once, in the
same event loop, without a socket — no UDP, no SITL, no simulator clock."""

from __future__ import annotations

import asyncio
import os

os.environ.setdefault("MAVLINK20", "1")

from typing import Any

from pymavlink.dialects.v20 import common as mav

from pvtol_mav.link.connection import LinkBase

PX4_OFFBOARD = 6 << 16
PX4_AUTO_LAND = (4 << 16) | (6 << 24)


class MemoryPx4(LinkBase):
    """``refuse_arms``: this many ARM commands are TEMPORARILY_REJECTED, each with a STATUSTEXT saying why;
    ``refuse_disarm``: a disarm is FAILED ("not landed"), and the autopilot's LAND then lands and disarms."""

    def __init__(self, *, refuse_arms: int = 0, refuse_disarm: bool = False, remote: str | None = None) -> None:
        super().__init__()
        self._mav = mav.MAVLink(None, srcSystem=1, srcComponent=191)
        self._ap = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self._parser = mav.MAVLink(None)
        self.sent: list[Any] = []
        self.custom_mode = 0
        self.armed = False
        self.landed_state = mav.MAV_LANDED_STATE_ON_GROUND
        self.refuse_arms = refuse_arms
        self.refuse_disarm = refuse_disarm
        self._remote = remote

    @property
    def mav(self) -> Any:
        return self._mav

    def remote_vehicle(self) -> str | None:
        return self._remote

    def send(self, msg: Any) -> None:
        self.sent.append(msg)
        if msg.get_type() == "COMMAND_LONG":
            asyncio.get_running_loop().call_soon(self._answer, msg)

    def commands(self) -> list[int]:
        return [m.command for m in self.sent if m.get_type() == "COMMAND_LONG"]

    def deliver(self, msg: Any) -> None:
        """``msg`` (encoded by ``ap``) as the service's receive path gets it: packed, parsed, dispatched."""
        self._dispatch(self._parser.decode(bytearray(msg.pack(self._ap))))

    @property
    def ap(self) -> Any:
        """The autopilot's encoder (system 1, component 1)."""
        return self._ap

    def heartbeat(self) -> None:  # the service's own: recorded, not answered
        hb = self._mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        self.sent.append(hb)

    def autopilot_heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.deliver(self._ap.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, self.custom_mode,
                                               mav.MAV_STATE_ACTIVE))  # fmt: skip

    def extended_state(self) -> None:
        self.deliver(self._ap.extended_sys_state_encode(0, self.landed_state))

    def _ack(self, cmd: Any, result: int) -> None:
        self.deliver(self._ap.command_ack_encode(cmd.command, result))

    def _answer(self, cmd: Any) -> None:
        if cmd.command == mav.MAV_CMD_DO_SET_MODE:
            self.custom_mode = (int(cmd.param2) << 16) | (int(cmd.param3) << 24)
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        elif cmd.command == mav.MAV_CMD_COMPONENT_ARM_DISARM and cmd.param1 == 1:
            if self.refuse_arms > 0:
                self.refuse_arms -= 1
                self.deliver(self._ap.statustext_encode(mav.MAV_SEVERITY_CRITICAL, b"Arming denied: not ready"))
                self._ack(cmd, mav.MAV_RESULT_TEMPORARILY_REJECTED)
                return
            self.armed = True
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        elif cmd.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if self.refuse_disarm:
                self._ack(cmd, mav.MAV_RESULT_FAILED)
                return
            self.armed = False
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        else:
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        self.autopilot_heartbeat()
        if self.custom_mode == PX4_AUTO_LAND and self.armed:  # its LAND lands and disarms the vehicle
            self.armed = False
            self.autopilot_heartbeat()
