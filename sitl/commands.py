"""MAVLink commands, mode requests, the parameter protocol, pilot input, PX4's event requests and TIMESYNC, as the
emulated autopilot answers them. ``CommandHandler`` is given what it needs (the autopilot, the time, the state,
where replies go and the message streams), not the whole SITL."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from pvtol_mav.link.px4_events import request_event
from sitl.autopilot.base import Autopilot
from sitl.autopilot.vocabulary import ACCEPTED, DENIED, FAILED, FORCE_ARM, TEMPORARILY_REJECTED, UNSUPPORTED
from sitl.plants.base import RigidState
from sitl.streams import autopilot_version

log = logging.getLogger(__name__)

# how many leading parameters a command must give as numbers
NEEDED_PARAMS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: 1,
    mavlink.MAV_CMD_DO_SET_MODE: 2,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: 2,
    mavlink.MAV_CMD_REQUEST_MESSAGE: 1,
}


class MessageStreams(Protocol):
    """What the command handler asks of the telemetry streams (``sitl.streams.Streams``)."""

    def set_message_interval(self, msg_id: int, interval_us: float) -> int: ...

    def send_now(self, msg_id: int, ep: Any) -> int: ...


@dataclass
class CommandHandler:
    """Answers what is addressed to the autopilot: ``now`` the simulated time [s], ``state`` the true state (the
    autopilot's modes capture it), ``count`` a counter, ``send`` a reply on an endpoint, ``on_param_changed`` a
    parameter set."""

    autopilot: Autopilot
    sysid: int
    now: Callable[[], float]
    state: Callable[[], RigidState]
    count: Callable[[str], None]
    send: Callable[[Any, Any], None]
    streams: MessageStreams
    on_param_changed: Callable[[str], None]

    def _ours(self, target: int) -> bool:
        if target in (0, self.sysid):
            return True
        self.count("rx_wrong_target")
        return False

    def command(self, ep: Any, msg: Any) -> None:
        """COMMAND_LONG / COMMAND_INT: act, then COMMAND_ACK addressed to the sender's system and component."""
        ap, now, state = self.autopilot, self.now(), self.state()
        if not self._ours(msg.target_system):
            return
        cmd = msg.command
        raw = [msg.param1, msg.param2, msg.param3, msg.param4]
        # NaN marks an unused parameter (MAVLink convention, MAVSDK sends it); infinities are never valid
        p = [0.0 if math.isnan(v) else v for v in raw]
        needed = NEEDED_PARAMS.get(cmd, 0)
        if any(math.isinf(v) for v in p) or any(math.isnan(v) for v in raw[:needed]):
            self.count("rx_nonfinite")
            result = DENIED
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(p[1]) == FORCE_ARM
            if p[0] >= 0.5:
                result = ACCEPTED if ap.arm(now, force, state) is None else ap.TABLE.arm_refusal_result
            else:
                result = ACCEPTED if ap.disarm(now, force) is None else DENIED
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = ap.mode_from_do_set_mode(p[0], p[1], p[2])
            if mode is None:
                ap.refuse(now, f"Unknown mode: {p[0]:g} {p[1]:g} {p[2]:g}")
                result = DENIED
            else:
                result = ACCEPTED if ap.set_mode(mode, now, state, "commanded") is None else TEMPORARILY_REJECTED
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            result = ACCEPTED if ap.set_mode(ap.TABLE.land_mode, now, state, "MAV_CMD_NAV_LAND") is None else DENIED
        elif cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            result = (ACCEPTED if ap.set_mode(ap.TABLE.hold_mode, now, state, "MAV_CMD_NAV_LOITER_UNLIM") is None
                      else DENIED)  # fmt: skip
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self.streams.set_message_interval(int(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self.streams.send_now(int(p[0]), ep)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self.streams.send_now(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ep)
        else:
            result = UNSUPPORTED
        self.count(f"cmd_{cmd}_{'ok' if result == ACCEPTED else 'refused'}")
        ack = ep.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.send(ack, ep)

    def set_mode(self, msg: Any) -> None:
        """SET_MODE: the flavour's mode from base_mode and custom_mode (no reply: the HEARTBEAT tells)."""
        if not self._ours(msg.target_system):
            return
        ap = self.autopilot
        mode = ap.mode_from_set_mode(msg.base_mode, msg.custom_mode)
        if mode is None:
            ap.refuse(self.now(), f"Unknown mode {msg.base_mode}/{msg.custom_mode}")
            return
        ap.set_mode(mode, self.now(), self.state(), "SET_MODE")

    def param(self, ep: Any, msg: Any) -> None:
        """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE."""
        table = self.autopilot.params
        kind = msg.get_type()
        if not self._ours(msg.target_system):
            return
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(table.order)):
                self._send_param(ep, i)
            return
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index < len(table.order):
                    self._send_param(ep, msg.param_index)
                return
            name = _name(msg.param_id)
            if name in table.values:
                self._send_param(ep, table.order.index(name))
            return
        # PARAM_SET
        name = _name(msg.param_id)
        if name not in table.values:
            self.autopilot.refuse(self.now(), f"Unknown parameter {name}")
            return
        value = table.decode(name, msg.param_value, msg.param_type)
        if not table.set(name, value):
            self.autopilot.refuse(self.now(), f"Parameter {name}: value {value!r} out of range")
        else:
            self.on_param_changed(name)
        self._send_param(ep, table.order.index(name))

    def _send_param(self, ep: Any, index: int) -> None:
        table = self.autopilot.params
        name = table.order[index]
        value, ptype = table.encode(name)
        msg = ep.mav.param_value_encode(name.encode("ascii"), value, ptype, len(table.order), index)
        self.send(msg, ep)

    def manual_control(self, msg: Any) -> None:
        """MANUAL_CONTROL: a ground station's sticks, each axis in +-1000."""
        if not self._ours(msg.target):
            return
        vals = (msg.x, msg.y, msg.z, msg.r)
        if not all(-1000 <= v <= 1000 for v in vals):
            self.count("rx_out_of_range")
            return
        self.autopilot.manual_control(msg.x, msg.y, msg.z, msg.r, self.now())

    def rc_override(self, msg: Any) -> None:
        """The channels as MAVLink says (ArduPilot's GCS_MAVLINK::handle_rc_channels_override): 1-8 UINT16_MAX
        ignored, 0 released; 9-18 0 and UINT16_MAX ignored, UINT16_MAX - 1 released; a pulse outside
        800-2200 us ignored; the flavour reads the sticks from them (sitl.autopilot.rc)."""
        if not self._ours(msg.target_system):
            return
        channels: dict[int, int | None] = {}
        for n in range(1, 19):
            us = int(getattr(msg, f"chan{n}_raw", 0))
            if (n <= 8 and us == 0) or (n > 8 and us == 65534):
                channels[n] = None
            elif 800 <= us <= 2200:
                channels[n] = us
        self.autopilot.rc_override(channels, self.now())

    def request_event(self, msg: Any, ep: Any) -> None:
        """PX4's REQUEST_EVENT (pymavlink's dialect lacks it): the events asked for, or RESPONSE_EVENT_ERROR."""
        sender = getattr(self.autopilot, "px4_events", None)
        req = request_event(msg)
        if sender is None or req is None or req[3] not in (0, self.sysid):
            return
        for frame in sender.answer(req[0], req[1], req[2]):
            self.send(frame, ep)

    def timesync(self, msg: Any, ep: Any) -> None:
        """TIMESYNC's request (tc1 0): answered with the vehicle's time [ns] and the request's ``ts1``. The
        message's target fields are newer than pymavlink's dialects (2.4.4x: ``tc1``, ``ts1`` only)."""
        now_ns = int(self.now() * 1e9)
        self.send(ep.mav.timesync_encode(now_ns, msg.ts1), ep)


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\0")


__all__ = ["FAILED", "CommandHandler", "MessageStreams", "autopilot_version"]
