"""MAVLink commands, mode requests and the parameter protocol, as the emulated autopilot answers them."""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

from sitl.autopilot.base import ACCEPTED, DENIED, FAILED, FORCE_ARM, TEMPORARILY_REJECTED, UNSUPPORTED

if TYPE_CHECKING:
    from sitl.runner import Sitl

log = logging.getLogger(__name__)

MAV_CMD_NAV_LAND = 21
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MAV_CMD_NAV_LOITER_UNLIM = 17

# how many leading parameters a command must give as numbers
NEEDED_PARAMS = {
    MAV_CMD_COMPONENT_ARM_DISARM: 1,
    MAV_CMD_DO_SET_MODE: 2,
    MAV_CMD_SET_MESSAGE_INTERVAL: 2,
    MAV_CMD_REQUEST_MESSAGE: 1,
}

CAP_MAVLINK2 = 8192
CAPS = 0x2 | 0x8 | 0x80 | 0x100 | CAP_MAVLINK2  # PARAM_FLOAT, COMMAND_INT, SET_ATTITUDE_TARGET, SET_POS_TARGET
CAP_PARAM_BYTEWISE, CAP_PARAM_C_CAST = 4096, 131072


def handle_command(sitl: Sitl, ep: Any, msg: Any) -> None:
    """COMMAND_LONG / COMMAND_INT: act, then COMMAND_ACK addressed to the sender's system and component."""
    ap, now, state = sitl.autopilot, sitl.t_s, sitl.plant.state
    if msg.target_system not in (0, sitl.sysid):
        sitl.count("rx_wrong_target")
        return
    cmd = msg.command
    raw = [msg.param1, msg.param2, msg.param3, msg.param4]
    # NaN marks an unused parameter (MAVLink convention, MAVSDK sends it); infinities are never valid
    p = [0.0 if math.isnan(v) else v for v in raw]
    needed = NEEDED_PARAMS.get(cmd, 0)
    if any(math.isinf(v) for v in p) or any(math.isnan(v) for v in raw[:needed]):
        sitl.count("rx_nonfinite")
        result = DENIED
    elif cmd == MAV_CMD_COMPONENT_ARM_DISARM:
        force = int(p[1]) == FORCE_ARM
        if p[0] >= 0.5:
            result = ACCEPTED if ap.arm(now, force, state) is None else ap.arm_refusal_result
        else:
            result = ACCEPTED if ap.disarm(now, force) is None else DENIED
    elif cmd == MAV_CMD_DO_SET_MODE:
        mode = ap.mode_from_do_set_mode(p[0], p[1], p[2])
        if mode is None:
            ap.refuse(now, f"Unknown mode: {p[0]:g} {p[1]:g} {p[2]:g}")
            result = DENIED
        else:
            result = ACCEPTED if ap.set_mode(mode, now, state, "commanded") is None else TEMPORARILY_REJECTED
    elif cmd == MAV_CMD_NAV_LAND:
        result = ACCEPTED if ap.set_mode(ap.land_mode(), now, state, "MAV_CMD_NAV_LAND") is None else DENIED
    elif cmd == MAV_CMD_NAV_LOITER_UNLIM:
        result = ACCEPTED if ap.set_mode(ap.hold_mode(), now, state, "MAV_CMD_NAV_LOITER_UNLIM") is None else DENIED
    elif cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
        result = sitl.set_message_interval(int(p[0]), p[1])
    elif cmd == MAV_CMD_REQUEST_MESSAGE:
        result = sitl.send_now(int(p[0]), ep)
    elif cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        result = sitl.send_now(148, ep)
    else:
        result = UNSUPPORTED
    sitl.count(f"cmd_{cmd}_{'ok' if result == ACCEPTED else 'refused'}")
    ack = ep.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    sitl.send(ack, ep)


def handle_set_mode(sitl: Sitl, msg: Any) -> None:
    if msg.target_system not in (0, sitl.sysid):
        sitl.count("rx_wrong_target")
        return
    ap = sitl.autopilot
    mode = ap.mode_from_set_mode(msg.base_mode, msg.custom_mode)
    if mode is None:
        ap.refuse(sitl.t_s, f"Unknown mode {msg.base_mode}/{msg.custom_mode}")
        return
    ap.set_mode(mode, sitl.t_s, sitl.plant.state, "SET_MODE")


def autopilot_version(sitl: Sitl, mav: Any) -> Any:
    if sitl.flavour == "px4":
        caps, sw = CAPS | CAP_PARAM_BYTEWISE, (1 << 24) | (15 << 16) | (0 << 8) | 255
    else:
        caps, sw = CAPS | CAP_PARAM_C_CAST, (4 << 24) | (5 << 16) | (7 << 8) | 255
    return mav.autopilot_version_encode(caps, sw, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0, 0, 0x50564F4C)


def handle_param(sitl: Sitl, ep: Any, msg: Any) -> None:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE."""
    table = sitl.autopilot.params
    kind = msg.get_type()
    if msg.target_system not in (0, sitl.sysid):
        sitl.count("rx_wrong_target")
        return
    if kind == "PARAM_REQUEST_LIST":
        for i in range(len(table.order)):
            _send_param(sitl, ep, i)
        return
    if kind == "PARAM_REQUEST_READ":
        if msg.param_index >= 0:
            if msg.param_index < len(table.order):
                _send_param(sitl, ep, msg.param_index)
            return
        name = _name(msg.param_id)
        if name in table.values:
            _send_param(sitl, ep, table.order.index(name))
        return
    # PARAM_SET
    name = _name(msg.param_id)
    if name not in table.values:
        sitl.autopilot.refuse(sitl.t_s, f"Unknown parameter {name}")
        return
    value = table.decode(name, msg.param_value, msg.param_type)
    if not table.set(name, value):
        sitl.autopilot.refuse(sitl.t_s, f"Parameter {name}: value {value!r} out of range")
    else:
        sitl.on_param_changed(name)
    _send_param(sitl, ep, table.order.index(name))


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\0")


def _send_param(sitl: Sitl, ep: Any, index: int) -> None:
    table = sitl.autopilot.params
    name = table.order[index]
    value, ptype = table.encode(name)
    msg = ep.mav.param_value_encode(name.encode("ascii"), value, ptype, len(table.order), index)
    sitl.send(msg, ep)


__all__ = ["FAILED", "autopilot_version", "handle_command", "handle_param", "handle_set_mode"]
