"""Failsafes against the built-in SITL: a telemetry outage commands LAND in time, a pilot's mode change makes the
service yield at once, a killed service leaves the autopilot's own offboard-loss failsafe to land the vehicle,
and with a signing key unsigned traffic from a third party is refused by both ends."""

from __future__ import annotations

import ast
import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pvtol_mav.logs import read_log
from pvtol_mav.procs import free_port, start_child, stop_process
from tests.offboard.harness import (
    LOCKSTEP_TIMEOUT_S,
    ROOT,
    TELEMETRY_TIMEOUT_S,
    config,
    fly_once,
    sitl_for,
    tlog_kinds,
)
from tests.sitl.harness import Client, observer, sitl_process, wait_for

pytestmark = pytest.mark.integration
PX4_AUTO_LAND = (4 << 16) | (6 << 24)


def _mode_changes(log: Path) -> list[tuple[float, str]]:
    return [(float(t), text) for t, text in re.findall(r"t=([\d.]+)s mode: (.*)", log.read_text())]


def test_telemetry_outage_commands_land_within_timeout(tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text("[downlink]\noutages = [[18.0, 2.0]]\n")
    log = tmp_path / "sitl.log"
    # lockstep until the outage: the vehicle waits for the service, so that a busy machine cannot look like a stale
    # link; in the outage no setpoint answers the frame, and the service's 0.3 s timeout (wall) and its LAND meet
    # a vehicle that waited 0.25 s (wall) and then runs free in real time
    with sitl_for("px4", "--lockstep", "--speedup", "1", "--faults", str(faults), log_path=log) as url:
        report = fly_once(config(url, "px4", failsafe={"telemetry_timeout_s": 0.3}))
    kinds = [f.kind for f in report.failsafes]
    assert kinds and kinds[0] == "telemetry_stale"
    land = [t for t, text in _mode_changes(log) if "AUTO.LAND (commanded)" in text]
    assert land, log.read_text()[-2000:]
    assert 18.0 <= land[0] <= 18.0 + 0.3 + 0.2  # within the 0.3 s timeout, then LAND within 0.2 s
    assert not [t for t, text in _mode_changes(log) if "(failsafe)" in text and t < land[0]]
    assert report.landed and report.disarmed  # the autopilot landed it


def test_pilot_mode_change_stops_streaming_at_once(tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text("pilot_mode_switch = [[18.0, 'POSCTL']]\n")
    with sitl_for("px4", "--lockstep", "--speedup", "0", "--faults", str(faults)) as url:
        report = fly_once(config(url, "px4"), log_dir=tmp_path)
    fs = [f for f in report.failsafes if f.kind == "mode_change"]
    assert fs and "POSCTL" in fs[0].detail, (report.failsafes, report.reason if hasattr(report, "reason") else report)
    # seen in the next HEARTBEAT (1 Hz), and not one setpoint of the law after it
    assert 18.0 <= fs[0].t_s <= 19.05
    log = read_log(tmp_path)
    t_last = log["t_s"][-1]
    assert t_last <= fs[0].t_s
    assert not report.ok


def test_killed_service_leaves_the_autopilot_to_land(tmp_path: Path) -> None:
    port, obs_port = free_port(), free_port()
    obs = observer(f"udpin:127.0.0.1:{obs_port}")
    cfg = tmp_path / "flight.toml"
    # lockstep while the service flies (a busy machine slows the vehicle with it); once it is killed the SITL runs
    # free at speed-up 2 and meets its own offboard-loss failsafe
    cfg.write_text(
        f'[link]\nconnect = "udpin://127.0.0.1:{port}"\n[failsafe]\ntelemetry_timeout_s = {TELEMETRY_TIMEOUT_S}\n'
    )
    sitl_log, svc_log = tmp_path / "sitl.log", tmp_path / "service.log"
    with sitl_process("--connect", f"udpout://127.0.0.1:{port}", "--connect", f"udpout://127.0.0.1:{obs_port}",
                      "--lockstep", "--lockstep-timeout", LOCKSTEP_TIMEOUT_S, "--speedup", "2",
                      log_path=sitl_log), open(svc_log, "wb") as svc_out:  # fmt: skip
        svc = start_child([sys.executable, "-m", "pvtol_mav", "fly", "--config", str(cfg)], cwd=ROOT, stdout=svc_out,
                          stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            try:
                # in flight at about 1 m: the default estimate (the flavour's own, GPS-aided) starts a few cm off
                # the ground and reads the 1 m hover 0.9-1.0 m above that, so no absolute height: 0.7 m climbed
                ground_z = wait_for(obs, "LOCAL_POSITION_NED", 30.0).z
                wait_for(obs, "LOCAL_POSITION_NED", 60.0, lambda m: m.z < ground_z - 0.7)
            except AssertionError as e:
                raise AssertionError(f"{e}\n--- service:\n{svc_log.read_text()[-3000:]}\n--- sitl:\n"
                                     f"{sitl_log.read_text()[-3000:]}") from None  # fmt: skip
            svc.kill()  # SIGKILL: no landing, no goodbye
            svc.wait(timeout=5)
            hb = wait_for(obs, "HEARTBEAT", 10.0, lambda m: m.custom_mode == PX4_AUTO_LAND)
            assert hb.base_mode & 128
            wait_for(obs, "EXTENDED_SYS_STATE", 30.0, lambda m: m.landed_state == 1)
            wait_for(obs, "HEARTBEAT", 10.0, lambda m: not m.base_mode & 128)
        finally:
            if svc.poll() is None:
                svc.kill()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_signing_refuses_unsigned_traffic_at_both_ends(backend: str, tmp_path: Path) -> None:
    """With a key at both ends an intruder's unsigned packets change nothing; MAVSDK signs and verifies through
    the backend's proxy (it cannot itself), and the tlog holds the signed traffic as pymavlink reads it."""
    key = tmp_path / "key.hex"
    key.write_text(os.urandom(32).hex())
    third = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    third.bind(("127.0.0.1", 0))
    third.settimeout(0.2)
    port = third.getsockname()[1]
    log = tmp_path / "sitl.log"
    client = Client(sysid=77, compid=1)
    stop = threading.Event()
    service_addr: list[tuple[str, int]] = []

    def intruder() -> None:
        """Unsigned commands to the SITL (disarm, force) and spoofed positions to the service."""
        sitl_addr = None
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                _, sitl_addr = third.recvfrom(4096)
            if sitl_addr is not None:
                third.sendto(client.mav.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(client.mav),
                             sitl_addr)  # fmt: skip
            if service_addr:
                third.sendto(client.mav.local_position_ned_encode(0, 50.0, 50.0, -5.0, 0, 0, 0).pack(client.mav),
                             service_addr[0])  # fmt: skip
            time.sleep(0.05)

    threading.Thread(target=intruder, daemon=True).start()
    with sitl_for("px4", "--lockstep", "--speedup", "0", "--signing-key", str(key), "--connect",
                  f"udpout://127.0.0.1:{port}", log_path=log) as url:  # fmt: skip
        service_addr.append(("127.0.0.1", int(url.rsplit(":", 1)[1])))
        report = fly_once(config(url, "px4", link={"signing_key": str(key), "backend": backend}),
                          log_dir=tmp_path / "log")  # fmt: skip
        stop.set()
    # the intruder changed nothing: a forced disarm in flight, or positions 50 m off, would have ended the flight
    assert report.ok, report.reason
    # the service refused the spoofed positions: unsigned, or (once the autopilot's address is pinned, whichever
    # came first on a busy machine) from another address, unparsed
    assert report.counters["unsigned_rejected"] + report.counters["foreign_datagrams"] > 0
    text = log.read_text()
    counters = ast.literal_eval(text[text.rindex("counters ") + 9 :].strip().splitlines()[0])
    assert counters["link_bad_data"] > 0  # the SITL refused the unsigned commands (pymavlink: invalid signature)
    assert [m for m in re.findall(r"arming: (\w+)", text)] == ["armed", "disarmed"]
    kinds = tlog_kinds(tmp_path / "log" / "flight.tlog")
    assert kinds["LOCAL_POSITION_NED"] > 1000 and kinds["SET_ATTITUDE_TARGET"] > 1000


def test_mavsdk_backend_does_not_resend_a_stale_setpoint(tmp_path: Path) -> None:
    """The control tick raises mid-flight: with the MAVSDK backend nothing re-sends the last setpoint, so the
    autopilot's offboard-loss failsafe lands the vehicle (MAVSDK's Offboard plugin would keep it flying)."""
    from pvtol_mav.offboard import controller as ctl

    log = tmp_path / "sitl.log"
    original = ctl.Controller.tick
    calls = {"n": 0}

    def failing_tick(self, *a, **kw):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] > 300:  # 6 s into the flight, hovering
            raise RuntimeError("controller hung")
        return original(self, *a, **kw)

    ctl.Controller.tick = failing_tick  # type: ignore[method-assign]
    try:
        # lockstep: the vehicle waits for each setpoint, so that a busy machine cannot look like a stale link;
        # once they stop it runs free and meets its offboard-loss failsafe
        with sitl_for("px4", "--lockstep", "--speedup", "0", log_path=log) as url:
            report = fly_once(config(url, "px4", link={"backend": "mavsdk"}))
    finally:
        ctl.Controller.tick = original  # type: ignore[method-assign]
    assert [f.kind for f in report.failsafes] == ["controller_exception"]
    text = log.read_text()
    assert "Failsafe activated: no offboard signal" in text
    assert report.landed and report.disarmed


def test_geofence_commands_land() -> None:
    with sitl_for("px4", "--lockstep", "--speedup", "0") as url:
        report = fly_once(config(url, "px4", mission={"step_m": 6.0}, failsafe={"fence_lateral_m": 3.0}))
    fs = report.failsafes
    assert fs and fs[0].kind == "geofence" and "lateral 3.0" in fs[0].detail
    assert report.landed and report.disarmed


def test_sigint_lands_then_disarms(tmp_path: Path) -> None:
    """The first SIGINT during the hover: a landing from where it is, then disarm, exit code 1 (mission cut)."""
    report_path = tmp_path / "report.json"
    demo = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--report", str(report_path), "--log",
                             str(tmp_path / "log")], cwd=ROOT, stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert demo.stdout is not None
    try:
        for line in demo.stdout:
            if "phase: hover" in line:
                demo.send_signal(signal.SIGINT)
                break
        demo.communicate(timeout=120)
    finally:
        stop_process(demo)
    import json

    r = json.loads(report_path.read_text())
    assert any("landing on a signal" in n for n in r["notes"])
    assert "trajectory" not in r["phases"] and r["phases"][-3:] == ["land", "touchdown", "disarmed"]
    assert r["landed"] and r["disarmed"]


def test_ctrl_c_to_the_terminals_process_group_lands_the_demo(tmp_path: Path) -> None:
    """Ctrl-C in a terminal signals the whole foreground process group: the SITL (in a group of its own) flies on,
    the service lands the vehicle and disarms, then stops the SITL (before, the SITL died with the service: a
    telemetry_stale failsafe and a FAILED demo)."""
    import json

    report_path = tmp_path / "report.json"
    demo = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--report", str(report_path), "--log",
                        str(tmp_path / "log")], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                       start_new_session=True)  # fmt: skip  # a group of its own, as a shell gives a job
    assert demo.stdout is not None
    try:
        for line in demo.stdout:
            if "phase: hover" in line:
                os.killpg(demo.pid, signal.SIGINT)
                break
        demo.communicate(timeout=120)
    finally:
        stop_process(demo)
    r = json.loads(report_path.read_text())
    assert any("landing on a signal" in n for n in r["notes"]), r
    assert not r["failsafes"] and r["phases"][-3:] == ["land", "touchdown", "disarmed"]
    assert r["landed"] and r["disarmed"]


def test_a_sitl_that_dies_at_start_is_reported_with_its_last_lines(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "pvtol_mav", "demo", "--log", str(tmp_path / "log"), "--sitl-arg=--plant=nonexistent"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 1
    assert "the built-in SITL exited (code 2)" in out.stdout
    assert "invalid choice: 'nonexistent'" in out.stdout  # its last lines: what it said
    assert "FAILED: the built-in SITL exited (code 2)" in out.stdout
