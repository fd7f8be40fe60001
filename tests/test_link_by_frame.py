"""A lockstep simulator's link (``gate=FrameGate()``, offboard/lockstep.py): what comes between two state frames is
delivered with the second, in order, however the datagrams are read; what no frame follows is delivered once it
spans ``FRAMELESS_S`` of the vehicle's time or holds two HEARTBEATs, never by the wall clock."""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import AsyncIterator
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil

from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import parse_url
from pvtol_mav.offboard.lockstep import FRAMELESS_S, FrameGate, frame_gate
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
    link = MavlinkConnection(parse_url(f"udpin://127.0.0.1:{port}"), gate=frame_gate(by_frame))
    await link.open()
    link.subscribe(lambda m: seen.append(m.get_type()))
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        yield vehicle.mav
    finally:
        link.close()
        vehicle.close()


@pytest.mark.parametrize("by_frame", [True, False])
def test_messages_before_a_frame_come_with_it(by_frame: bool) -> None:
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


def test_what_no_frame_follows_waits_for_the_vehicles_time_not_the_wall_clock() -> None:
    seen: list[str] = []
    span_ms = round(FRAMELESS_S * 1000)

    async def main() -> None:
        async with _link_and_vehicle(True, seen) as vehicle:
            vehicle.local_position_ned_send(20, 0, 0, 0, 0, 0, 0)
            await _until(lambda: seen == ["LOCAL_POSITION_NED"])
            vehicle.attitude_send(40, 0, 0, 0, 0, 0, 0)  # the frames after it lost
            await asyncio.sleep(0.5)  # however long on the wall clock: held
            assert seen == ["LOCAL_POSITION_NED"]
            vehicle.attitude_send(20 + span_ms, 0, 0, 0, 0, 0, 0)  # FRAMELESS_S of the vehicle's time since
            await _until(lambda: len(seen) == 3)
            vehicle.heartbeat_send(2, 12, 0, 0, 3)  # ArduCopter before it uses GPS sends no frames: a vehicle
            await asyncio.sleep(0.3)  # second of HEARTBEATs is what is waited for
            assert len(seen) == 3
            vehicle.heartbeat_send(2, 12, 0, 0, 3)
            await _until(lambda: len(seen) == 5)

    asyncio.run(main())
    assert seen == ["LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE", "HEARTBEAT", "HEARTBEAT"]


class _Msg:
    def __init__(self, kind: str, ms: int | None = None) -> None:
        self.kind = kind
        if ms is not None:
            self.time_boot_ms = ms

    def get_type(self) -> str:
        return self.kind


def test_the_gate_hands_over_a_frame_at_a_time_in_order() -> None:
    gate = FrameGate()
    out = [[m.get_type() for m in gate(_Msg(k, ms))] for k, ms in
           [("HEARTBEAT", None), ("ATTITUDE", 0), ("COMMAND_ACK", None), ("LOCAL_POSITION_NED", 0),
            ("ATTITUDE", 20), ("LOCAL_POSITION_NED", 20), ("ATTITUDE", 10)]]  # fmt: skip
    assert out == [[], [], [], ["HEARTBEAT", "ATTITUDE", "COMMAND_ACK", "LOCAL_POSITION_NED"], [],
                   ["ATTITUDE", "LOCAL_POSITION_NED"], []]  # fmt: skip
    assert gate.held == 1  # older than the frame (out of order): it waits for the next one
