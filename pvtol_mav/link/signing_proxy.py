"""MAVLink 2 signing and a tlog for the MAVSDK backend, by a proxy on loopback.

MAVSDK 4.x (libcmavsdk, the C++ MAVSDK under ``mavsdk.asyncio``) has no MAVLink 2 signing: no key can be given to
it, and it neither signs nor verifies. So when a key or a tlog is asked for, MAVSDK talks to this proxy on
loopback instead of to the vehicle, and the proxy holds the vehicle's link through pymavlink
(:class:`~pvtol_mav.link.connection.MavlinkConnection`): every frame from the vehicle is verified there (unsigned,
wrong-key and replayed frames are dropped and counted as ``unsigned_rejected``) before it goes on to MAVSDK, and
every frame from MAVSDK is signed there, from MAVSDK's own system and component ids, on its way to the vehicle.
The tlog is written on the vehicle's side: the frames as they were on the wire, both ways.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from pathlib import Path
from typing import Any

from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import LinkUrl
from pvtol_mav.procs import free_port


class SigningProxy:
    """Between MAVSDK (``udpin://127.0.0.1:PORT``, given by :attr:`mavsdk_url`) and the vehicle at ``url``."""

    def __init__(self, url: LinkUrl, *, counters: dict[str, int], signing_key: bytes | None = None,
                 tlog: Path | None = None, logger: logging.Logger | None = None) -> None:  # fmt: skip
        from pymavlink.dialects.v20 import ardupilotmega as dialect

        self.log = logger or logging.getLogger(__name__)
        self.vehicle = MavlinkConnection(url, signing_key=signing_key, tlog=tlog, logger=self.log)
        self.vehicle.counters = counters  # the backend's report shows what the vehicle's side refused
        self._parser = dialect.MAVLink(None)
        self._parser.robust_parsing = True
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.setblocking(False)
        self._mavsdk_addr = ("127.0.0.1", free_port())
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://{self._mavsdk_addr[0]}:{self._mavsdk_addr[1]}"

    async def open(self, timeout_s: float = 10.0) -> None:
        await self.vehicle.open(timeout_s)
        self.vehicle.subscribe(self._to_mavsdk)
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._from_mavsdk)
        self.log.info("signing proxy: MAVSDK on %s, the vehicle on %s", self.mavsdk_url, self.vehicle.url)

    def _to_mavsdk(self, msg: Any) -> None:
        # verified (or unsigned where no key is set); MAVSDK does not check signatures, so the frame goes as it came
        with contextlib.suppress(OSError):  # MAVSDK not listening yet, or gone
            self._sock.sendto(bytes(msg.get_msgbuf()), self._mavsdk_addr)

    def _from_mavsdk(self) -> None:
        for _ in range(1000):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # an ICMP error from an earlier send; the socket still works
            if addr != self._mavsdk_addr:
                self.vehicle.counters["proxy_foreign"] = self.vehicle.counters.get("proxy_foreign", 0) + 1
                continue
            try:
                msgs = self._parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises assorted errors on bytes it cannot frame
                msgs = []
            for m in msgs:
                if m.get_type() != "BAD_DATA":
                    self.vehicle.relay(m)

    def close(self) -> None:
        if self._loop is not None:
            with contextlib.suppress(ValueError, OSError):
                self._loop.remove_reader(self._sock.fileno())
        self._sock.close()
        self.vehicle.close()
