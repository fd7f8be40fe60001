"""What an unsigned link can notice of an attack: the autopilot's address pinned, and a second stream claiming
to be the autopilot.

- :class:`UdpPin` (UDP links): the autopilot's address is pinned to the source of its first HEARTBEAT. From then
  on datagrams from any other address are dropped and counted (``foreign_datagrams``) before they are parsed,
  and nothing is ever sent to them: pymavlink's ``udpin`` answers every address it has heard, so a garbage sender
  got the setpoints. A foreign datagram that holds frames claiming the autopilot's system and component is a
  second stream claiming to be the autopilot (``foreign_autopilot_frames``). An autopilot that restarts may come
  back from another address (a new process, a new port): once the pinned address has been silent for
  ``repin_after_s`` (and the last datagrams all came from elsewhere), an autopilot HEARTBEAT from a new address
  pins that one instead (``repins``, logged).
- :class:`SequenceGuard`: the autopilot numbers its frames (MAVLink's 8-bit ``seq``) on one counter. Losses skip
  numbers and a jittery route reorders a few; two senders interleaved as one (an injection on the same route: a
  radio, a serial line, a shared address) give numbers near two counters at once.

Both raise an alarm (a sentence) once; the flight decides what to do (``failsafe.on_spoof``). Neither protects
against a sender that copies the autopilot's numbers from an address it has taken over: only signing does.
"""

from __future__ import annotations

import collections
import errno
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20.common import MAV_AUTOPILOT_INVALID

from pvtol_mav.link.messages import HEARTBEAT, Message

FOREIGN_CLAIMS_ALARM = 3  # frames as the autopilot from another address before it is an attack, not a stray
REPIN_AFTER_S = 3.0  # [wall s] the pinned autopilot silent this long: another address may take its place...
REPIN_FOREIGN_RUN = 5  # ...once this many datagrams in a row came from elsewhere (not a stall of our own)
UDP_MAX = 65535
SEQ_AHEAD = 64  # a frame this far ahead of the last is the same counter after losses
SEQ_BEHIND = 16  # ...and this far behind, the same counter reordered by a jittery route
SEQ_WINDOW = 100  # frames judged together
SEQ_ALARM = 10  # frames off the counter in the window, with as many on it: two counters at once
SEQ_RESTART = 20  # consecutive frames off the old counter: the autopilot restarted (one counter, a new start)


def is_autopilot_heartbeat(msg: Message) -> bool:
    """An autopilot's own HEARTBEAT (component 1, a real autopilot type), not a ground station's or a companion's."""
    hb = HEARTBEAT.of(msg)
    return bool(hb is not None and hb.autopilot != MAV_AUTOPILOT_INVALID and
                msg.get_srcComponent() == 1)  # fmt: skip


class WindowCount:
    """The last ``size`` yes/no outcomes and how many were yes, kept as they come (no sum per sample)."""

    def __init__(self, size: int) -> None:
        self._window: collections.deque[bool] = collections.deque(maxlen=size)
        self.yes = 0

    def __len__(self) -> int:
        return len(self._window)

    @property
    def no(self) -> int:
        return len(self._window) - self.yes

    def add(self, yes: bool) -> None:
        if len(self._window) == self._window.maxlen:
            self.yes -= self._window[0]
        self._window.append(yes)
        self.yes += yes

    def clear(self) -> None:
        self._window.clear()
        self.yes = 0


class SequenceGuard:
    """One source's ``seq`` numbers: :meth:`update` returns True once, when two counters are seen at once."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.window = WindowCount(SEQ_WINDOW)  # yes: off the counter
        self.off_run = 0
        self.alarmed = False
        self.off_total = 0

    def update(self, seq: int) -> bool:
        if self.last is None:
            self.last = seq
            return False
        d = (seq - self.last) % 256
        if 1 <= d <= SEQ_AHEAD:
            self.last, self.off_run = seq, 0
            self.window.add(False)
        elif d >= 256 - SEQ_BEHIND:
            self.window.add(False)  # reordered: the counter's own, late
        else:  # a duplicate or far off: another counter
            self.off_total += 1
            self.off_run += 1
            self.window.add(True)
            if self.off_run >= SEQ_RESTART:  # nothing near the old counter any more: it restarted
                self.last, self.off_run = seq, 0
                self.window.clear()
                return False
        if not self.alarmed and self.window.yes >= SEQ_ALARM and self.window.no >= SEQ_ALARM:
            self.alarmed = True
            return True
        return False


class UdpPin:
    """Wraps a pymavlink ``mavudp``'s receive: one datagram parsed at a time, so that every frame's source address
    is known, and the autopilot's pinned at its first HEARTBEAT (:meth:`frame`)."""

    def __init__(self, conn: Any, counters: dict[str, int], alarm: Callable[[str], None], signed: bool,
                 repin_after_s: float = REPIN_AFTER_S, log: Callable[[str], None] | None = None) -> None:  # fmt: skip
        self.conn = conn
        self.repin_after_s = repin_after_s
        self.say = log or (lambda line: None)
        self._peer_heard = time.monotonic()
        self._foreign_run = 0
        self.counters = counters
        self.alarm = alarm
        self.signed = signed
        self.peer: tuple[str, int] | None = None
        self.source: tuple[str, int] | None = None  # the address of the datagram being parsed
        self._left = 0
        self._claims: dict[tuple[str, int], int] = {}
        self._inspect = mavutil.mavlink.MAVLink(None)
        self._inspect.robust_parsing = True
        self.target = (1, 1)
        self._buf = bytearray(UDP_MAX)  # one receive buffer: recvfrom(UDP_MAX) would allocate 64 kB per datagram
        self._view = memoryview(self._buf)
        for key in ("foreign_datagrams", "foreign_autopilot_frames", "repins"):
            counters.setdefault(key, 0)
        conn.recv = self.recv

    def recv(self, n: int | None = None) -> bytes:
        """pymavlink's ``recv`` (``recv_msg`` parses a frame at a time): a datagram that holds more frames is
        parsed whole before the next is read."""
        mav = self.conn.mav
        left = mav.buf_len()
        if left and left != self._left:
            self._left = left  # the last datagram holds more frames: parse them before reading the next
            return b""
        self._left = 0
        return self.datagram() or b""

    def datagram(self) -> bytes | None:
        """The next datagram from the autopilot (before the pin: from anyone), :attr:`source` its address; None
        when none waits."""
        for _ in range(1000):
            try:
                n, addr = self.conn.port.recvfrom_into(self._buf)
                data = self._view[:n].tobytes()
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return None
                raise
            if self.peer is not None and addr != self.peer:
                self._foreign_run += 1
                if self._restarted_at(data, addr):
                    self.source = addr
                    return bytes(data)
                self.counters["foreign_datagrams"] += 1
                self._inspect_foreign(data, addr)
                continue
            if self.peer is not None:
                self._peer_heard, self._foreign_run = time.monotonic(), 0
            self.source = addr
            if self.conn.udp_server and self.peer is None:
                self.conn.clients.add(addr)
                self.conn.clients_last_alive[addr] = time.time()
            return bytes(data)
        return None

    def frame(self, msg: Message) -> None:
        """A frame parsed from :attr:`source`: the first autopilot HEARTBEAT pins its address."""
        if self.peer is None and self.source is not None and is_autopilot_heartbeat(msg):
            self._pin_to(self.source, msg.get_srcSystem())

    def _pin_to(self, addr: tuple[str, int], system: int) -> None:
        """From now on ``addr`` is the autopilot's (system ``system``, component 1): the only one heard and
        answered."""
        self.peer, self.target = addr, (system, 1)
        self._peer_heard, self._foreign_run = time.monotonic(), 0
        if self.conn.udp_server:
            self.conn.clients = {addr}
            self.conn.clients_last_alive = {addr: time.time()}

    def _restarted_at(self, data: bytes, addr: tuple[str, int]) -> bool:
        """The pinned autopilot long silent, and an autopilot HEARTBEAT from ``addr``: it restarted there."""
        if self._foreign_run < REPIN_FOREIGN_RUN or time.monotonic() - self._peer_heard < self.repin_after_s:
            return False
        heartbeat = next((m for m in self._parse(data) if is_autopilot_heartbeat(m)), None)
        if heartbeat is None:
            return False
        old = self.peer
        assert old is not None
        self._pin_to(addr, heartbeat.get_srcSystem())
        self.counters["repins"] += 1
        self._claims.pop(addr, None)
        self.say(f"the autopilot now speaks from {addr[0]}:{addr[1]} (was {old[0]}:{old[1]}, silent "
                 f"{self.repin_after_s:g} s or more)")  # fmt: skip
        return True

    def _parse(self, data: bytes) -> list[Any]:
        p = self._inspect
        p.buf, p.buf_index = bytearray(), 0
        try:
            return list(p.parse_buffer(data) or [])
        except Exception:  # hostile bytes: nothing in them
            return []

    def _inspect_foreign(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.signed or self._claims.get(addr, 0) >= FOREIGN_CLAIMS_ALARM:
            return  # signed: forged frames are refused by their signature; a known attacker: counted only
        if time.monotonic() - self._peer_heard >= self.repin_after_s:
            return  # the pinned autopilot silent: this may be it, restarted elsewhere (``_restarted_at``)
        frames = self._parse(data)
        claims = sum(1 for m in frames if (m.get_srcSystem(), m.get_srcComponent()) == self.target)
        if not claims:
            return
        self.counters["foreign_autopilot_frames"] += claims
        n = self._claims[addr] = self._claims.get(addr, 0) + claims
        if n >= FOREIGN_CLAIMS_ALARM:
            assert self.peer is not None
            sys_id, comp_id = self.target
            self.alarm(f"a second source {addr[0]}:{addr[1]} sends frames as the autopilot {sys_id}/{comp_id} "
                       f"(the autopilot is {self.peer[0]}:{self.peer[1]})")  # fmt: skip


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is this machine's loopback."""
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    addresses = [str(i[4][0]) for i in infos]
    return bool(addresses) and all(a.startswith("127.") or a == "::1" for a in addresses)
