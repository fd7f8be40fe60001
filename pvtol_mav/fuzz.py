"""``pvtol-mav fuzz``: both MAVLink inputs — the service's and the SITL's — fed mutated and random packets while a
flight is under way.

A fuzzer thread listens to the vehicle's real telemetry (a SITL endpoint of its own) and throws, at the service's
port and at a SITL port: real frames with flipped bits, truncated and over-long frames, broken CRCs, random bytes,
frames re-encoded under other system ids, NaN and infinite fields (valid CRC), replays of old telemetry (stale
and out-of-order timestamps) as a flood at 10x the telemetry rate. It never sends a well-formed, plausible setpoint
or command addressed to the vehicle (without signing nothing could tell it from the real controller). The flight
must still fly its mission and meet its accuracy; every rejected input is counted.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import socket
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pvtol_mav.procs import start_sitl, stop_process


@dataclass
class FuzzResult:
    packets_to_service: int = 0
    packets_to_sitl: int = 0
    kinds: dict[str, int] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)
    sitl: dict[str, Any] = field(default_factory=dict)


class Fuzzer:
    def __init__(self, seed: int, packets: int, service_addr: tuple[str, int], sitl_addr: tuple[str, int],
                 listen: socket.socket, rate_per_s: float = 2000.0) -> None:  # fmt: skip
        self.rate_per_s = rate_per_s
        from pymavlink.dialects.v20 import ardupilotmega as d

        self.rng = random.Random(seed)
        self.target = packets
        self.service_addr, self.sitl_addr = service_addr, sitl_addr
        self.listen = listen
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.enc = d.MAVLink(None, srcSystem=1, srcComponent=1)  # forged: claims to be the autopilot
        self.other = d.MAVLink(None, srcSystem=77, srcComponent=1)
        self.me = d.MAVLink(None, srcSystem=250, srcComponent=190)
        self.parser = d.MAVLink(None)
        self.parser.robust_parsing = True
        self.seen: list[bytes] = []  # real frames, for replays and mutations
        self.result = FuzzResult()
        self.stop = threading.Event()

    def _count(self, kind: str) -> None:
        self.result.kinds[kind] = self.result.kinds.get(kind, 0) + 1

    def _mutations(self) -> list[tuple[str, bytes]]:
        r, nan, inf = self.rng, float("nan"), float("inf")
        real = r.choice(self.seen) if self.seen else b"\xfd\x00"
        flipped = bytearray(real)
        if len(flipped) > 12:
            flipped[r.randrange(10, len(flipped) - 2)] ^= 1 << r.randrange(8)
        crc = bytearray(real)
        crc[-1] ^= 0x5A
        return [
            ("bit_flip", bytes(flipped)),
            ("truncated", real[: r.randrange(1, max(2, len(real)))]),
            ("over_long", real + bytes(r.getrandbits(8) for _ in range(r.randrange(1, 40)))),
            ("bad_crc", bytes(crc)),
            ("random", bytes(r.getrandbits(8) for _ in range(r.randrange(1, 280)))),
            ("replay", real),  # an old frame again: stale timestamp, out of order
            ("other_system", self.other.local_position_ned_encode(r.randrange(1 << 31), 5.0, 5.0, -5.0, 0, 0, 0)
             .pack(self.other)),
            ("nan_position", self.enc.local_position_ned_encode(2**31, nan, 0.0, -1.0, 0.0, 0.0, 0.0).pack(self.enc)),
            ("inf_attitude", self.enc.attitude_encode(2**31, inf, 0.0, 0.0, 0.0, 0.0, 0.0).pack(self.enc)),
            ("nan_setpoint", self.me.set_attitude_target_encode(0, 1, 1, 7, [nan, 0, 0, 0], 0, 0, 0, 0.5)
             .pack(self.me)),
            ("inf_thrust", self.me.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, inf).pack(self.me)),
            ("wrong_target", self.me.command_long_encode(77, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(self.me)),
        ]  # fmt: skip

    def run(self) -> None:
        self.listen.settimeout(0.005)
        t0 = time.monotonic()
        while not self.stop.is_set():
            try:
                data, _ = self.listen.recvfrom(65535)
                for m in self.parser.parse_buffer(data) or []:
                    # timestamped telemetry only: a replayed HEARTBEAT carries no time and, unsigned, cannot be told
                    # from the autopilot's own (that is what MAVLink signing is for: `--signing-key`)
                    if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE"):
                        self.seen.append(bytes(m.get_msgbuf()))
                        if len(self.seen) > 500:
                            self.seen.pop(0)
            except (TimeoutError, BlockingIOError):
                pass
            done = self.result.packets_to_service >= self.target and self.result.packets_to_sitl >= self.target
            # paced to rate_per_s into each input (2000/s: some 20x the telemetry's own ~100 messages/s)
            behind = self.result.packets_to_service < self.rate_per_s * (time.monotonic() - t0)
            if done or not self.seen or not behind:
                continue
            for kind, frame in self._mutations():
                self._count(kind)
                to_sitl = kind in ("bit_flip", "truncated", "over_long", "bad_crc", "random", "nan_setpoint",
                                   "inf_thrust", "wrong_target")  # fmt: skip
                to_service = kind not in ("nan_setpoint", "inf_thrust", "wrong_target")
                if to_service and self.result.packets_to_service < self.target:
                    self.tx.sendto(frame, self.service_addr)
                    self.result.packets_to_service += 1
                if to_sitl and self.result.packets_to_sitl < self.target:
                    self.tx.sendto(frame, self.sitl_addr)
                    self.result.packets_to_sitl += 1


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fuzz_flight(packets: int, seed: int = 0, speedup: float = 2.0, log_dir: Path | None = None,
                rate_per_s: float = 2000.0, failsafe: dict[str, float] | None = None) -> FuzzResult:  # fmt: skip
    """Fly the default mission with the SITL at ``speedup`` while fuzzing both inputs at ``rate_per_s`` each; the
    hover lasts long enough for ``packets`` to be sent. ``failsafe``: overrides of the ``[failsafe]`` section."""
    from pvtol_mav.config import load_config
    from pvtol_mav.runner import fly

    service_port, sitl_in, tap = _udp_port(), _udp_port(), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tap.bind(("127.0.0.1", 0))
    tap.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        sitl = start_sitl(
            ["--mavlink", f"udpout://127.0.0.1:{service_port}", "--mavlink",
             f"udpin://127.0.0.1:{sitl_in}", "--mavlink", f"udpout://127.0.0.1:{tap.getsockname()[1]}",
             "--speedup", str(speedup), "--boot-s", "0", "--summary", str(summary), "-q",
             "--sensors", "mocap"],  # a precise estimate: what the flight shows is the malformed traffic's effect
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        fz = Fuzzer(seed, packets, ("127.0.0.1", service_port), ("127.0.0.1", sitl_in), tap, rate_per_s)
        t = threading.Thread(target=fz.run, name="fuzzer", daemon=True)
        try:
            t.start()
            cfg = load_config(None, {
                "link": {"connect": f"udpin://127.0.0.1:{service_port}", "autopilot": "px4", "time_scale": speedup},
                "mission": {"hover_s": max(10.0, packets / rate_per_s * speedup - 4.0), "trajectory_s": 8.0},
                "failsafe": dict(failsafe or {}),
            })  # fmt: skip
            report = asyncio.run(asyncio.wait_for(fly(cfg, log_dir=log_dir), 300))
        finally:
            fz.stop.set()
            t.join(timeout=5)
            stop_process(sitl, 10.0)
            tap.close()
        fz.result.report = json.loads(report.to_json())
        if summary.exists():
            fz.result.sitl = json.loads(summary.read_text())
    return fz.result
