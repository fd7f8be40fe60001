"""What the SITL streams and when: each message's interval (SET_MESSAGE_INTERVAL changes it), the telemetry that
falls due, a message sent at once on request (REQUEST_MESSAGE), and AUTOPILOT_VERSION."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.base import Autopilot
from sitl.autopilot.vocabulary import ACCEPTED, DENIED, UNSUPPORTED, FlavourName
from sitl.clock import Lockstep
from sitl.link import Endpoint
from sitl.plants.base import RigidState
from sitl.routing import Router
from sitl.telemetry import ARDUPILOT_EXTRA, DEFAULT_INTERVALS, PX4_EXTRA, Home, build

log = logging.getLogger(__name__)

# AUTOPILOT_VERSION's capabilities: PARAM_FLOAT, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT, MAVLink 2
CAPS: int = (
    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
# PX4's "bytewise" bit as the SITL has always sent it: 4096 is MAVLink's COMPASS_CALIBRATION (PARAM_ENCODE_BYTEWISE
# is 16); kept, as no client here reads it
CAP_PARAM_BYTEWISE: int = mavlink.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
CAP_PARAM_C_CAST: int = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
LOCAL_POSITION_NED = "LOCAL_POSITION_NED"  # the state frame: last of what falls due together


def autopilot_version(flavour: FlavourName, mav: Any) -> Any:
    """AUTOPILOT_VERSION as the flavour (``"px4"``: v1.15.0, else ArduCopter 4.5.7) reports it."""
    if flavour == "px4":
        caps, sw = CAPS | CAP_PARAM_BYTEWISE, (1 << 24) | (15 << 16) | (0 << 8) | 255
    else:
        caps, sw = CAPS | CAP_PARAM_C_CAST, (4 << 24) | (5 << 16) | (7 << 8) | 255
    return mav.autopilot_version_encode(caps, sw, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0, 0, 0x50564F4C)


class Streams:
    """The telemetry schedule and what it sends. ``measure``: the state as the sensors report it; ``extra``: what
    the messages named need beyond it (``telemetry.build``)."""

    def __init__(self, flavour: FlavourName, autopilot: Autopilot, home: Home, dt_s: float, router: Router,
                 lockstep: Lockstep, now: Callable[[], float], measure: Callable[[], RigidState],
                 extra: Callable[[list[str]], dict[str, Any]]) -> None:  # fmt: skip
        self.flavour = flavour
        self.autopilot = autopilot
        self.home = home
        self.dt_s = dt_s
        self.router = router
        self.lockstep = lockstep
        self.now = now
        self.measure = measure
        self.extra = extra
        intervals = dict(DEFAULT_INTERVALS)
        intervals.update(ARDUPILOT_EXTRA if flavour == "ardupilot" else PX4_EXTRA)
        self.intervals = intervals
        self.next_due = dict.fromkeys(intervals, 0.0)
        self.next_telemetry = 0.0

    def restart(self) -> None:
        """Everything due again now (lockstep's offer at t = 0, made again)."""
        self.next_due = dict.fromkeys(self.next_due, 0.0)
        self.next_telemetry = 0.0

    def telemetry(self) -> None:
        """What falls due now to every endpoint, then what the autopilot says."""
        router, t_s = self.router, self.now()
        if not router.endpoints:
            return
        # the state frame last of what falls due together: in lockstep a frame is the end of what the controller
        # is sent before its answer
        due = sorted((n for n, t in self.next_due.items() if t <= t_s and self.intervals[n] > 0),
                     key=lambda n: n == LOCAL_POSITION_NED)  # fmt: skip
        if not due:
            router.relay(self.autopilot)
            self._update_next_telemetry()
            return
        s = self.measure()
        extra = self.extra(due)
        for name in due:
            self.next_due[name] = t_s + self.intervals[name] - 1e-9
            self._broadcast(name, s, extra)
            if name == LOCAL_POSITION_NED:
                self.lockstep.setpoint_since_frame = False
        router.relay(self.autopilot)
        self._update_next_telemetry()

    def _update_next_telemetry(self) -> None:
        self.next_telemetry = min((t for n, t in self.next_due.items() if self.intervals[n] > 0), default=math.inf)

    def _broadcast(self, name: str, s: RigidState, extra: dict[str, Any]) -> None:
        t_s = self.now()
        for i, ep in enumerate(self.router.endpoints):
            msg = build(name, ep.mav, s, self.autopilot, t_s, self.home, extra)
            if msg is not None:
                self.router.queue(ep.pack(msg), i, name, int(t_s * 1000) if name == LOCAL_POSITION_NED else -1)

    def _known(self, msg_id: int) -> str | None:
        name = message_name(msg_id)
        return None if name is None or (name not in self.intervals and name not in DEFAULT_INTERVALS) else name

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops the message, 0 restores its default; the MAV_RESULT."""
        name, t_s = self._known(msg_id), self.now()
        if name is None:
            return UNSUPPORTED
        if interval_us == -1:
            self.intervals[name] = 0.0
        elif interval_us == 0:
            self.intervals[name] = DEFAULT_INTERVALS.get(name, 1.0)
        elif interval_us > 0:
            self.intervals[name] = max(interval_us / 1e6, self.dt_s)
        else:
            return DENIED
        self.next_due[name] = t_s
        self.next_telemetry = t_s
        log.info("t=%.2fs interval of %s set to %.4fs", t_s, name, self.intervals[name])
        return ACCEPTED

    def send_now(self, msg_id: int, ep: Endpoint) -> int:
        """MAV_CMD_REQUEST_MESSAGE: the message ``msg_id`` now, on ``ep``; the MAV_RESULT."""
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.router.send(autopilot_version(self.flavour, ep.mav), ep)
            return ACCEPTED
        name = self._known(msg_id)
        if name is None:
            return UNSUPPORTED
        msg = build(name, ep.mav, self.measure(), self.autopilot, self.now(), self.home, self.extra([name]))
        if msg is None:
            return DENIED
        self.router.send(msg, ep)
        return ACCEPTED


_NAMES: dict[int, str] = {}


def message_name(msg_id: int) -> str | None:
    """The name of the MAVLink message ``msg_id`` (the ardupilotmega dialect's), or None."""
    if not _NAMES:
        for mid, cls in mavlink.mavlink_map.items():
            _NAMES[mid] = cls.msgname
    return _NAMES.get(msg_id)
