"""A real vehicle is armed only on purpose: on a serial line or a non-loopback address ``fly`` does not arm
without ``--arm`` (or a typed confirmation on a terminal); a SITL on loopback stays one command."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import pytest

from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import parse_url
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.lockstep import frame_gate
from tests.offboard.harness import MOCAP, config, sitl_for


@pytest.mark.parametrize(("url", "where"), [
    ("serial:///dev/ttyACM0:57600", "the serial line /dev/ttyACM0"),
    ("tcp://192.0.2.7:5760", "the address 192.0.2.7"),
    ("udpout://10.1.2.3:14550", "the address 10.1.2.3"),
    ("tcp://127.0.0.1:5760", None),
    ("tcp://localhost:5760", None),
    ("udpin://127.0.0.1:14540", None),
])  # fmt: skip
def test_where_the_vehicle_is(url: str, where: str | None) -> None:
    assert MavlinkConnection(parse_url(url)).remote_vehicle() == where


def test_udpin_on_every_interface_judges_by_the_autopilot_s_address() -> None:
    link = MavlinkConnection(parse_url("udpin://0.0.0.0:14540"))

    class Pin:
        peer = ("192.168.1.20", 14580)
        source = peer

    link._pin = Pin()  # type: ignore[assignment]
    assert link.remote_vehicle() == "the address 192.168.1.20"
    Pin.peer = Pin.source = ("127.0.0.1", 18570)
    assert link.remote_vehicle() is None


def _fly_as_remote(url: str, arm: bool, answer: bool | None) -> tuple[object, list[str]]:
    """A flight whose link says the vehicle is elsewhere (the built-in SITL stands in for it)."""
    asked: list[str] = []

    async def confirm(where: str) -> bool:
        asked.append(where)
        return bool(answer)

    async def run() -> object:
        cfg = config(url, "px4")
        link = MavlinkConnection(parse_url(url), gate=frame_gate(cfg.link.vehicle_clock))
        link.remote_vehicle = lambda: "the address 192.0.2.7"  # type: ignore[method-assign]
        await link.open()
        flight = Flight(link, cfg.flight, autopilot="px4", arm=arm, confirm_arm=confirm if answer is not None else None)
        try:
            return await asyncio.wait_for(flight.run(), 240)
        finally:
            link.close()

    return asyncio.run(run()), asked


@pytest.mark.integration
@pytest.mark.parametrize("answer", [None, False])
def test_a_remote_vehicle_is_not_armed_without_consent(tmp_path: Path, answer: bool | None) -> None:
    log = tmp_path / "sitl.log"
    with sitl_for("px4", "--lockstep", "--speedup", "0", *MOCAP, log_path=log) as url:
        report, asked = _fly_as_remote(url, arm=False, answer=answer)
    assert not report.ok  # type: ignore[attr-defined]
    assert "armed only with --arm" in report.reason  # type: ignore[attr-defined]
    assert asked == ([] if answer is None else ["the address 192.0.2.7"])
    assert re.findall(r"arming: (\w+)", log.read_text()) == []
    assert "offboard" not in report.phases  # type: ignore[attr-defined]


@pytest.mark.integration
def test_a_remote_vehicle_flies_when_the_operator_confirms(tmp_path: Path) -> None:
    with sitl_for("px4", "--lockstep", "--speedup", "0", *MOCAP) as url:
        report, asked = _fly_as_remote(url, arm=False, answer=True)
    assert report.ok, report.reason  # type: ignore[attr-defined]
    assert asked == ["the address 192.0.2.7"]
    assert any("arming confirmed on the terminal" in n for n in report.notes)  # type: ignore[attr-defined]


@pytest.mark.integration
def test_confirm_arm_always_asks_on_loopback_too(tmp_path: Path) -> None:
    """Behind a router on the companion the autopilot's address is loopback: ``link.confirm_arm = "always"``."""
    from pvtol_mav.runner import fly

    log = tmp_path / "sitl.log"
    with sitl_for("px4", "--lockstep", "--speedup", "0", *MOCAP, log_path=log) as url:
        cfg = config(url, "px4", link={"confirm_arm": "always"})
        report = asyncio.run(asyncio.wait_for(fly(cfg), 240))
    assert not report.ok and "armed only with --arm" in report.reason and "this machine's 127.0.0.1" in report.reason
    assert re.findall(r"arming: (\w+)", log.read_text()) == []
