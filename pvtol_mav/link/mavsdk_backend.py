"""The MAVSDK 4.x backend: the same interface as the pymavlink link, over MAVSDK's ``mavlink_direct`` plugin.

MAVSDK owns the connection (its URL forms, its heartbeats, its system discovery); messages in and out are carried
as MAVLink fields in JSON. Setpoints go out as plain SET_ATTITUDE_TARGET messages through ``mavlink_direct``, not
through MAVSDK's Offboard plugin: that plugin re-sends the last setpoint at 20 Hz on its own, which would keep a
hung controller's last setpoint flying; here a setpoint is sent only when the control tick computed it, so when
the tick stops the autopilot's own offboard-loss failsafe acts.

MAVSDK 4.x cannot sign MAVLink 2 traffic; with a signing key (or a tlog) it reaches the vehicle through
:class:`~pvtol_mav.link.signing_proxy.SigningProxy`, which signs, verifies and logs on the vehicle's side.
"""

from __future__ import annotations

import asyncio
import json
import logging
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20.common import MAV_COMP_ID_ONBOARD_COMPUTER

from pvtol_mav.extras import need
from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.signing_proxy import SigningProxy
from pvtol_mav.link.urls import LinkUrl


class DirectMessage:
    """A message from ``mavlink_direct``, looking like a pymavlink message to its readers."""

    __slots__ = ("_comp", "_fields", "_name", "_sys")

    def __init__(self, name: str, sysid: int, compid: int, fields: dict[str, Any]) -> None:
        self._name, self._sys, self._comp, self._fields = name, sysid, compid, fields

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return self._sys

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        return self._comp

    def __getattr__(self, key: str) -> Any:
        try:
            return self._fields[key]
        except KeyError as exc:
            raise AttributeError(key) from exc


def _fields_of(msg: Any) -> dict[str, Any]:
    d: dict[str, Any] = dict(msg.to_dict())
    d.pop("mavpackettype", None)
    for k, v in list(d.items()):
        if isinstance(v, bytes):
            d[k] = v.decode("ascii", "replace").rstrip("\0")
    return d


class MavsdkConnection(LinkBase):
    """``async with MavsdkConnection(url):`` — MAVSDK 4.x (``mavsdk.asyncio``), no mavsdk_server."""

    @property
    def peer_host(self) -> str | None:
        """Through the proxy: the autopilot's address as its side of the link heard it; MAVSDK alone does not
        say (``udpin://0.0.0.0`` is then judged by its host: not loopback, so a real vehicle's consent is asked)."""
        return self._proxy.vehicle.peer_host if self._proxy is not None else super().peer_host

    def __init__(self, url: LinkUrl, *, sysid: int = 1, compid: int = MAV_COMP_ID_ONBOARD_COMPUTER,
                 signing_key: bytes | None = None, tlog: Path | None = None,
                 logger: logging.Logger | None = None) -> None:  # fmt: skip
        super().__init__(logger)
        self._proxy: SigningProxy | None = None
        if signing_key is not None or tlog is not None:
            self._proxy = SigningProxy(url, counters=self.counters, signing_key=signing_key, tlog=tlog,
                                       logger=self.log)  # fmt: skip
            self.count_rx = False  # the proxy counts what arrives from the vehicle
        import os

        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink.dialects.v20 import ardupilotmega as dialect

        self.url = url
        if self._proxy is not None:
            self.alarms = self._proxy.vehicle.alarms  # the vehicle's side pins the autopilot's address
        self._encoder = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mavsdk: Any = None
        self._direct: Any = None
        self._tasks: list[asyncio.Task[Any]] = []
        self._pending: set[asyncio.Task[Any]] = set()

    @property
    def mav(self) -> Any:
        return self._encoder

    async def open(self, timeout_s: float = 10.0) -> None:
        need("mavsdk", "mavsdk", "the MAVSDK backend (link.backend = \"mavsdk\")")
        try:
            from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
            from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        except ImportError as exc:  # an older MAVSDK
            raise LinkError(f"the MAVSDK backend needs mavsdk>=4: {exc}") from exc
        mavsdk_url = self.url.mavsdk
        if self._proxy is not None:
            await self._proxy.open(timeout_s)
            mavsdk_url = self._proxy.mavsdk_url
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self._mavsdk = Mavsdk(cfg)
        await self._mavsdk.__aenter__()
        await self._mavsdk.add_any_connection(mavsdk_url)
        system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise LinkError(f"MAVSDK found no autopilot on {self.url.mavsdk} within {timeout_s:g} s")
        self._direct = MavlinkDirectAsync(system)
        self._tasks.append(asyncio.get_running_loop().create_task(self._receive(), name="mavsdk-receive"))
        self.log.info("MAVSDK link open: %s", self.url.mavsdk)

    async def _receive(self) -> None:
        async for m in self._direct.subscribe_message(""):
            try:
                fields = json.loads(m.fields_json)
            except (ValueError, TypeError):
                self.counters["bad_data"] += 1
                continue
            if m.message_name == "LOCAL_POSITION_NED" or m.message_name == "ATTITUDE":
                fields = {k: (float("nan") if v is None else v) for k, v in fields.items()}
            self._dispatch(DirectMessage(m.message_name, m.system_id, m.component_id, fields))

    def send(self, msg: Any) -> None:
        """Hand one message to MAVSDK now (its C++ side sends it); no re-send, no queue of old setpoints."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        fields = _fields_of(msg)
        target = fields.get("target_system", 0), fields.get("target_component", 0)
        out = MavlinkMessage(msg.get_type(), self._encoder.srcSystem, self._encoder.srcComponent, *target,
                             json.dumps(fields))  # fmt: skip
        task = asyncio.get_running_loop().create_task(self._direct.send_message(out))
        self._pending.add(task)
        task.add_done_callback(self._sent)
        self.counters["tx"] += 1

    def _sent(self, task: asyncio.Task[Any]) -> None:
        self._pending.discard(task)
        if not task.cancelled() and task.exception() is not None:
            self.counters["tx_errors"] = self.counters.get("tx_errors", 0) + 1

    def heartbeat(self) -> None:
        """MAVSDK sends the heartbeats of its own component."""

    async def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 3) -> int:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        fields = {"target_system": self.target_system, "target_component": self.target_component,
                  "command": command, "confirmation": 0, **{f"param{i + 1}": v for i, v in enumerate(p)}}  # fmt: skip
        msg = MavlinkMessage("COMMAND_LONG", self._encoder.srcSystem, self._encoder.srcComponent,
                             self.target_system, self.target_component, json.dumps(fields))  # fmt: skip
        try:
            ack = await asyncio.wait_for(self._direct.send_command(msg), timeout_s * retries + 1.0)
        except (TimeoutError, Exception) as exc:
            raise LinkError(f"command {command}: {exc}") from exc
        result = json.loads(ack.fields_json).get("result", 0) if ack.fields_json else None
        if result is None:
            raise LinkError(f"command {command}: no COMMAND_ACK")
        if result != 0:
            raise CommandRejectedError(command, int(result))
        return 0

    def close(self) -> None:
        for t in self._tasks + list(self._pending):
            t.cancel()
        if self._mavsdk is not None:
            try:
                self._mavsdk.destroy()
            except Exception:  # destroy on an already torn-down instance
                self.log.debug("MAVSDK destroy failed", exc_info=True)
            self._mavsdk = None
        if self._proxy is not None:
            self._proxy.close()
