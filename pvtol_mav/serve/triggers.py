"""What a pilot or a ground station can do to the service over MAVLink, besides MQTT.

- ``MAV_CMD_MISSION_START`` (300) addressed to this component (system = the vehicle's, component = 191 by
  default) starts a mission; ``MAV_CMD_NAV_LAND`` (21) addressed to it lands the one flying. Each is answered
  with a COMMAND_ACK to its sender: ACCEPTED, or TEMPORARILY_REJECTED with the reason in a STATUSTEXT. A
  retransmission (confirmation > 0) of a command already taken is acknowledged again, not taken twice.
  Commands for the autopilot (component 1) are not ours and are never answered. Only the ground stations the
  operator names (``serve.gcs_sysids``, default 255, the usual GCS id) may send them: from any other system id a
  command is refused with MAV_RESULT_DENIED and counted (``unauthorized``), logged once per sender.
- An RC switch (``serve.rc_channel``): its channel read from our autopilot's own RC_CHANNELS (asked for at 5 Hz
  whenever the link comes up). Moving it to high (>= 1700 us) starts a mission, to low (<= 1300 us) lands. Only a
  movement counts: a switch found high when the link comes up does nothing until it has been low.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from pymavlink.dialects.v20.common import (
    MAV_CMD_MISSION_START,
    MAV_CMD_NAV_LAND,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
)

from pvtol_mav.link.messages import COMMAND_LONG, CommandLong, Message
from pvtol_mav.link.resilient import ResilientLink
from pvtol_mav.serve.spec import ServeSpec

log = logging.getLogger(__name__)

MSG_RC_CHANNELS = 65
SWITCH_HIGH_US = 1700
SWITCH_LOW_US = 1300

Action = Callable[[str], "str | None"]


class MavlinkTriggers:
    def __init__(self, link: ResilientLink, spec: ServeSpec, takeoff: Action, land: Action, *, sysid: int,
                 compid: int) -> None:  # fmt: skip
        self.link, self.spec = link, spec
        self.takeoff, self.land = takeoff, land
        self.sysid, self.compid = sysid, compid
        self.switch: str | None = None  # "high", "low" or None (not seen, or between)
        self._armed_switch = False  # a low position seen since the link came up: a movement to high counts
        self._taken: dict[tuple[int, int, int], tuple[float, int]] = {}
        self.counters = {"commands": 0, "refused": 0, "switch_moves": 0, "unauthorized": 0}
        self._told: set[tuple[int, int]] = set()

    def on_message(self, msg: Message) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG" and self.spec.mavlink_trigger:
            self._command(COMMAND_LONG.cast(msg))
        elif kind == "RC_CHANNELS" and self.spec.rc_channel and \
                (msg.get_srcSystem(), msg.get_srcComponent()) == (self.link.target_system, 1):  # fmt: skip
            self._rc(int(getattr(msg, f"chan{self.spec.rc_channel}_raw", 0)))

    def _command(self, msg: CommandLong) -> None:
        if msg.target_component != self.compid or msg.target_system not in (0, self.sysid):
            return
        if msg.command not in (MAV_CMD_MISSION_START, MAV_CMD_NAV_LAND):
            self._ack(msg, 3)  # MAV_RESULT_UNSUPPORTED
            return
        if msg.get_srcSystem() not in self.spec.gcs_sysids:
            self.counters["unauthorized"] += 1
            self._ack(msg, MAV_RESULT_DENIED)
            sender = (msg.get_srcSystem(), msg.get_srcComponent())
            if sender not in self._told:
                self._told.add(sender)
                log.warning("MAVLink command %d from %d/%d refused: not a ground station of serve.gcs_sysids %s",
                            msg.command, *sender, list(self.spec.gcs_sysids))  # fmt: skip
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent(), msg.command)
        now = time.monotonic()
        prior = self._taken.get(src)
        if msg.confirmation > 0 and prior is not None and now - prior[0] < 5.0:
            self._ack(msg, prior[1])  # the sender missed our ACK: the same answer again
            return
        who = f"MAVLink command from {src[0]}/{src[1]}"
        refusal = self.takeoff(who) if msg.command == MAV_CMD_MISSION_START else self.land(who)
        result = MAV_RESULT_ACCEPTED if refusal is None else MAV_RESULT_TEMPORARILY_REJECTED
        self._taken[src] = (now, result)
        self.counters["commands" if refusal is None else "refused"] += 1
        self._ack(msg, result)
        if refusal is not None:
            log.warning("%s refused: %s", who, refusal)
            self.link.send(self.link.mav.statustext_encode(4, f"pvtol-mav: {refusal}"[:50].encode()))

    def _ack(self, msg: CommandLong, result: int) -> None:
        self.link.send(self.link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))  # fmt: skip

    def _rc(self, us: int) -> None:
        pos = "high" if us >= SWITCH_HIGH_US else "low" if 900 <= us <= SWITCH_LOW_US else None
        if pos is None or pos == self.switch:
            return
        before, self.switch = self.switch, pos
        if pos == "low":
            armed, self._armed_switch = self._armed_switch, True
            if before == "high" and armed:
                self.counters["switch_moves"] += 1
                refusal = self.land(f"RC switch (channel {self.spec.rc_channel})")
                if refusal:
                    log.info("RC switch low: %s", refusal)
            return
        if self._armed_switch:
            self.counters["switch_moves"] += 1
            refusal = self.takeoff(f"RC switch (channel {self.spec.rc_channel})")
            if refusal:
                log.warning("RC switch high refused: %s", refusal)
        else:
            log.warning("RC switch (channel %d) is high: move it low, then high, to take off", self.spec.rc_channel)

    async def on_link_up(self) -> None:
        """Ask for RC_CHANNELS (an autopilot that rebooted forgot the request); the switch must move again."""
        if not self.spec.rc_channel:
            return
        self.switch, self._armed_switch = None, False
        await self.link.set_message_interval(MSG_RC_CHANNELS, 0.2)
