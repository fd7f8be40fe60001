"""Hostile input at the SITL's MAVLink port: random bytes, truncated and CRC-broken frames, NaN fields, wrong
target ids. It never crashes, counts what it drops, and valid traffic keeps flowing."""

from __future__ import annotations

import ast
import os
import random
import signal
import socket
import struct
import time
from pathlib import Path

import pytest

from pvtol_mav.procs import free_port
from tests.sitl.harness import Client, sitl_process

pytestmark = pytest.mark.integration


def _frames(rng: random.Random, client: Client) -> list[bytes]:
    mav = client.mav
    good = [
        mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(mav),
        mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(mav),
    ]
    nan = float("nan")
    # well-formed frames with bad contents first: the parser is in sync for them
    out: list[bytes] = [
        mav.set_attitude_target_encode(0, 1, 1, 7, [nan, 0, 0, 0], 0, 0, 0, 0.5).pack(mav),
        mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, float("inf")).pack(mav),
        mav.set_attitude_target_encode(0, 77, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(mav),  # other system
        mav.command_long_encode(77, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),  # other system
        mav.command_long_encode(1, 1, 400, 0, nan, 0, 0, 0, 0, 0, 0).pack(mav),  # NaN where a number is needed
        mav.manual_control_encode(1, 5000, 0, 0, 0, 0).pack(mav),  # out of range
    ]
    for _ in range(300):
        out.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))))  # random bytes
        f = bytearray(rng.choice(good))
        out.append(bytes(f[: rng.randint(1, len(f) - 1)]))  # truncated
        g = bytearray(rng.choice(good))
        g[-1] ^= 0xFF  # CRC broken
        out.append(bytes(g))
        h = bytearray(rng.choice(good))
        h[rng.randint(10, len(h) - 3)] ^= 1 << rng.randint(0, 7)  # a flipped payload bit, so a CRC error
        out.append(bytes(h))
    out.append(struct.pack("<B", 0xFD) * 50)  # a run of start bytes
    return out


def test_hostile_packets_never_crash_the_sitl(tmp_path: Path) -> None:
    port = free_port()
    log = tmp_path / "sitl.log"
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", port))
    rx.settimeout(5.0)
    client = Client()
    with sitl_process("--connect", f"udpout://127.0.0.1:{port}", "--speedup", "1", log_path=log) as proc:
        _, sitl_addr = rx.recvfrom(4096)
        rng = random.Random(7)
        frames = _frames(rng, client)
        for f in frames:
            rx.sendto(f, sitl_addr)
        # valid traffic still works: a command is answered (a client retries, as MAVSDK does every 0.5 s: the
        # first frame after garbage may be eaten while the parser resynchronises)
        parser = client.decoder
        parser.robust_parsing = True
        request = client.mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0).pack(client.mav)
        got: set[str] = set()
        deadline = time.monotonic() + 30  # a bound for a hang; the loop ends on its condition
        next_try = 0.0
        while time.monotonic() < deadline and not {"AUTOPILOT_VERSION", "HEARTBEAT"} <= got:
            if time.monotonic() >= next_try:
                rx.sendto(request, sitl_addr)
                next_try = time.monotonic() + 0.5
            data, _ = rx.recvfrom(65535)
            for m in parser.parse_buffer(data) or []:
                got.add(m.get_type())
        assert {"AUTOPILOT_VERSION", "HEARTBEAT"} <= got
        assert proc.poll() is None  # still running
        os.kill(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
    text = log.read_text()
    counters = ast.literal_eval(text[text.rindex("counters ") + 9 :].strip().splitlines()[0])
    # corrupt frames are counted as they are seen; pymavlink resynchronises over a run of them, so several
    # broken frames in a row may count once
    assert counters["link_bad_data"] >= 150
    assert counters["autopilot_attitude_target_rejected"] >= 3
    assert counters["rx_wrong_target"] >= 1 and counters["rx_nonfinite"] >= 1 and counters["rx_out_of_range"] >= 1
    assert counters.get("rx_handler_errors", 0) == 0
    assert "Traceback" not in text
