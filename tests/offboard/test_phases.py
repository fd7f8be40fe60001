"""Each phase of the sequence (offboard/sequence.py) on its own, against a PX4 in memory (fakes.MemoryPx4): no UDP,
no SITL. What it sends, what it waits for, when it gives up, and what a stop before arming leaves undone."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

import pytest
from pymavlink.dialects.v20 import common as mav

from pvtol_mav.link.connection import LinkError
from pvtol_mav.link.dialects import Px4Dialect
from pvtol_mav.link.dialects.base import FORCE_ARM_DISARM
from pvtol_mav.link.samples import AttitudeSample, PositionSample
from pvtol_mav.model.units import Scaling
from pvtol_mav.offboard.controller import Controller
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.mission import Mission
from pvtol_mav.offboard.sequence import SEQUENCE, Arm, Connect, Disarm, Land, Liftoff, Offboard, Ready, Step
from pvtol_mav.offboard.spec import FlightSpec, ReadinessSpec
from pvtol_mav.offboard.states import Phase, Streaming
from tests.offboard.fakes import PX4_AUTO_LAND, PX4_OFFBOARD, MemoryPx4

T = TypeVar("T")


def _run(fn: Callable[[], Awaitable[T]]) -> T:
    async def main() -> T:
        return await asyncio.wait_for(fn(), 20.0)

    return asyncio.run(main())


def adopted(link: MemoryPx4, spec: FlightSpec | None = None) -> Flight:
    """A flight whose autopilot (PX4, system 1) has been adopted, as Connect leaves it."""
    flight = Flight(link, spec or FlightSpec(), autopilot="auto")
    flight.link.subscribe(flight.on_message)
    link.autopilot_heartbeat()
    assert flight.failsafes.dialect is not None
    return flight


def on_the_ground(flight: Flight) -> None:
    """The laws built, the vehicle standing at the origin (as SetUp and Ready leave it)."""
    spec = flight.spec
    controller = Controller(spec, 0.55, level_thrust=False)
    flight.loop.fly_with(controller, Mission(spec.mission, Scaling(1.0)), shape_takeoff=True)
    flight.vehicle.pos = PositionSample(5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    flight.vehicle.att = AttitudeSample(5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_the_sequence_is_the_phases_in_order_each_with_a_name_and_a_timeout() -> None:
    assert [s.name for s in SEQUENCE] == ["connect", "set-up", "ready", "offboard", "arm", "liftoff", "mission", "land",
                                          "disarm"]  # fmt: skip
    assert all(issubclass(s, Step) for s in SEQUENCE)
    fixed = [s for s in SEQUENCE if s not in (Ready, Liftoff)]  # those two take theirs from the configuration
    assert all(s.timeout_s > 0 for s in fixed)


def test_connect_adopts_the_autopilot_not_a_ground_station_that_speaks_first() -> None:
    async def main() -> Flight:
        link = MemoryPx4()
        flight = Flight(link, FlightSpec())
        flight.link.subscribe(flight.on_message)
        task = asyncio.ensure_future(Connect().run(flight.ctx))
        await asyncio.sleep(0)
        gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        hb = gcs.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        link._dispatch(link._parser.decode(bytearray(hb.pack(gcs))))
        assert not task.done() and flight.failsafes.dialect is None
        link.autopilot_heartbeat()
        assert await task
        return flight

    flight = _run(main)
    assert flight.phase is Phase.CONNECTED and flight.report.autopilot == "px4"
    assert flight.link.target_system == 1 and flight.vehicle.target == (1, 1)


def test_connect_gives_up_after_its_timeout_with_the_reason() -> None:
    step = Connect()
    step.timeout_s = 0.05
    with pytest.raises(LinkError, match=r"no HEARTBEAT within 0\.05 s"):
        _run(lambda: step.run(Flight(MemoryPx4(), FlightSpec()).ctx))


def test_offboard_asks_for_the_mode_and_ends_when_the_heartbeat_shows_it() -> None:
    link = MemoryPx4()

    async def main() -> Flight:
        flight = adopted(link)
        assert await Offboard().run(flight.ctx)
        return flight

    flight = _run(main)
    assert link.commands() == [mav.MAV_CMD_DO_SET_MODE] and link.custom_mode == PX4_OFFBOARD
    assert flight.phase is Phase.OFFBOARD and not link.armed


def test_offboard_on_a_vehicle_not_on_this_machine_is_refused_without_consent_and_sends_nothing() -> None:
    link = MemoryPx4(remote="the serial line /dev/ttyACM0")

    async def main() -> None:
        await Offboard().run(adopted(link).ctx)

    with pytest.raises(LinkError, match="armed only with --arm"):
        _run(main)
    assert link.commands() == []


def test_a_stop_asked_for_before_offboard_ends_the_sequence_there() -> None:
    link = MemoryPx4()

    async def main() -> None:
        flight = adopted(link)
        flight.ctx.stop_reason = "on a signal"
        await Offboard().run(flight.ctx)

    with pytest.raises(asyncio.CancelledError):
        _run(main)
    assert link.commands() == []


def test_arm_retries_a_refusal_and_reports_what_the_autopilot_said() -> None:
    link = MemoryPx4(refuse_arms=1)
    spec = FlightSpec(readiness=ReadinessSpec(arm_retry_s=0.2))

    async def main() -> Flight:
        flight = adopted(link, spec)
        flight.ctx.deadline_wall = time.monotonic() + 10.0
        assert await Arm().run(flight.ctx)
        return flight

    flight = _run(main)
    assert link.commands() == [mav.MAV_CMD_COMPONENT_ARM_DISARM] * 2 and link.armed
    assert flight.phase is Phase.ARMED
    assert len(flight.report.arming_refusals) == 1 and "Arming denied: not ready" in flight.report.arming_refusals[0]


def test_arm_gives_up_at_the_readiness_deadline() -> None:
    link = MemoryPx4(refuse_arms=1000)
    spec = FlightSpec(readiness=ReadinessSpec(arm_retry_s=0.2))

    async def main() -> None:
        flight = adopted(link, spec)
        flight.ctx.deadline_wall = time.monotonic() + 1.5
        await Arm().run(flight.ctx)

    with pytest.raises(LinkError, match="arming refused until the readiness deadline: Arming denied: not ready"):
        _run(main)
    assert not link.armed and 1 <= len(link.commands()) <= 5  # a try every 0.5 s at most (the reason's 0.3 s wait)


def test_a_liftoff_that_fails_disarms_and_ends_the_sequence() -> None:
    link = MemoryPx4()
    link.armed = True

    async def main() -> tuple[Flight, bool]:
        flight = adopted(link)
        on_the_ground(flight)
        task = asyncio.ensure_future(Liftoff().run(flight.ctx))
        await asyncio.sleep(0)
        assert flight.streaming is Streaming.SPOOL and flight.phase is Phase.LIFTOFF
        flight.request_land("on a test")  # before lift-off: stop there and disarm
        link.autopilot_heartbeat()  # the wait looks again on the next message
        return flight, await task

    flight, go_on = _run(main)
    assert not go_on and flight.report.reason == "landing on a test before lift-off"
    assert link.commands() == [mav.MAV_CMD_COMPONENT_ARM_DISARM] and not link.armed
    assert flight.streaming is Streaming.OFF and flight.phase is Phase.DISARMED


def test_land_ends_at_the_autopilots_on_ground_with_nothing_to_settle() -> None:
    link = MemoryPx4()

    async def main() -> tuple[Flight, bool]:
        flight = adopted(link)
        on_the_ground(flight)
        flight.loop.anchor()
        flight.loop.streaming = Streaming.LAW
        link.extended_state()  # ON_GROUND
        return flight, await Land().run(flight.ctx)

    flight, go_on = _run(main)
    assert go_on and flight.phase is Phase.TOUCHDOWN and flight.streaming is Streaming.LAW


def test_disarm_refused_is_never_forced_the_autopilots_land_disarms() -> None:
    link = MemoryPx4(refuse_disarm=True)
    link.armed = True

    async def main() -> Flight:
        flight = adopted(link)
        on_the_ground(flight)

        async def frames() -> None:  # the idle half second after touchdown is vehicle time: positions advance it
            for i in range(200):
                link.deliver(link.ap.local_position_ned_encode(5000 + 20 * i, 0, 0, 0, 0, 0, 0))
                await asyncio.sleep(0.005)

        feeder = asyncio.ensure_future(frames())
        assert await Disarm().run(flight.ctx)
        feeder.cancel()
        return flight

    flight = _run(main)
    arm_disarm, set_mode = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE
    assert link.commands() == [arm_disarm, set_mode] and link.custom_mode == PX4_AUTO_LAND
    commands = [m for m in link.sent if m.get_type() == "COMMAND_LONG"]
    assert all(m.param2 != FORCE_ARM_DISARM for m in commands)  # never the forced disarm
    assert not link.armed and flight.phase is Phase.DISARMED
    assert any("refused to disarm" in n for n in flight.report.notes)


def test_ready_times_out_with_the_autopilots_reason() -> None:
    spec = FlightSpec(readiness=ReadinessSpec(timeout_s=1.0))
    link = MemoryPx4()

    async def main() -> None:
        flight = adopted(link, spec)
        flight.ctx.deadline_wall = time.monotonic() + 0.3
        task = asyncio.ensure_future(Ready().run(flight.ctx))
        while not task.done():
            link.autopilot_heartbeat()  # no position estimate: never ready
            await asyncio.sleep(0.02)
        await task

    with pytest.raises(LinkError, match="not ready within 1 s"):
        _run(main)


def test_the_dialect_is_px4_from_its_heartbeat() -> None:
    async def main() -> Any:
        return adopted(MemoryPx4()).failsafes.dialect

    assert isinstance(_run(main), Px4Dialect)
