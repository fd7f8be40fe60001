"""The floor under the service's CPU at 50 Hz: what an asyncio reader costs that does nothing but receive the
hover's telemetry, parse it with pymavlink and send one SET_ATTITUDE_TARGET per position sample — no vehicle
view, no law, no logs.

    python -m benchmarks.receive_floor [--seconds 10]

A sender process streams what the service receives from the built-in PX4 in a 50 Hz hover with its unused streams
off (LOCAL_POSITION_NED and ATTITUDE at 50 Hz, 9 ms apart as the built-in's phases fall; EXTENDED_SYS_STATE and
RC_CHANNELS at 5 Hz, ATTITUDE_TARGET at 10 Hz, SYS_STATUS, ESTIMATOR_STATUS and TIMESYNC at 2 Hz, HEARTBEAT at
1 Hz), each message in its own datagram as PX4 and the built-in send them ("apart"); and the same messages with
each period's in one datagram ("together": one wake-up a period, what a single message per sample would give).
The reader's ``time.process_time()`` over the run, as a share of one core, and per wake-up.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import sys
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from benchmarks.common import machine, markdown_table
from pvtol_mav.procs import start_child, stop_process

PERIOD_S = 0.02
ATT_AFTER_S = 0.009  # the built-in's ATTITUDE after its LOCAL_POSITION_NED in the hover


def _period_messages(mav: Any, k: int) -> list[tuple[float, bytes]]:
    """Period ``k``'s messages and their offsets in it [s]."""
    ms = k * 20
    out = [(0.0, mav.local_position_ned_encode(ms, 1.0, 2.0, -1.0, 0.01, 0.02, 0.0).pack(mav)),
           (ATT_AFTER_S, mav.attitude_encode(ms, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0).pack(mav))]  # fmt: skip
    if k % 10 == 0:  # 5 Hz
        out.append((0.004, mav.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_IN_AIR).pack(mav)))
        out.append((0.006, mav.rc_channels_encode(ms, 8, *([1500] * 18), 255).pack(mav)))
    if k % 5 == 0:  # 10 Hz
        out.append((0.013, mav.attitude_target_encode(ms, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(mav)))
    if k % 25 == 0:  # 2 Hz
        out.append((0.015, mav.sys_status_encode(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0).pack(mav)))
        out.append((0.016, mav.estimator_status_encode(ms * 1000, 0x37F, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)))
        out.append((0.017, mav.timesync_encode(0, ms * 1_000_000).pack(mav)))
    if k % 50 == 0:  # 1 Hz
        out.append((0.018, mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)))
    return out


def send(port: int, seconds: float, together: bool) -> None:
    """The sender's loop (a child process): the hover's telemetry to ``127.0.0.1:port`` for ``seconds``."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    t0 = time.monotonic() + 0.2
    for k in range(int(seconds / PERIOD_S)):
        msgs = _period_messages(mav, k)
        batches = [(0.0, b"".join(m for _, m in msgs))] if together else msgs
        for offset, buf in sorted(batches, key=lambda b: b[0]):
            delay = t0 + k * PERIOD_S + offset - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            sock.sendto(buf, ("127.0.0.1", port))
        try:  # the setpoints that came back
            while sock.recv(2048):
                pass
        except BlockingIOError:
            pass


async def _read(sock: socket.socket, seconds: float) -> dict[str, float]:
    loop = asyncio.get_running_loop()
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    counts = {"wakes": 0, "messages": 0}

    def readable() -> None:
        counts["wakes"] += 1
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except BlockingIOError:
                return
            for msg in mav.parse_buffer(data) or []:
                counts["messages"] += 1
                if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                    sp = mav.set_attitude_target_encode(msg.time_boot_ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0,
                                                        0.0, 0.5)  # fmt: skip
                    sock.sendto(sp.pack(mav), addr)

    loop.add_reader(sock.fileno(), readable)
    await asyncio.sleep(1.0)  # the first second: start-up
    c0, w0, n0, t0 = time.process_time(), counts["wakes"], counts["messages"], time.perf_counter()
    await asyncio.sleep(seconds - 1.5)
    c1, w1, n1, t1 = time.process_time(), counts["wakes"], counts["messages"], time.perf_counter()
    loop.remove_reader(sock.fileno())
    wall = t1 - t0
    return {"cpu_percent": 100.0 * (c1 - c0) / wall, "wakes_per_s": (w1 - w0) / wall,
            "messages_per_s": (n1 - n0) / wall, "cpu_per_wake_us": 1e6 * (c1 - c0) / max(1, w1 - w0)}  # fmt: skip


def measure(seconds: float, together: bool) -> dict[str, float]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    port = sock.getsockname()[1]
    cmd = [sys.executable, "-m", "benchmarks.receive_floor", "--send", str(port), "--seconds", f"{seconds + 1:g}"]
    sender = start_child([*cmd, *(["--together"] if together else [])])
    try:
        return asyncio.run(_read(sock, seconds))
    finally:
        stop_process(sender)
        sock.close()


def run(seconds: float = 10.0) -> dict[str, Any]:
    res: dict[str, Any] = {"apart": measure(seconds, False), "together": measure(seconds, True)}
    res["machine"] = machine()
    return res


def table(res: dict[str, Any]) -> str:
    rows = [[k, f"{r['messages_per_s']:.0f}", f"{r['wakes_per_s']:.0f}", f"{r['cpu_percent']:.2f} %",
             f"{r['cpu_per_wake_us']:.0f} µs"] for k, r in res.items() if isinstance(r, dict)]  # fmt: skip
    return markdown_table(["datagrams", "messages / s", "wake-ups / s", "reader CPU (one core)", "CPU per wake-up"],
                          rows)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="how long each reader runs (default 10)")
    ap.add_argument("--send", type=int, metavar="PORT", help=argparse.SUPPRESS)  # the sender's own mode
    ap.add_argument("--together", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.send is not None:
        send(args.send, args.seconds, args.together)
        return
    res = run(args.seconds)
    print(table(res))
    print(f"\n{res['machine']}")


if __name__ == "__main__":
    main()
