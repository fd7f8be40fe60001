"""Stop means stop at every phase: a signal before arming ends the flight at once and nothing arms afterwards
(with or without an autopilot, on the wall clock or the vehicle's); in the air it lands, then exits; an abort
leaves the vehicle in the autopilot's hold and the report says so."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import parse_url
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.lockstep import frame_gate
from pvtol_mav.procs import free_port, sitl_link, start_child, stop_process
from tests.offboard.harness import MOCAP, ROOT, config, sitl_for
from tests.sitl.harness import sitl_process

pytestmark = pytest.mark.integration

# [wall s] generous bounds for a busy machine: the flight ends in well under a second once stopped (the figures
# are in the report of each run); what these catch is a service that arms anyway, or waits out its timeouts
EXIT_BOUND_S = 20.0


def _fly_cli(tmp_path: Path, connect: str, vehicle_clock: bool) -> subprocess.Popen[str]:
    cfg = tmp_path / "flight.toml"
    cfg.write_text(f'[link]\nconnect = "{connect}"\nautopilot = "px4"\nvehicle_clock = {str(vehicle_clock).lower()}\n')
    return start_child([sys.executable, "-m", "pvtol_mav", "fly", "--config", str(cfg), "--report",
                        str(tmp_path / "report.json")], cwd=ROOT, stdout=subprocess.PIPE,
                       stderr=subprocess.STDOUT, text=True)  # fmt: skip


def _until_line(proc: subprocess.Popen[str], pattern: str, seen: list[str]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        seen.append(line)
        if re.search(pattern, line):
            return
    raise AssertionError(f"the service ended before {pattern!r}:\n{''.join(seen)}")


def _stopped(proc: subprocess.Popen[str], seen: list[str]) -> tuple[int, float]:
    t = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=EXIT_BOUND_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError("the service did not exit after the signal:\n" + "".join(seen) + out) from None
    seen.append(out)
    took = time.monotonic() - t
    print(f"exited {took:.2f} s after the signal")  # the figure the docs quote (-rA shows it)
    return proc.returncode, took


@pytest.mark.parametrize(("phase", "lockstep"), [("connected", False), ("streaming", True), ("offboard", False)])
def test_a_signal_before_arming_ends_the_flight_and_nothing_arms(tmp_path: Path, phase: str, lockstep: bool) -> None:
    log = tmp_path / "sitl.log"
    clock = ("--lockstep", "--speedup", "1") if lockstep else ("--speedup", "1")
    seen: list[str] = []
    with sitl_for("px4", *clock, *MOCAP, log_path=log) as url:
        proc = _fly_cli(tmp_path, url, lockstep)
        try:
            _until_line(proc, rf"phase: {phase}\b", seen)
            code, _ = _stopped(proc, seen)
            time.sleep(3.0)  # long enough for an arming that would follow (the sequence arms within a second)
        finally:
            stop_process(proc)
    report = json.loads((tmp_path / "report.json").read_text())
    armed = re.findall(r"arming: (\w+)", log.read_text())
    # the phase the stop came in: the signal follows the line it waited for by a few ms (more on a busy machine),
    # and in lockstep the sequence may have entered offboard meanwhile
    came_in = re.search(r"phase (\w+)\)$", report["reason"])
    if phase == "offboard" or (came_in and came_in.group(1) == "offboard"):
        # the arming may already be on its way: undone at once, never flown
        assert armed in ([], ["armed", "disarmed"]), armed
        assert "liftoff" not in report["phases"] or "takeoff" not in report["phases"]
    else:
        assert armed == [], "".join(seen)
    assert code != 0 and not report["ok"]
    assert report["reason"].startswith("stopped before arming (on a signal") or "landing on a signal" in str(
        report["notes"]), report  # fmt: skip


@pytest.mark.parametrize("vehicle_clock", [False, True])
def test_a_signal_with_no_autopilot_exits_at_once(tmp_path: Path, vehicle_clock: bool) -> None:
    """Nobody on the other end (the SITL gone, a wrong port): the service waits for a HEARTBEAT; a signal ends it."""
    seen: list[str] = []
    proc = _fly_cli(tmp_path, f"udpin://127.0.0.1:{free_port()}", vehicle_clock)
    try:
        _until_line(proc, r"pvtol-mav fly:", seen)
        time.sleep(1.0)
        code, _ = _stopped(proc, seen)
    finally:
        stop_process(proc)
    report = json.loads((tmp_path / "report.json").read_text())
    assert code != 0 and report["reason"] == "stopped before arming (on a signal, phase connect)", report


def test_the_sitl_gone_during_set_up_then_a_signal(tmp_path: Path) -> None:
    """In lockstep, the vehicle's clock stops with the SITL: a signal still ends the flight."""
    seen: list[str] = []
    sitl_url, connect = sitl_link("px4")
    with sitl_process("--autopilot", "px4", "--connect", sitl_url, "--lockstep", "--speedup", "1", *MOCAP) as sitl:
        proc = _fly_cli(tmp_path, connect, True)
        try:
            _until_line(proc, r"phase: connected\b", seen)
            sitl.kill()
            sitl.wait()
            time.sleep(1.0)
            code, _ = _stopped(proc, seen)
        finally:
            stop_process(proc)
    report = json.loads((tmp_path / "report.json").read_text())
    assert code != 0 and report["reason"].startswith("stopped before arming (on a signal"), report


def test_abort_leaves_the_vehicle_in_the_autopilots_hold_and_says_so(tmp_path: Path) -> None:
    """An abort in the hover: the flight ends once the autopilot shows its hold mode (not a minute later), with
    the vehicle armed in AUTO.LOITER, and the report says so plainly."""

    async def run(url: str) -> tuple[object, float, float]:
        cfg = config(url, "px4")
        link = MavlinkConnection(parse_url(url), gate=frame_gate(cfg.link.vehicle_clock))
        await link.open()
        box: list[Flight] = []
        t_abort: list[float] = []

        def progress(phase: str, _st: object) -> None:
            if phase == "hover" and not t_abort:
                t_abort.append(box[0].vehicle.t_s)
                box[0].abort_to_hold()

        flight = Flight(link, cfg.flight, autopilot="px4", progress=progress)
        box.append(flight)
        try:
            report = await asyncio.wait_for(flight.run(), 240)
        finally:
            link.close()
        return report, t_abort[0], flight.vehicle.t_s

    with sitl_for("px4", "--lockstep", "--speedup", "4", *MOCAP) as url:
        report, t_abort, t_end = asyncio.run(run(url))
    assert report.reason.startswith("aborted: the vehicle is in the autopilot's AUTO.LOITER mode, armed in the air")
    assert "pilot's or the ground station's" in report.reason
    assert t_end - t_abort < 5.0  # vehicle seconds: the flight ends on the hold mode's HEARTBEAT
