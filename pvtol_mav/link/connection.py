"""An asyncio MAVLink 2 connection over pymavlink that never blocks the event loop.

The socket (or serial port) is watched with ``loop.add_reader``; each readable event drains the messages waiting
and hands them, synchronously and in order, to the subscribers. Sending writes one datagram (non-blocking sockets).
Commands are retried until their COMMAND_ACK arrives. A tlog of everything received and sent is written by a
background thread, never by the event loop.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink chooses the protocol version at first import

import asyncio
import collections
import contextlib
import io
import logging
import math
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20.common import (
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_PARAM_TYPE_INT32,
    MAV_TYPE_ONBOARD_CONTROLLER,
)

from pvtol_mav.errors import PvtolError
from pvtol_mav.link.batches import BatchWriter
from pvtol_mav.link.guard import REPIN_AFTER_S, SequenceGuard, UdpPin, is_loopback
from pvtol_mav.link.messages import COMMAND_ACK, PARAM_VALUE, Message
from pvtol_mav.link.signing import setup_signing
from pvtol_mav.link.urls import LinkUrl

Handler = Callable[[Message], None]
Gate = Callable[[Message], list[Message]]  # a message in, what to hand over now out (offboard/lockstep.py)


def mavlink_encoder(sysid: int, compid: int) -> Any:
    """A MAVLink 2 encoder with no device (messages built while a link is down)."""
    return mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def _reason(exc: BaseException, timeout_s: float) -> str:
    """Why a link did not open, never empty: a timeout's bound, an OSError's errno text where ``str`` is empty."""
    if isinstance(exc, TimeoutError) and not str(exc):
        return f"no connection within {timeout_s:g} s (is the autopilot running, and is the address right?)"
    if str(exc):
        return str(exc)
    errno = getattr(exc, "errno", None)
    return os.strerror(errno) if errno else type(exc).__name__


class LinkError(PvtolError):
    """The link could not be opened, or a command got no answer."""


class CommandRejectedError(LinkError):
    """A COMMAND_ACK with a result other than ACCEPTED; ``result`` holds the MAV_RESULT."""

    def __init__(self, command: int, result: int) -> None:
        super().__init__(f"command {command} refused: MAV_RESULT {result}")
        self.command = command
        self.result = result


class TlogWriter:
    """Writes a MAVLink telemetry log (8-byte big-endian microsecond timestamp + frame) in batches, from a writer
    thread (``batches.BatchWriter``)."""

    def __init__(self, path: Path, flush_s: float = 0.2) -> None:
        self.path = path
        self.error: str | None = None  # the first write error (a full disk): logging stops, the flight does not
        self._f = open(path, "wb")  # noqa: SIM115 - closed by the writer thread
        self._writer: BatchWriter[bytes] = BatchWriter("tlog-writer", self._write, self._close_file, flush_s)

    def write(self, frame: bytes) -> None:
        if self.error is None:
            self._writer.put(struct.pack(">Q", int(time.time() * 1e6)) + frame)

    def _write(self, items: list[bytes]) -> None:
        if self.error is not None:
            return
        try:
            self._f.write(b"".join(items))
        except OSError as exc:
            self.error = f"tlog {self.path}: {exc.strerror or exc}"
            logging.getLogger(__name__).error("%s; the tlog stops here", self.error)

    def _close_file(self) -> None:
        with contextlib.suppress(OSError):
            self._f.close()

    def close(self) -> None:
        self._writer.close(2.0)


class LinkBase:
    """What the offboard layer uses of a link: subscribers, send, commands with ACKs, parameters, intervals.

    Subclasses provide ``open``, ``send``, ``close`` and ``mav`` (a pymavlink encoder) and call ``_dispatch`` for
    every valid incoming message."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.log = logger or logging.getLogger(__name__)
        self._handlers: list[Handler] = []
        self.counters: dict[str, int] = {"rx": 0, "tx": 0, "bad_data": 0, "rx_errors": 0, "unsigned_rejected": 0}
        self.target_system = 1
        self.target_component = 1
        self.bytewise_ints = True
        self.count_rx = True  # False where another link counts what arrives (the MAVSDK backend's signing proxy)
        self.alarms: list[str] = []  # a second stream claiming to be the autopilot (guard.py), as sentences
        self._next: asyncio.Future[None] | None = None  # what ``next_message``'s callers wait on: the next message
        self._watchers: list[tuple[Callable[[], bool], asyncio.Future[bool]]] = []  # ``until``'s conditions
        self._check_due = False  # a look at the conditions is queued (once per turn's deliveries)
        self._delivered_at = 0.0  # [event-loop s] the last delivery's look at the conditions
        self._draining = False  # a drain that looks at the conditions itself when it ends (no lockstep gate)

    async def __aenter__(self) -> LinkBase:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    async def open(self, timeout_s: float = 10.0) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def send(self, msg: Message) -> None:
        raise NotImplementedError

    @property
    def mav(self) -> Any:
        raise NotImplementedError

    @property
    def serial_baud(self) -> int | None:
        """The baud rate when the link is a serial line (its byte budget matters), else None."""
        url = getattr(self, "url", None)
        return int(url.baud) if url is not None and getattr(url, "scheme", "") == "serial" else None

    @property
    def peer_host(self) -> str | None:
        """The autopilot's host as the link reaches it (None on a serial line)."""
        url = getattr(self, "url", None)
        if url is None or url.scheme == "serial":
            return None
        return str(url.host)

    def remote_vehicle(self) -> str | None:
        """Where the vehicle is when it is not on this machine (a serial line, a non-loopback address): a real
        vehicle, not a SITL beside the service; None on loopback."""
        url = getattr(self, "url", None)
        if url is not None and url.scheme == "serial":
            return f"the serial line {url.device}"
        host = self.peer_host
        if host is None or is_loopback(host):
            return None
        return f"the address {host}"

    def _alarm(self, why: str) -> None:
        if why not in self.alarms:
            self.alarms.append(why)
            self.log.error("link: %s", why)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 4))

    def _dispatch(self, msg: Message) -> None:
        if self.count_rx:
            self.counters["rx"] += 1
        for h in list(self._handlers):
            try:
                h(msg)
            except Exception:  # a subscriber's bug must not stop the link
                self.counters["rx_errors"] += 1
                self.log.exception("handler failed on %s", msg.get_type())
        nxt, self._next = self._next, None
        if nxt is not None and not nxt.done():
            nxt.set_result(None)  # once the handlers have run: the waiters resume after what they set going
        if self._watchers and not self._check_due:
            self._check_due = True
            if not self._draining:
                asyncio.get_running_loop().call_soon(self._check_watchers)

    def _check_watchers(self) -> None:
        """``until``'s conditions, looked at once after what was delivered in one go (a turn's messages, a
        lockstep frame with what came before it), behind the reactions those messages had already queued."""
        self._check_due = False
        self._delivered_at = asyncio.get_running_loop().time()
        for cond, fut in list(self._watchers):
            if fut.done():
                continue
            try:
                held = cond()
            except Exception as exc:  # the waiter's own error, raised where it waits
                fut.set_exception(exc)
                continue
            if held:
                fut.set_result(True)

    def subscribe(self, handler: Handler) -> Callable[[], None]:
        """Call ``handler(msg)`` for every valid message, in arrival order; returns the unsubscribe function."""
        self._handlers.append(handler)
        return lambda: self._handlers.remove(handler) if handler in self._handlers else None

    async def next_message(self, at_most_s: float) -> bool:
        """Until the link delivers its next message (True) or ``at_most_s`` of wall time have passed (False). A
        condition on what the vehicle says (its time included) is then looked at once per message: in lockstep,
        where the vehicle runs as fast as it is answered, a poll on the wall clock would let it run on for a
        varying stretch of vehicle time."""
        loop = asyncio.get_running_loop()
        if self._next is None or self._next.done():
            self._next = loop.create_future()  # one future for all the waiters of the same next message
        fut = self._next
        waiter = loop.create_future()

        def woken(_: object = None) -> None:
            if not waiter.done():
                waiter.set_result(None)

        fut.add_done_callback(woken)
        timer = loop.call_later(at_most_s, woken)
        try:
            await waiter
        finally:
            timer.cancel()
            fut.remove_done_callback(woken)
        return fut.done()

    async def until(self, cond: Callable[[], bool], at_most_s: float) -> bool:
        """Until ``cond()`` holds (True), looked at once after each delivery of messages, or ``at_most_s`` of wall
        time have passed with no message (False). Nothing wakes the waiter on a message that leaves ``cond``
        false: a condition on the vehicle's state costs one call per delivery, not a task's turn."""
        if cond():
            return True
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[bool] = loop.create_future()
        entry = (cond, fut)
        self._watchers.append(entry)
        since = loop.time()
        timer: asyncio.TimerHandle

        def quiet() -> None:
            nonlocal timer
            if fut.done():
                return
            heard = max(since, self._delivered_at)
            if loop.time() - heard >= at_most_s - 1e-6:
                fut.set_result(False)
            else:  # messages came meanwhile: the wall-clock bound counts from the last of them
                timer = loop.call_at(heard + at_most_s, quiet)

        timer = loop.call_later(at_most_s, quiet)
        try:
            return await fut
        finally:
            timer.cancel()
            self._watchers.remove(entry)

    async def wait_for(self, kind: str, predicate: Callable[[Any], bool] | None = None,
                       timeout_s: float = 5.0) -> Message:  # fmt: skip
        """The next message of ``kind`` (matching ``predicate``) within ``timeout_s``; LinkError otherwise."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Message] = loop.create_future()

        def handler(msg: Message) -> None:
            if not fut.done() and msg.get_type() == kind and (predicate is None or predicate(msg)):
                fut.set_result(msg)

        unsubscribe = self.subscribe(handler)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except TimeoutError as exc:
            raise LinkError(f"no {kind} within {timeout_s:g} s") from exc
        finally:
            unsubscribe()

    async def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 5) -> int:
        """COMMAND_LONG with retries until its COMMAND_ACK (five tries: a lossy link loses commands or their ACKs,
        MAVSDK retries likewise); returns MAV_RESULT, raises CommandRejectedError if not 0."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(retries):
            self.send(self.mav.command_long_encode(self.target_system, self.target_component, command, attempt, *p))
            try:
                ack = COMMAND_ACK.cast(await self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s))
            except LinkError:
                continue
            if ack.result != 0:
                raise CommandRejectedError(command, ack.result)
            return 0
        raise LinkError(f"command {command}: no COMMAND_ACK after {retries} tries")

    async def set_message_interval(self, msg_id: int, interval_s: float) -> None:
        await self.command(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1 if interval_s < 0 else interval_s * 1e6)

    def command_nowait(self, command: int, *params: float) -> None:
        """COMMAND_LONG once, its COMMAND_ACK not waited for (a best effort, whose ack nothing may wait for)."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.target_system, self.target_component, command, 0, *p))

    async def read_param(self, name: str, timeout_s: float = 2.0, tries: int = 3) -> float:
        for _ in range(tries):
            self.send(self.mav.param_request_read_encode(self.target_system, self.target_component, name.encode(), -1))
            try:
                msg = PARAM_VALUE.cast(await self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s))
            except LinkError:
                continue
            value = float(msg.param_value)
            if msg.param_type == MAV_PARAM_TYPE_INT32 and self.bytewise_ints:
                value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
            if not math.isfinite(value):
                raise LinkError(f"parameter {name} is not finite")
            return value
        raise LinkError(f"parameter {name}: no PARAM_VALUE")


class MavlinkConnection(LinkBase):
    """One MAVLink link to an autopilot over pymavlink. Use as ``async with MavlinkConnection(url) as link:``."""

    def __init__(
        self,
        url: LinkUrl,
        *,
        sysid: int = 1,
        compid: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        signing_key: bytes | None = None,
        tlog: Path | None = None,
        logger: logging.Logger | None = None,
        gate: Gate | None = None,
    ) -> None:
        """``gate``: what decides when a message read is handed to the subscribers (``gate(msg)``: the messages to
        hand over now, in order; a lockstep simulator's ``offboard.lockstep.FrameGate``); None: each as it is
        read."""
        super().__init__(logger)
        self.url = url
        self.gate = gate
        self.sysid, self.compid = sysid, compid
        self.signing_key = signing_key
        self.conn: Any = None
        self._fd: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tlog_path = tlog
        self._tlog: TlogWriter | None = None
        self.failed: str | None = None  # the device failed (a serial port that vanished): the link is dead
        self._pin: UdpPin | None = None
        self.repin_after_s = REPIN_AFTER_S  # [wall s] the pinned autopilot silent: a restarted one may be elsewhere
        self._seq: dict[tuple[int, int], SequenceGuard] = {}
        self._unread: collections.deque[Message] = collections.deque()  # frames read, not yet handed over

    async def open(self, timeout_s: float = 10.0) -> None:
        self._loop = asyncio.get_running_loop()
        if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
            raise LinkError("pymavlink was imported before MAVLINK20=1 was set; MAVLink 2 is required")

        def make() -> Any:
            kwargs: dict[str, Any] = {"source_system": self.sysid, "source_component": self.compid}
            if self.url.scheme == "serial":
                kwargs["baud"] = self.url.baud
            if self.url.scheme != "tcp":
                return mavutil.mavlink_connection(self.url.pymavlink, robust_parsing=True, **kwargs)
            kwargs["autoreconnect"] = True
            kwargs["retries"] = max(1, int(timeout_s * 2))
            said = io.StringIO()  # pymavlink prints "[Errno 111] Connection refused sleeping" on each retry
            try:
                with contextlib.redirect_stdout(said):
                    return mavutil.mavlink_connection(self.url.pymavlink, robust_parsing=True, **kwargs)
            finally:
                if said.getvalue():
                    self.log.debug("pymavlink, connecting to %s: %s", self.url, said.getvalue().strip())

        try:
            self.conn = await asyncio.wait_for(self._loop.run_in_executor(None, make), timeout_s)
        except (TimeoutError, OSError) as exc:
            raise LinkError(f"cannot open {self.url}: {_reason(exc, timeout_s)}") from exc
        if self.signing_key is not None:
            setup_signing(self.conn, self.signing_key, self._unsigned, self.counters)
        if isinstance(self.conn, mavutil.mavudp):
            self._pin = UdpPin(self.conn, self.counters, self._alarm, signed=self.signing_key is not None,
                               repin_after_s=self.repin_after_s,
                               log=lambda line: self.log.warning("link: %s", line))  # fmt: skip
        if self._tlog_path is not None:
            self._tlog = TlogWriter(self._tlog_path)
        self._watch()
        self.log.info("MAVLink link open: %s (sysid %d, compid %d)", self.url, self.sysid, self.compid)

    def _unsigned(self, mav: Any, msgid: int) -> bool:
        self.counters["unsigned_rejected"] += 1
        return False

    def _current_fd(self) -> int | None:
        for attr in ("port", "fd"):
            obj = getattr(self.conn, attr, None)
            if obj is None:
                continue
            try:
                return int(obj if isinstance(obj, int) else obj.fileno())
            except (OSError, ValueError, AttributeError):
                continue
        return None

    def _watch(self) -> None:
        fd = self._current_fd()
        if fd == self._fd or self._loop is None:
            return
        if self._fd is not None:
            self._loop.remove_reader(self._fd)
        self._fd = fd
        if fd is not None:
            self._loop.add_reader(fd, self._on_readable)

    def _on_readable(self) -> None:
        if self._fd is None:
            return  # closed (or the device failed) since this drain was scheduled
        self._draining = self.gate is None
        try:
            self._drain()
        finally:
            self._draining = False
        if self._check_due and self.gate is None:
            self._check_watchers()  # once, after all this drain delivered
        if not self.url.scheme.startswith("udp") and self.failed is None:
            self._watch()  # TCP reconnections change the descriptor (a UDP socket's never does)

    def _drain(self) -> None:
        for _ in range(1000):
            try:
                read = self._read() if not self._unread else []
            except OSError as exc:
                if self.url.scheme != "serial":
                    self.counters["rx_errors"] += 1
                    continue
                # the device is gone (USB unplugged, the pty's other end closed): stop reading it
                self.failed = str(exc) or type(exc).__name__
                self.log.warning("serial device %s failed: %s", self.url.device, self.failed)
                if self._loop is not None and self._fd is not None:
                    with contextlib.suppress(ValueError, OSError):
                        self._loop.remove_reader(self._fd)
                self._fd = None
                return
            except Exception as exc:  # pymavlink raises assorted errors on hostile bytes
                self.counters["rx_errors"] += 1
                self.log.debug("receive error: %s", exc)
                continue
            if read is None:
                break
            self._unread.extend(read)
            deliver = self._take()
            if not deliver:
                continue  # nothing valid, or held by the gate
            for m in deliver:
                self._dispatch(m)
            if self.gate is not None and self._loop is not None:
                # a lockstep frame, one per turn of the event loop: the tasks it woke (and the answer they queue)
                # run before the drain goes on, at the back of the queue (what is left may already sit in the
                # parser's buffer, where no readable event would announce it). Without a gate the drain goes on:
                # what waits on the messages looks at them after this turn's, at once.
                self._loop.call_soon(self._on_readable)
                break

    def _read(self) -> list[Message] | None:
        """What one read gives: the frames of one datagram (UDP, parsed whole: one source for all of them), or the
        next message (serial, TCP); None when nothing waits."""
        if self._pin is None:
            msg = self.conn.recv_msg()
            return None if msg is None else [msg]
        data = self._pin.datagram()
        if data is None:
            return None
        mav, frames = self.conn.mav, list[Message]()
        try:
            msg = mav.parse_char(data)
            while msg is not None:
                frames.append(msg)
                # an empty parser has nothing more (parse_char(b"") would say None, having reset nothing)
                msg = mav.parse_char(b"") if mav.buf_len() else None
        except Exception as exc:  # pymavlink raises assorted errors on hostile bytes: the rest of the datagram goes
            mav.buf, mav.buf_index = bytearray(), 0
            self.counters["rx_errors"] += 1
            self.log.debug("receive error: %s", exc)
        return frames

    def _take(self) -> list[Message]:
        """Of the frames read, what the subscribers get now: the valid ones, checked by the guards and in the tlog;
        with a gate, up to the first it releases (the rest wait for the next turn)."""
        deliver: list[Message] = []
        while self._unread:
            msg = self._unread.popleft()
            if msg.get_type() == "BAD_DATA":
                self.counters["bad_data"] += 1
                continue
            self._guard(msg)
            if self._tlog is not None:
                self._tlog.write(bytes(msg.get_msgbuf()))
            if self.gate is None:
                deliver.append(msg)
                continue
            deliver = self.gate(msg)
            if deliver:
                break
        return deliver

    def _guard(self, msg: Message) -> None:
        """The autopilot's address pinned at its first HEARTBEAT; its frames' numbers on one counter (unsigned)."""
        if self._pin is not None:
            self._pin.frame(msg)
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.signing_key is not None or source != (self.target_system, self.target_component):
            return
        guard = self._seq.get(source)
        if guard is None:
            guard = self._seq[source] = SequenceGuard()
        if guard.update(msg.get_seq()):
            self.counters["sequence_conflicts"] = guard.off_total
            self._alarm(f"two streams claim to be the autopilot {source[0]}/{source[1]}: their frame numbers follow "
                        "two counters at once")  # fmt: skip

    @property
    def peer_host(self) -> str | None:
        addr = (self._pin.peer or self._pin.source) if self._pin is not None else None
        return addr[0] if addr is not None else super().peer_host

    @property
    def mav(self) -> Any:
        return self.conn.mav

    def send(self, msg: Message) -> None:
        """Write one message now (a non-blocking socket write; errors are counted, not raised)."""
        self._write(msg, "tx")

    def relay(self, msg: Message) -> None:
        """Write a message another component built, from its own system and component ids (signed with this
        link's key when it has one), counted as ``relayed``."""
        mav = self.conn.mav
        own = mav.srcSystem, mav.srcComponent
        mav.srcSystem, mav.srcComponent = msg.get_srcSystem(), msg.get_srcComponent()
        try:
            self._write(msg, "relayed")
        finally:
            mav.srcSystem, mav.srcComponent = own

    def _write(self, msg: Message, counter: str) -> None:
        try:
            self.conn.mav.send(msg)
            self.counters[counter] = self.counters.get(counter, 0) + 1
            if self._tlog is not None:
                self._tlog.write(bytes(msg.get_msgbuf()))
        except OSError as exc:
            self.counters["tx_errors"] = self.counters.get("tx_errors", 0) + 1
            self.log.debug("send failed: %s", exc)
            if self.url.scheme == "serial" and self.failed is None:
                self.failed = str(exc) or type(exc).__name__

    def close(self) -> None:
        if self._loop is not None and self._fd is not None:
            with contextlib.suppress(ValueError, OSError):
                self._loop.remove_reader(self._fd)
        self._fd = None
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
