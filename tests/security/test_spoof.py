"""An unsigned link that notices it is attacked: the autopilot's address pinned at its first HEARTBEAT (other
senders dropped, counted and never answered), and a second stream claiming to be the autopilot is a failsafe and
a report entry, not a silent switch to the newer stream."""

from __future__ import annotations

import asyncio
import os
import random
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.guard import SequenceGuard
from pvtol_mav.link.urls import parse_url
from pvtol_mav.offboard.report import Report
from pvtol_mav.procs import free_port, start_child, stop_process
from pvtol_mav.runner import fly
from tests.offboard.harness import MOCAP, config, sitl_for


def test_one_counter_with_losses_reorders_and_a_restart_is_not_two_streams() -> None:
    rng = random.Random(1)
    guard = SequenceGuard()
    seqs: list[int] = []
    n = 0
    for i in range(20000):
        if i == 9000:
            n = rng.randrange(256)  # the autopilot rebooted: a counter from somewhere else
        n += 1 + (rng.randrange(30) if rng.random() < 0.05 else 0)  # losses, bursts of up to 30
        seqs.append(n % 256)
    for i in range(0, len(seqs) - 4, 7):  # a jittery route: neighbours swapped, one in seven
        j = i + rng.randrange(1, 4)
        seqs[i], seqs[j] = seqs[j], seqs[i]
    assert not any(guard.update(s) for s in seqs)


def test_two_interleaved_counters_are_two_streams() -> None:
    guard = SequenceGuard()
    b = 150
    alarms = []
    for i in range(300):
        alarms.append(guard.update((i + 1) % 256))
        if i % 3 == 0:  # the forger at a third of the rate
            b += 1
            alarms.append(guard.update(b % 256))
    assert alarms.count(True) == 1 and alarms.index(True) < 150


class Peer:
    """A UDP sender with a pymavlink encoder as ``sysid``/``compid``."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def send(self, port: int, msg: object) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), ("127.0.0.1", port))  # type: ignore[attr-defined]

    def received(self) -> int:
        n = 0
        while True:
            try:
                self.sock.recvfrom(4096)
                n += 1
            except (TimeoutError, BlockingIOError):
                return n


def test_udpin_pins_the_autopilot_and_never_answers_another_sender() -> None:
    """Garbage and frames from a second address before and after the autopilot's first HEARTBEAT: after it, none
    reaches the subscribers and nothing the service sends goes to that address; frames from it claiming to be the
    autopilot raise the alarm, garbage does not."""

    async def run() -> tuple[list[tuple[str, int]], dict[str, int], list[str], int, int]:
        port = free_port()
        link = MavlinkConnection(parse_url(f"udpin://0.0.0.0:{port}"))
        await link.open()
        got: list[tuple[str, int]] = []
        link.subscribe(lambda m: got.append((m.get_type(), m.get_srcSystem())))
        autopilot, other = Peer(), Peer(sysid=1, compid=1)
        try:
            autopilot.send(port, autopilot.mav.heartbeat_encode(2, 12, 0, 0, 4))
            await asyncio.sleep(0.2)
            for _ in range(200):
                other.sock.sendto(os.urandom(60), ("127.0.0.1", port))
            for i in range(5):
                link.heartbeat()
                autopilot.send(port, autopilot.mav.local_position_ned_encode(100 + i, 0, 0, -1, 0, 0, 0))
                await asyncio.sleep(0.02)
            garbage_alarms = list(link.alarms)
            for i in range(5):  # the forger: positions as 1/1, drifting east
                other.send(port, other.mav.local_position_ned_encode(200 + i, 0, 0.2 * i, -1, 0, 0.2, 0))
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.2)
            return got, dict(link.counters), [*garbage_alarms, "--", *link.alarms], autopilot.received(), \
                other.received()  # fmt: skip
        finally:
            link.close()

    got, counters, alarms, to_autopilot, to_other = asyncio.run(run())
    assert got == [("HEARTBEAT", 1)] + [("LOCAL_POSITION_NED", 1)] * 5
    # frames claiming the autopilot are parsed until the alarm (3), from then on only counted as datagrams
    assert counters["foreign_datagrams"] == 205 and counters["foreign_autopilot_frames"] == 3
    assert alarms[0] == "--" and "a second source 127.0.0.1:" in alarms[1]  # garbage: counted, no alarm
    assert to_autopilot >= 5 and to_other == 0


def test_claims_are_judged_against_the_pinned_autopilots_own_system_id() -> None:
    """An autopilot that is system 7: frames as 7/1 from elsewhere are a second stream; frames as 1/1 are not."""

    async def run() -> tuple[dict[str, int], list[str]]:
        port = free_port()
        link = MavlinkConnection(parse_url(f"udpin://127.0.0.1:{port}"))
        await link.open()
        autopilot, as_one, as_seven = Peer(sysid=7), Peer(sysid=1), Peer(sysid=7)
        try:
            autopilot.send(port, autopilot.mav.heartbeat_encode(2, 12, 0, 0, 4))
            await asyncio.sleep(0.2)
            for peer in (as_one, as_seven):
                for i in range(3):
                    autopilot.send(port, autopilot.mav.heartbeat_encode(2, 12, 0, 0, 4))  # alive meanwhile
                    peer.send(port, peer.mav.local_position_ned_encode(100 + i, 0, 0, -1, 0, 0, 0))
                    await asyncio.sleep(0.02)
                await asyncio.sleep(0.1)
            return dict(link.counters), list(link.alarms)
        finally:
            link.close()

    counters, alarms = asyncio.run(run())
    assert counters["foreign_datagrams"] == 6 and counters["foreign_autopilot_frames"] == 3
    assert len(alarms) == 1 and "as the autopilot 7/1" in alarms[0]


def test_a_restarted_autopilot_is_taken_from_its_new_address_once_the_old_one_is_silent() -> None:
    """A new process (a SITL restarted, an autopilot behind a new port) speaks from another address: while the
    pinned one is alive it is a second source; once the pinned one has been silent for ``repin_after_s`` its
    HEARTBEAT pins the new address."""

    async def run() -> tuple[list[tuple[str, int]], dict[str, int], int]:
        port = free_port()
        link = MavlinkConnection(parse_url(f"udpin://127.0.0.1:{port}"))
        link.repin_after_s = 0.5
        await link.open()
        got: list[tuple[str, int]] = []
        link.subscribe(lambda m: got.append((m.get_type(), m.get_srcSystem())))
        first, second = Peer(), Peer()
        try:
            first.send(port, first.mav.heartbeat_encode(2, 12, 0, 0, 4))
            await asyncio.sleep(0.1)
            second.send(port, second.mav.heartbeat_encode(2, 12, 0, 0, 4))  # the first one still alive: refused
            await asyncio.sleep(0.8)
            for _ in range(6):  # the first one silent since: the new address's HEARTBEATs
                second.send(port, second.mav.heartbeat_encode(2, 12, 0, 0, 4))
                await asyncio.sleep(0.05)
            first.send(port, first.mav.heartbeat_encode(2, 12, 0, 0, 4))  # the old address is now the stranger
            await asyncio.sleep(0.1)
            link.heartbeat()
            await asyncio.sleep(0.1)
            return got, dict(link.counters), second.received()
        finally:
            link.close()

    got, counters, to_second = asyncio.run(run())
    assert counters["repins"] == 1
    # the first HEARTBEAT, then the new address's from the one that re-pinned (the fifth datagram in a row from
    # elsewhere) on; refused: the new address's first four, then the old address's
    assert got == [("HEARTBEAT", 1)] * 4 and counters["foreign_datagrams"] == 5
    assert to_second >= 1


def _fly_under_attack(tmp_path: Path, attack: str, **failsafe: object) -> tuple[Report, int]:
    """The built-in PX4 flavour in lockstep; ``attack`` (a Python script run as its own process with the
    service's port as argv[1]) starts once the vehicle hovers. Returns the report and what the attacker received."""
    script = tmp_path / "attack.py"
    script.write_text(attack)
    hover = threading.Event()
    out = tmp_path / "attacker.out"
    box: list[subprocess.Popen[bytes]] = []

    def progress(phase: str, _st: object) -> None:
        if phase == "hover" and not hover.is_set():
            hover.set()
            box.append(start_child([sys.executable, str(script), str(port)], stdout=open(out, "wb")))  # noqa: SIM115

    with sitl_for("px4", "--lockstep", "--speedup", "4", *MOCAP) as url:
        port = int(url.rsplit(":", 1)[1])
        cfg = config(url, "px4", failsafe=failsafe)
        try:
            report = asyncio.run(asyncio.wait_for(fly(cfg, progress=progress), 240))
        finally:
            for p in box:
                stop_process(p, 10.0)
    received = int((out.read_text() or "0").split()[-1]) if out.exists() and out.read_text().strip() else 0
    return report, received


def _attacker(send: str) -> str:
    """An attacker's script: ``send`` (Python, with ``s``, ``port``, ``t``, the seconds since its start) every
    10 ms for 20 s; it prints how many datagrams came back to it."""
    return f"""
import os, socket, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
s.setblocking(False)
port, got, t0 = int(sys.argv[1]), 0, time.monotonic()
while time.monotonic() - t0 < 20:
    t = time.monotonic() - t0
    {send}
    try:
        while True:
            s.recvfrom(4096); got += 1
    except BlockingIOError:
        pass
    print(got, flush=True)
    time.sleep(0.01)
"""


# positions as the autopilot (1/1), drifting east at 0.2 m/s, their time ahead of the vehicle's
FORGER = _attacker("s.sendto(mav.local_position_ned_encode(int(1e6 + 20e3 * t), 0, 0.2 * t, -1.0, 0, 0.2, 0)"
                   ".pack(mav), ('127.0.0.1', port))")  # fmt: skip
# some 2000 datagrams of random bytes a second
FLOOD = _attacker("[s.sendto(os.urandom(80), ('127.0.0.1', port)) for _ in range(20)]")


@pytest.mark.integration
@pytest.mark.parametrize("on_spoof", ["land", "hold"])
def test_a_forged_position_stream_is_a_failsafe(tmp_path: Path, on_spoof: str) -> None:
    """Positions forged as the autopilot (1/1) from another address, drifting east at 0.2 m/s, once the vehicle
    hovers: the law stops flying at once, the autopilot lands (or holds) on its own estimate, the report says
    why; the vehicle never went off the mission, and the forger got nothing."""
    report, received = _fly_under_attack(tmp_path, FORGER, on_spoof=on_spoof)
    kinds = [f.kind for f in report.failsafes]
    assert kinds == ["spoofed_stream"], report.reason
    assert "a second source 127.0.0.1:" in report.failsafes[0].detail
    assert not report.ok and "spoofed_stream" in report.reason
    assert report.counters["foreign_autopilot_frames"] >= 3
    assert received == 0
    if on_spoof == "land":
        assert report.landed and report.disarmed  # the autopilot's LAND brought it down
    else:  # the flight ends once the autopilot shows its hold, and says where the vehicle was left
        assert "hold" in report.failsafes[0].detail
        assert report.reason.startswith("failsafe spoofed_stream: the vehicle is in the autopilot's AUTO.LOITER mode")


@pytest.mark.integration
def test_a_garbage_flood_from_another_address_changes_nothing(tmp_path: Path) -> None:
    """About 2000 garbage datagrams a second from another address through hover, step and landing: dropped before
    parsing and counted, never answered; the mission flies as without them."""
    report, received = _fly_under_attack(tmp_path, FLOOD)
    assert report.ok, report.reason
    assert report.counters["foreign_datagrams"] > 1000
    assert received == 0
