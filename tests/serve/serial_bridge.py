"""A serial line for tests: a pseudo-terminal pair whose master end is bridged to the built-in SITL over UDP, at
a baud rate's byte budget (8N1: baud / 10 bytes per second, times the SITL's speed-up), with a transmit buffer
that drops what does not fit, as an autopilot's UART driver does. The service opens the slave end by a stable
path (a symlink, as udev's /dev/serial/by-id names are), so that the device can vanish and come back."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import select
import socket
import time
import tty
from pathlib import Path
from typing import Any


class _Direction:
    def __init__(self, rate_b_s: float, buffer_b: int) -> None:
        self.rate, self.cap = rate_b_s, buffer_b
        self.pending = bytearray()
        self.credit = 0.0
        self.t = time.monotonic()
        self.bytes = 0
        self.dropped = 0

    def offer(self, data: bytes) -> None:
        if len(self.pending) + len(data) > self.cap:
            self.dropped += len(data)  # a whole frame lost: the buffer is full
            return
        self.pending += data

    def take(self) -> bytes:
        now = time.monotonic()
        self.credit = min(self.credit + (now - self.t) * self.rate, float(self.cap))
        self.t = now
        n = min(int(self.credit), len(self.pending))
        out = bytes(self.pending[:n])
        del self.pending[:n]
        self.credit -= n
        self.bytes += n
        return out


class SerialBridge:
    """``with SerialBridge(link_path, baud, speedup) as b:`` — the SITL sends to ``b.udp_port`` (udpout). The line
    runs in a process of its own, so that the service under test (this process) cannot starve it of the GIL."""

    def __init__(self, link_path: Path, baud: int, speedup: float = 1.0, buffer_s: float = 0.35) -> None:
        self.path = link_path
        self.rate = baud / 10.0 * speedup
        self.buffer_b = max(1024, int(self.rate * buffer_s / speedup))  # a fixed time of line, in vehicle time
        ctx = multiprocessing.get_context("spawn")
        self._cmd, child = ctx.Pipe()
        self._stats = ctx.Array("q", 4)  # down bytes, down dropped, up bytes, up dropped
        self._proc = ctx.Process(target=_serve_line, args=(child, str(link_path), self.rate, self.buffer_b,
                                                            self._stats), daemon=True)  # fmt: skip
        self.udp_port = 0
        self.t_open = 0.0

    def _ask(self, what: str) -> object:
        self._cmd.send(what)
        if not self._cmd.poll(20):
            raise RuntimeError(f"the serial line did not answer {what!r}")
        return self._cmd.recv()

    def plug(self) -> None:
        """A new pty behind the stable path (the device appears)."""
        self._ask("plug")

    def unplug(self) -> None:
        """The device vanishes: the master end closes (the slave's reads fail), the path goes."""
        self._ask("unplug")

    @property
    def down(self) -> _Counts:
        return _Counts(self._stats[0], self._stats[1])

    @property
    def up(self) -> _Counts:
        return _Counts(self._stats[2], self._stats[3])

    def __enter__(self) -> SerialBridge:
        self._proc.start()
        self.udp_port = int(self._ask("port"))  # type: ignore[call-overload]
        self.plug()
        self.t_open = time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            self._ask("stop")
        self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


class _Counts:
    def __init__(self, nbytes: int, dropped: int) -> None:
        self.bytes, self.dropped = nbytes, dropped


def _serve_line(cmd: Any, path_s: str, rate: float, buffer_b: int, stats: Any) -> None:
    path = Path(path_s)
    down, up = _Direction(rate, buffer_b), _Direction(rate, buffer_b)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    peer: tuple[str, int] | None = None
    master: int | None = None

    def unplug() -> None:
        nonlocal master
        if master is not None:
            os.close(master)
            master = None
        with contextlib.suppress(FileNotFoundError):
            path.unlink()

    while True:
        if cmd.poll():
            what = cmd.recv()
            if what == "port":
                cmd.send(sock.getsockname()[1])
            elif what == "plug":
                unplug()
                m, slave = os.openpty()
                tty.setraw(slave)
                name = os.ttyname(slave)
                os.close(slave)  # the service opens it by name
                path.symlink_to(name)
                master = m
                cmd.send("ok")
            elif what == "unplug":
                unplug()
                cmd.send("ok")
            elif what == "stop":
                unplug()
                cmd.send("ok")
                return
        fds: list[Any] = [sock] + ([master] if master is not None else [])
        readable, _, _ = select.select(fds, [], [], 0.002)
        if sock in readable:
            with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                while True:
                    data, peer = sock.recvfrom(65536)
                    down.offer(data)
        if master is not None and master in readable:
            with contextlib.suppress(OSError):
                up.offer(os.read(master, 65536))
        out = down.take()
        if out and master is not None:
            with contextlib.suppress(OSError):
                os.write(master, out)
        out = up.take()
        if out and peer is not None:
            with contextlib.suppress(OSError):
                sock.sendto(out, peer)
        stats[0], stats[1], stats[2], stats[3] = down.bytes, down.dropped, up.bytes, up.dropped
