"""Property-based fuzzing (hypothesis) of the service's packet-to-sample path: bytes -> pymavlink parser ->
Flight.on_message -> control tick. Whatever arrives, nothing raises, and every setpoint sent is finite, unit and
inside the limits; what is not used is counted."""

from __future__ import annotations

import asyncio
import math
import os

os.environ.setdefault("MAVLINK20", "1")

from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as dialect

from pvtol_mav.link.connection import LinkBase
from pvtol_mav.link.dialects import Px4Dialect
from pvtol_mav.link.samples import AttitudeSample, PositionSample
from pvtol_mav.model.units import Scaling
from pvtol_mav.offboard.controller import Controller
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.frames import PlaneFrame
from pvtol_mav.offboard.mission import Mission
from pvtol_mav.offboard.readiness import Readiness
from pvtol_mav.offboard.setpoint import Limits
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import Streaming


class FakeLink(LinkBase):
    def __init__(self) -> None:
        super().__init__()
        self._mav = dialect.MAVLink(None, srcSystem=1, srcComponent=191)
        self.sent: list[Any] = []

    @property
    def mav(self) -> Any:
        return self._mav

    def send(self, msg: Any) -> None:
        self.sent.append(msg)


def flying() -> tuple[Flight, FakeLink]:
    link = FakeLink()
    spec = FlightSpec()
    f = Flight(link, spec)
    f.failsafes.dialect = Px4Dialect()
    controller = Controller(spec, 0.55, level_thrust=False)
    f.loop.fly_with(controller, Mission(spec.mission, Scaling(1.0)), shape_takeoff=True)
    f.loop.frame = PlaneFrame(0.0, 0.0, 0.0, 0.0)
    f.vehicle.attach(1, 1, Readiness(Px4Dialect.estimator_message, 0.0))  # our autopilot: system 1, component 1
    f.vehicle.pos = PositionSample(5.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
    f.vehicle.att = AttitudeSample(5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    controller.lifted_off(2.0)  # the ramp at 1.1 of the hover then: a bound above it, the hover kept
    assert controller.hover_estimate == 0.55
    f.events.mission_t0 = 0.0
    f.loop.streaming = Streaming.LAW
    return f, link


autopilot = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


def _frames(draw: Any) -> bytes:
    kind = draw(st.sampled_from(["random", "position", "attitude", "heartbeat", "mutated"]))
    if kind == "random":
        return bytes(draw(st.binary(min_size=1, max_size=300)))
    t = draw(st.one_of(st.integers(0, 2**32 - 1), st.integers(4_900, 7_000)))  # random, or near the stream's time
    if kind == "position":
        msg = autopilot.local_position_ned_encode(t, *(draw(floats) for _ in range(6)))
    elif kind == "attitude":
        msg = autopilot.attitude_encode(t, *(draw(floats) for _ in range(6)))
    else:
        msg = autopilot.heartbeat_encode(2, 12, draw(st.integers(0, 255)), draw(st.integers(0, 2**32 - 1)), 4, 3)
    buf = bytearray(msg.pack(autopilot))
    if kind == "mutated":
        for _ in range(draw(st.integers(1, 4))):
            buf[draw(st.integers(0, len(buf) - 1))] ^= draw(st.integers(1, 255))
    return bytes(buf)


frames = st.composite(lambda draw: [_frames(draw) for _ in range(draw(st.integers(1, 30)))])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames())
def test_any_packets_leave_the_tick_safe(packets: list[bytes]) -> None:
    async def run() -> tuple[Flight, FakeLink]:
        f, link = flying()
        parser = dialect.MAVLink(None)
        parser.robust_parsing = True
        for p in packets:
            for m in parser.parse_buffer(p) or []:
                if m.get_type() != "BAD_DATA":
                    f.on_message(m)
        await asyncio.sleep(0)
        return f, link

    _, link = asyncio.run(run())
    lim = Limits()
    for m in link.sent:
        if m.get_type() != "SET_ATTITUDE_TARGET":
            continue
        assert all(math.isfinite(v) for v in (*m.q, m.thrust, m.body_roll_rate))
        assert abs(math.sqrt(sum(v * v for v in m.q)) - 1.0) < 1e-5
        assert 0.0 <= m.thrust <= lim.thrust_max + 1e-6


def test_a_valid_sample_gives_one_setpoint_and_a_stale_one_none() -> None:
    async def run() -> tuple[Flight, FakeLink]:
        f, link = flying()
        decoder = dialect.MAVLink(None)
        good = decoder.decode(bytearray(autopilot.local_position_ned_encode(5020, 0, 0, -1, 0, 0, 0).pack(autopilot)))
        f.on_message(good)
        f.on_message(good)  # the same stamp again: a replay
        other = dialect.MAVLink(None, srcSystem=77, srcComponent=1)
        f.on_message(decoder.decode(bytearray(other.local_position_ned_encode(5040, 9, 9, -1, 0, 0, 0).pack(other))))
        return f, link

    f, link = asyncio.run(run())
    assert [m.get_type() for m in link.sent] == ["SET_ATTITUDE_TARGET"]
    assert f.report.rejected_samples == 2


def test_a_failsafe_leaves_a_level_hover_setpoint_not_the_laws_last() -> None:
    """Until the autopilot's own loss timeout it flies the last setpoint: make it a level one at hover thrust."""

    async def run() -> FakeLink:
        f, link = flying()
        f.failsafes.trip("heartbeat_lost", "test", False)
        return link

    link = asyncio.run(run())
    last = link.sent[-1]
    assert last.get_type() == "SET_ATTITUDE_TARGET"
    assert list(last.q) == [1.0, 0.0, 0.0, 0.0] and abs(last.thrust - 0.55) < 1e-6
