"""``pvtol-mav fuzz``: both MAVLink inputs — the service's and the SITL's — fed mutated and random packets while a
flight is under way.

The vehicle's route to the service runs through the fuzzer (a relay: what the SITL sends is forwarded from the
relay's own address, which the service therefore pins as the autopilot's), so that the fuzz arrives as a noisy
radio's would, on the autopilot's own route: real frames with flipped bits, truncated and over-long frames,
broken CRCs, random bytes, frames of other system ids, at some 20x the telemetry's rate; and, in place of some of
the autopilot's own frames (same sequence number: one stream still), NaN and infinite fields with a valid CRC and
old telemetry again (stale and out-of-order timestamps). Noise from another address goes to the service too
(dropped before parsing, counted). The SITL gets the same noise plus NaN and infinite setpoints and commands for
other systems. It never sends a well-formed, plausible setpoint or command addressed to the vehicle, nor a
second stream of frames as the autopilot: without signing nothing could tell the first from the real controller,
and the second is an attack the service answers with a failsafe (``tests/security/test_spoof.py``). The flight
must still fly its mission and meet its accuracy; every rejected input is counted.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import select
import socket
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20.common import MAV_CMD_COMPONENT_ARM_DISARM

from pvtol_mav.link.dialects.base import FORCE_ARM_DISARM
from pvtol_mav.procs import free_port, start_sitl, stop_process


@dataclass
class FuzzResult:
    packets_to_service: int = 0
    packets_to_sitl: int = 0
    replaced: int = 0  # the autopilot's frames replaced on the route (NaN, infinite, old telemetry)
    from_elsewhere: int = 0  # noise to the service from another address than the route's
    kinds: dict[str, int] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)
    sitl: dict[str, Any] = field(default_factory=dict)


class Fuzzer:
    def __init__(self, seed: int, packets: int, service_addr: tuple[str, int], sitl_addr: tuple[str, int],
                 listen: socket.socket, rate_per_s: float = 2000.0, replace_share: float = 0.06) -> None:  # fmt: skip
        """``listen``: the relay's side the SITL sends to; the relay forwards to ``service_addr`` from a socket of
        its own. ``replace_share``: the share of the autopilot's position and attitude frames replaced on the
        route (below the service's two-streams threshold of 10 in 100)."""
        self.rate_per_s = rate_per_s
        from pymavlink.dialects.v20 import ardupilotmega as d

        self.rng = random.Random(seed)
        self.target = packets
        self.service_addr, self.sitl_addr = service_addr, sitl_addr
        self.listen = listen
        self.replace_share = replace_share
        self.route = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the relay's side the service sees
        self.route.bind(("127.0.0.1", 0))
        self.route.setblocking(False)
        self.route_back: tuple[str, int] | None = None  # where the SITL's frames come from, for the answers
        self.at_seq = d.MAVLink(None, srcSystem=1, srcComponent=1)  # re-encodes at the autopilot's own numbers
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.enc = d.MAVLink(None, srcSystem=1, srcComponent=1)  # forged: claims to be the autopilot
        self.other = d.MAVLink(None, srcSystem=77, srcComponent=1)
        self.me = d.MAVLink(None, srcSystem=250, srcComponent=190)
        self.parser = d.MAVLink(None)
        self.parser.robust_parsing = True
        self.old_parser = d.MAVLink(None)
        self.old_parser.robust_parsing = True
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
            # a whole frame and trailing bytes (another system's: the autopilot's own again would be a replay)
            ("over_long", bytes(self.other.attitude_encode(r.randrange(1 << 31), 0.1, 0.0, 0.0, 0, 0, 0)
                                .pack(self.other)) + bytes(r.getrandbits(8) for _ in range(r.randrange(1, 40)))),
            ("bad_crc", bytes(crc)),
            ("random", bytes(r.getrandbits(8) for _ in range(r.randrange(1, 280)))),
            ("other_system", self.other.local_position_ned_encode(r.randrange(1 << 31), 5.0, 5.0, -5.0, 0, 0, 0)
             .pack(self.other)),
            ("nan_setpoint", self.me.set_attitude_target_encode(0, 1, 1, 7, [nan, 0, 0, 0], 0, 0, 0, 0.5)
             .pack(self.me)),
            ("inf_thrust", self.me.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, inf).pack(self.me)),
            ("wrong_target", self.me.command_long_encode(77, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_ARM_DISARM,
                                                         0, 0, 0, 0, 0).pack(self.me)),
        ]  # fmt: skip

    def _replacement(self, frames: list[Any]) -> tuple[str, bytes] | None:
        """One of the autopilot's own frames (a datagram of one) in place of which a corrupt one goes on, at its
        sequence number: NaN or infinite fields with a valid CRC, or old telemetry (out of order)."""
        if len(frames) != 1 or frames[0].get_type() not in ("LOCAL_POSITION_NED", "ATTITUDE"):
            return None
        m = frames[0]
        if self.rng.random() >= self.replace_share:
            return None
        enc = self.at_seq
        enc.seq, enc.srcSystem, enc.srcComponent = m.get_seq(), m.get_srcSystem(), m.get_srcComponent()
        nan, inf = float("nan"), float("inf")
        kind = self.rng.choice(("nan", "inf", "replay"))
        if kind == "replay" and self.seen:
            old = self.old_parser.parse_buffer(self.rng.choice(self.seen)) or []
            if len(old) == 1 and old[0].get_type() == m.get_type():
                return "replay", bytes(old[0].pack(enc))
            return None
        if m.get_type() == "LOCAL_POSITION_NED":
            bad = enc.local_position_ned_encode(m.time_boot_ms, nan if kind == "nan" else inf, m.y, m.z, m.vx, m.vy,
                                                m.vz)  # fmt: skip
            return f"{kind}_position", bytes(bad.pack(enc))
        bad = enc.attitude_encode(m.time_boot_ms, nan if kind == "nan" else inf, m.pitch, m.yaw, m.rollspeed,
                                  m.pitchspeed, m.yawspeed)  # fmt: skip
        return f"{kind}_attitude", bytes(bad.pack(enc))

    def _relay(self) -> None:
        """The route: the SITL's frames on to the service (some replaced), the service's back to the SITL."""
        while True:
            try:
                data, addr = self.listen.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                break
            self.route_back = addr
            frames = self.parser.parse_buffer(data) or []
            for m in frames:
                if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE"):
                    self.seen.append(bytes(m.get_msgbuf()))
                    if len(self.seen) > 500:
                        self.seen.pop(0)
            swap = self._replacement(frames)
            if swap is not None:
                self._count(swap[0])
                self.result.replaced += 1
                data = swap[1]
            self.route.sendto(data, self.service_addr)
        while self.route_back is not None:
            try:
                data, _ = self.route.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                break
            self.listen.sendto(data, self.route_back)

    def run(self) -> None:
        self.listen.setblocking(False)
        t0 = time.monotonic()
        while not self.stop.is_set():
            select.select([self.listen, self.route], [], [], 0.005)
            self._relay()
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
                    self.route.sendto(frame, self.service_addr)  # on the autopilot's route
                    self.result.packets_to_service += 1
                    if kind in ("bit_flip", "truncated", "bad_crc", "random"):  # no whole frame: mere noise
                        self.tx.sendto(frame, self.service_addr)  # the same from elsewhere: dropped unparsed
                        self.result.from_elsewhere += 1
                if to_sitl and self.result.packets_to_sitl < self.target:
                    self.tx.sendto(frame, self.sitl_addr)
                    self.result.packets_to_sitl += 1
        self.route.close()


def fuzz_flight(packets: int, seed: int = 0, speedup: float = 2.0, log_dir: Path | None = None,
                rate_per_s: float = 2000.0, failsafe: dict[str, float] | None = None) -> FuzzResult:  # fmt: skip
    """Fly the default mission with the SITL at ``speedup`` while fuzzing both inputs at ``rate_per_s`` each; the
    hover lasts long enough for ``packets`` to be sent. ``failsafe``: overrides of the ``[failsafe]`` section."""
    from pvtol_mav.config import load_config
    from pvtol_mav.runner import fly

    service_port, sitl_in, tap = free_port(), free_port(), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tap.bind(("127.0.0.1", 0))
    tap.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        sitl = start_sitl(
            ["--connect", f"udpout://127.0.0.1:{tap.getsockname()[1]}", "--connect", f"udpin://127.0.0.1:{sitl_in}",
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
