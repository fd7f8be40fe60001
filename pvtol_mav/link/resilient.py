"""A link that outlives its device: the long-running service's view of the autopilot.

:class:`ResilientLink` is a :class:`LinkBase` whose subscribers, counters and tlog stay while the connection under
it is replaced: a serial device that vanishes (USB unplugged: the read fails) is closed and reopened with backoff
until it is back; a TCP peer that goes away is pymavlink's to reconnect; a UDP socket never fails, but an autopilot
that stops sending (reboot, radio out of range) is seen as silence. ``state`` is ``"closed"`` (not tried yet),
``"down"`` (no device),
``"silent"`` (a device, no autopilot HEARTBEAT for ``silence_s`` of wall time) or ``"up"``. A reboot of the
autopilot is seen as its boot time going backwards and is counted. A flight on this link sees the autopilot go
quiet and come back, as it would on a radio link; its own failsafes decide what that means in the air.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20.common import MAV_COMP_ID_ONBOARD_COMPUTER

from pvtol_mav.link.connection import (
    LinkBase,
    LinkError,
    MavlinkConnection,
    TlogWriter,
    mavlink_encoder,
)
from pvtol_mav.link.guard import is_autopilot_heartbeat
from pvtol_mav.link.messages import HEARTBEAT, Message
from pvtol_mav.link.urls import LinkUrl

StateListener = Callable[[str, str], None]


class LinkState(StrEnum):
    CLOSED = "closed"  # not tried yet, or closed
    DOWN = "down"  # no device
    SILENT = "silent"  # a device, no autopilot HEARTBEAT for ``silence_s``
    UP = "up"


class ResilientLink(LinkBase):
    def __init__(
        self,
        url: LinkUrl,
        *,
        sysid: int = 1,
        compid: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        signing_key: bytes | None = None,
        silence_s: float = 3.0,
        backoff_s: tuple[float, float] = (0.5, 10.0),
        logger: logging.Logger | None = None,
    ) -> None:
        super().__init__(logger)
        self.url = url
        self.sysid, self.compid = sysid, compid
        self.signing_key = signing_key
        self.silence_s = silence_s
        self.backoff_s = backoff_s
        self.inner: MavlinkConnection | None = None
        self.state = LinkState.CLOSED  # until the first try: a device that cannot be opened is then "down", and said
        self.reason = "not opened yet"
        self.reboots = 0
        self.last_heartbeat_wall = -1e18
        self.autopilot_sysid: int | None = None
        self.armed = False
        self._boot_ms = -1
        self._tlog: TlogWriter | None = None
        self._listeners: list[StateListener] = []
        self._encoder = mavlink_encoder(sysid, compid)
        self._task: asyncio.Task[None] | None = None
        self._changed = asyncio.Event()
        self.counters.update({"tx_dropped_link_down": 0, "link_reopens": 0})
        self._handlers.append(self._watch)

    @property
    def reconnects(self) -> int:
        """How often the device was opened again after it failed."""
        return self.counters["link_reopens"]

    # ---- state ----------------------------------------------------------------------------------------------
    def on_state(self, listener: StateListener) -> None:
        """``listener(state, reason)`` on every change of ``state``."""
        self._listeners.append(listener)

    def _set_state(self, state: LinkState, reason: str) -> None:
        if state == self.state:
            self.reason = reason
            return
        self.state, self.reason = state, reason
        (self.log.info if state is LinkState.UP else self.log.warning)("autopilot link %s: %s", state, reason)
        self._changed.set()
        for fn in list(self._listeners):
            try:
                fn(state, reason)
            except Exception:  # a listener's bug must not stop the link
                self.log.exception("link state listener failed")

    def _watch(self, msg: Message) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if not is_autopilot_heartbeat(msg):
                return  # a ground station or another companion on the same link
            self.last_heartbeat_wall = time.monotonic()
            self.autopilot_sysid = msg.get_srcSystem()
            self.armed = bool(HEARTBEAT.cast(msg).base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
            self._set_state(LinkState.UP, f"HEARTBEAT from system {self.autopilot_sysid}")
        elif kind in ("SYSTEM_TIME", "ATTITUDE") and msg.get_srcComponent() == 1:
            ms = int(getattr(msg, "time_boot_ms", 0))  # SYSTEM_TIME's and ATTITUDE's [ms]
            if self._boot_ms > 5000 and ms + 2000 < self._boot_ms:
                self.reboots += 1
                self.log.warning("the autopilot rebooted (boot time %d ms after %d ms)", ms, self._boot_ms)
            self._boot_ms = ms

    async def wait_state(self, state: str, timeout_s: float | None = None) -> None:
        """Until ``state`` holds (LinkError after ``timeout_s`` of wall time)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self.state != state:
            self._changed.clear()
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise LinkError(f"the autopilot link is {self.state} ({self.reason}), not {state}")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), left)

    # ---- the connection under it ----------------------------------------------------------------------------
    async def open(self, timeout_s: float = 10.0) -> None:
        """Start keeping the link (returns at once; ``state`` says how it goes)."""
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._keep(), name="link-keeper")

    async def _open_inner(self) -> MavlinkConnection:
        inner = MavlinkConnection(self.url, sysid=self.sysid, compid=self.compid, signing_key=self.signing_key,
                                  logger=self.log)  # fmt: skip
        inner._handlers = self._handlers  # one list of subscribers and one set of counters, whatever the device
        inner.counters = self.counters
        inner.alarms = self.alarms
        inner.repin_after_s = self.silence_s  # a restarted autopilot is taken wherever it speaks from once silent
        await inner.open(timeout_s=5.0)
        inner._tlog = self._tlog
        return inner

    async def _keep(self) -> None:
        delay = self.backoff_s[0]
        first = True
        while True:
            if self.inner is None:
                try:
                    self.inner = await self._open_inner()
                except LinkError as exc:
                    self._set_state(LinkState.DOWN, str(exc))
                    await asyncio.sleep(delay)
                    delay = min(self.backoff_s[1], delay * 2)
                    continue
                if not first:
                    self.counters["link_reopens"] += 1
                first = False
                delay = self.backoff_s[0]
                self.last_heartbeat_wall = time.monotonic()  # the silence counts from the opening
                self._set_state(LinkState.SILENT, f"{self.url} open, waiting for the autopilot's HEARTBEAT")
            if self.inner.failed is not None:
                why = self.inner.failed
                self.inner.close()
                self.inner = None
                self._set_state(LinkState.DOWN, f"{self.url}: {why}")
                continue
            if self.state is LinkState.UP and time.monotonic() - self.last_heartbeat_wall > self.silence_s:
                self._set_state(LinkState.SILENT, f"no HEARTBEAT from the autopilot for {self.silence_s:g} s")
            await asyncio.sleep(0.05)

    # ---- LinkBase -------------------------------------------------------------------------------------------
    @property
    def mav(self) -> Any:
        return self.inner.mav if self.inner is not None and self.inner.conn is not None else self._encoder

    @property
    def peer_host(self) -> str | None:
        return self.inner.peer_host if self.inner is not None else super().peer_host

    def send(self, msg: Any) -> None:
        if self.inner is None or self.inner.failed is not None:
            self.counters["tx_dropped_link_down"] += 1
            return
        self.inner.send(msg)

    def set_tlog(self, path: Path | None) -> None:
        """Log everything sent and received to ``path`` from now on (None: stop)."""
        if self._tlog is not None:
            self._tlog.close()
        self._tlog = TlogWriter(path) if path is not None else None
        if self.inner is not None:
            self.inner._tlog = self._tlog

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            self._task = None
        if self.inner is not None:
            self.inner._tlog = None
            self.inner.close()
            self.inner = None
        self.set_tlog(None)
        self._set_state(LinkState.CLOSED, "closed")
