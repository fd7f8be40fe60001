"""MAVLink triggers (MISSION_START, NAV_LAND to the service's component) only from the ground stations the
operator names (``serve.gcs_sysids``, default 255): from any other system id refused with DENIED and counted; the
RC switch read only from our own autopilot's RC_CHANNELS."""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from pvtol_mav.serve.spec import ServeSpec, ServeSpecError
from pvtol_mav.serve.triggers import MavlinkTriggers


class FakeLink:
    target_system = 1

    def __init__(self) -> None:
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.sent: list[Any] = []

    def send(self, msg: Any) -> None:
        self.sent.append(msg)


def frame(sysid: int, compid: int, build: Any) -> Any:
    """A message as it arrives: encoded by ``sysid``/``compid``, decoded by a receiver."""
    mav = mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    rx = mavutil.mavlink.MAVLink(None)
    return rx.decode(bytearray(build(mav).pack(mav)))


def rig(**spec: Any) -> tuple[MavlinkTriggers, FakeLink, list[str]]:
    link = FakeLink()
    calls: list[str] = []
    trig = MavlinkTriggers(link, ServeSpec(**spec), lambda who: calls.append("takeoff " + who),  # type: ignore[arg-type]
                           lambda who: calls.append("land " + who), sysid=1, compid=191)  # fmt: skip
    return trig, link, calls


def start(sysid: int, confirmation: int = 0) -> Any:
    return frame(sysid, 1, lambda m: m.command_long_encode(1, 191, 300, confirmation, 0, 0, 0, 0, 0, 0, 0))


def test_a_command_from_an_unlisted_system_is_denied_and_counted() -> None:
    trig, link, calls = rig()
    for _ in range(3):
        trig.on_message(start(77))
    trig.on_message(frame(77, 1, lambda m: m.command_long_encode(1, 191, 21, 0, 0, 0, 0, 0, 0, 0, 0)))
    assert calls == []
    assert trig.counters["unauthorized"] == 4 and trig.counters["commands"] == 0
    acks = [m for m in link.sent if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result, a.target_system) for a in acks] == [(300, 2, 77)] * 3 + [(21, 2, 77)]
    trig.on_message(start(255))
    assert calls == ["takeoff MAVLink command from 255/1"] and trig.counters["commands"] == 1


def test_the_operator_names_the_ground_stations() -> None:
    trig, _, calls = rig(gcs_sysids=[250, 251])
    trig.on_message(start(255))
    trig.on_message(start(251))
    assert calls == ["takeoff MAVLink command from 251/1"] and trig.counters["unauthorized"] == 1
    for bad in ([], [0], [256], ["255"], [True], 255):
        try:
            ServeSpec(gcs_sysids=bad)  # type: ignore[arg-type]
        except ServeSpecError as exc:
            assert "serve.gcs_sysids" in str(exc)
        else:
            raise AssertionError(f"gcs_sysids={bad!r} accepted")


def test_the_rc_switch_is_read_from_our_autopilot_only() -> None:
    trig, _, calls = rig(rc_channel=7)

    def rc(sysid: int, us: int) -> Any:
        return frame(sysid, 1, lambda m: m.rc_channels_encode(0, 8, *([1500] * 6), us, *([0] * 11), 255))

    for us in (1000, 2000):  # another system's RC_CHANNELS, as the autopilot's component: ignored
        trig.on_message(rc(2, us))
    assert calls == [] and trig.switch is None
    for us in (1000, 2000):
        trig.on_message(rc(1, us))
    assert calls == ["takeoff RC switch (channel 7)"]
