"""A lockstep simulator's link (``by_frame``): what comes between two state frames is delivered with the second,
in order, however the datagrams are read; what no frame follows is delivered after a bounded hold."""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import AsyncIterator
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil

from pvtol_mav.link import connection
from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import parse_url
from pvtol_mav.procs import free_port


async def _until(cond, timeout_s: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not cond():
        assert loop.time() < deadline, "timed out"
        await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def _link_and_vehicle(by_frame: bool, seen: list[str]) -> AsyncIterator[Any]:
    """The service's link (types of what it delivers into ``seen``) and a vehicle sending to it."""
    port = free_port()
    link = MavlinkConnection(parse_url(f"udpin://127.0.0.1:{port}"), by_frame=by_frame)
    await link.open()
    link.subscribe(lambda m: seen.append(m.get_type()))
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        yield vehicle.mav
    finally:
        link.close()
        vehicle.close()


@pytest.mark.parametrize("by_frame", [True, False])
def test_messages_before_a_frame_come_with_it(monkeypatch: pytest.MonkeyPatch, by_frame: bool) -> None:
    monkeypatch.setattr(connection, "BY_FRAME_HOLD_S", 30.0)  # no frame-less delivery in this test's time
    seen: list[str] = []

    async def main() -> None:
        async with _link_and_vehicle(by_frame, seen) as vehicle:
            vehicle.heartbeat_send(2, 12, 0, 0, 3)
            vehicle.attitude_send(20, 0, 0, 0, 0, 0, 0)
            if by_frame:
                await asyncio.sleep(0.3)  # read, and held: no frame yet
                assert seen == []
            else:
                await _until(lambda: len(seen) == 2)
            vehicle.local_position_ned_send(20, 0, 0, 0, 0, 0, 0)
            await _until(lambda: len(seen) == 3)

    asyncio.run(main())
    assert seen == ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"]


def test_what_no_frame_follows_is_delivered_after_the_hold(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(connection, "BY_FRAME_HOLD_S", 0.2)
    seen: list[str] = []

    async def main() -> None:
        async with _link_and_vehicle(True, seen) as vehicle:
            vehicle.heartbeat_send(2, 12, 0, 0, 3)  # ArduCopter before it uses GPS sends no frames
            await _until(lambda: seen == ["HEARTBEAT"])

    asyncio.run(main())
