"""A signed MAVLink link that one bad frame cannot break: wrong-key, replayed, stale, future-timestamped and
truncated frames are refused without touching what the genuine stream is judged by (the service's connection and
the built-in SITL's endpoint share ``pvtol_mav.link.signing.check_signature``)."""

from __future__ import annotations

import asyncio
import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import parse_url
from pvtol_mav.procs import free_port
from sitl.link import Endpoint

KEY = bytes(range(32))
WRONG = bytes(reversed(range(32)))
HOUR = 3600 * 100_000  # signing timestamps count 10 us


def signer(key: bytes, sysid: int = 1, compid: int = 1, ahead: int = 0, link_id: int = 0) -> object:
    """A MAVLink 2 encoder that signs with ``key``, its timestamp ``ahead`` (10 us units) of now."""
    mav = mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = int((time.time() - 1420070400) * 100_000) + ahead
    return mav


def heartbeat(mav: object) -> bytes:
    return bytes(mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav))  # type: ignore[attr-defined]


def position(mav: object, t_ms: int) -> bytes:
    return bytes(mav.local_position_ned_encode(t_ms, 1.0, 2.0, -3.0, 0, 0, 0).pack(mav))  # type: ignore[attr-defined]


class Rig:
    """The service's connection on udpin, fed from one UDP socket (what comes over one route: a forged frame
    injected on the route arrives from the same address as the autopilot's)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = free_port()
        self.link = MavlinkConnection(parse_url(f"udpin://127.0.0.1:{self.port}"), signing_key=KEY)
        self.got: list[object] = []

    async def __aenter__(self) -> Rig:
        await self.link.open()
        self.link.subscribe(self.got.append)
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.link.close()
        self.sock.close()

    async def send(self, *frames: bytes) -> None:
        for f in frames:
            self.sock.sendto(f, ("127.0.0.1", self.port))
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.2)

    def kinds(self) -> list[tuple[str, int]]:
        return [(m.get_type(), m.get_srcSystem()) for m in self.got]  # type: ignore[attr-defined]


def test_one_wrong_key_future_frame_does_not_cut_the_service_off() -> None:
    """One HEARTBEAT signed with a wrong key, as 1/1, an hour in the future: refused, and the genuine stream goes on
    being accepted (pymavlink's own check recorded its timestamp first and then refused every genuine frame)."""

    async def run() -> tuple[list[tuple[str, int]], dict[str, int]]:
        good = signer(KEY)
        async with Rig() as rig:
            await rig.send(heartbeat(good))
            await rig.send(heartbeat(signer(WRONG, ahead=HOUR)))
            await rig.send(*(heartbeat(good) for _ in range(5)))
            return rig.kinds(), dict(rig.link.counters)

    kinds, counters = asyncio.run(run())
    assert kinds == [("HEARTBEAT", 1)] * 6
    assert counters["bad_signature"] == 1 and counters["unsigned_rejected"] == 1


def test_replayed_and_stale_frames_are_refused_and_counted() -> None:
    async def run() -> tuple[list[tuple[str, int]], dict[str, int]]:
        good = signer(KEY)
        first = position(good, 100)
        async with Rig() as rig:
            await rig.send(first, position(good, 120))
            await rig.send(first)  # a replay: signed with the key, its timestamp not newer than the stream's
            stale = signer(KEY, sysid=1, compid=1, ahead=-2 * 60 * 100_000, link_id=5)  # a new stream 2 min behind
            await rig.send(position(stale, 130))
            await rig.send(position(good, 140))
            return rig.kinds(), dict(rig.link.counters)

    kinds, counters = asyncio.run(run())
    assert kinds == [("LOCAL_POSITION_NED", 1)] * 3
    assert counters["replayed"] == 2 and counters["unsigned_rejected"] == 2


def test_a_validly_signed_future_frame_moves_only_its_own_stream() -> None:
    """A key holder whose clock jumps ahead is believed (it holds the key): its own stream moves on, the streams
    already running are unaffected (a new stream further than a minute behind is refused, as the spec has it)."""

    async def run() -> tuple[list[tuple[str, int]], dict[str, int]]:
        good, other = signer(KEY), signer(KEY, sysid=2, link_id=1)
        async with Rig() as rig:
            await rig.send(heartbeat(good), heartbeat(other))
            await rig.send(heartbeat(signer(KEY, sysid=2, ahead=HOUR, link_id=1)))
            await rig.send(heartbeat(good), heartbeat(other), heartbeat(good))
            return rig.kinds(), dict(rig.link.counters)

    kinds, counters = asyncio.run(run())
    assert kinds == [("HEARTBEAT", 1), ("HEARTBEAT", 2), ("HEARTBEAT", 2), ("HEARTBEAT", 1), ("HEARTBEAT", 1)]
    assert counters["replayed"] == 1  # sysid 2's frame older than its own stream's newest


def test_truncated_signature_frames_lose_nothing_after_them() -> None:
    async def run() -> tuple[list[tuple[str, int]], dict[str, int]]:
        good = signer(KEY)
        async with Rig() as rig:
            await rig.send(heartbeat(good))
            await rig.send(heartbeat(good)[:-4])  # a signature cut short (a datagram of its own)
            await rig.send(heartbeat(good)[:-13])  # the whole signature block gone, the flag still set
            await rig.send(*(heartbeat(good) for _ in range(3)))
            return rig.kinds(), dict(rig.link.counters)

    kinds, counters = asyncio.run(run())
    assert kinds == [("HEARTBEAT", 1)] * 4
    assert counters["bad_data"] + counters["unsigned_rejected"] + counters["rx_errors"] >= 2


def test_the_builtin_sitl_endpoint_survives_a_wrong_key_frame_as_the_service() -> None:
    """The SITL's side: one frame signed with a wrong key as the service (1/191), far in the future, then the
    service's genuine frames: all of them still accepted."""
    port = free_port()
    ep = Endpoint(f"udpin://127.0.0.1:{port}", 1, 1, KEY)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        service = signer(KEY, sysid=1, compid=191)
        frames = [heartbeat(service), heartbeat(signer(WRONG, sysid=1, compid=191, ahead=HOUR))]
        frames += [heartbeat(service) for _ in range(5)]
        got: list[int] = []
        for f in frames:
            tx.sendto(f, ("127.0.0.1", port))
            deadline = time.monotonic() + 2.0
            before = ep.counters["rx"] + ep.counters["bad_data"] + ep.counters["rx_errors"]
            while time.monotonic() < deadline:
                got += [m.get_srcComponent() for m in ep.poll()]
                if ep.counters["rx"] + ep.counters["bad_data"] + ep.counters["rx_errors"] > before:
                    break
                time.sleep(0.01)
        assert got == [191] * 6
        assert ep.counters["bad_signature"] == 1
    finally:
        tx.close()
        ep.close()
