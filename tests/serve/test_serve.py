"""``pvtol-mav serve``: many missions in one process, the link lost and found, commands refused with reasons,
the broker and the disk failing under it."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest

from pvtol_mav.config import Config
from pvtol_mav.procs import free_port, start_child
from pvtol_mav.serve.daemon import Service
from pvtol_mav.telemetry.mqtt import MqttSpec
from tests.offboard.harness import MOCAP, ROOT, config
from tests.sitl.harness import sitl_process
from tests.telemetry.harness import mosquitto

pytestmark = pytest.mark.integration

SPEEDUP = 3.0
MISSION = {"hover_s": 3.0, "step_m": 0.5, "trajectory_s": 3.0}  # a short mission: the service is under test here


def serve_config(port: int, **sections: dict[str, Any]) -> Config:
    # on the vehicle's clock: a SITL process that a loaded machine stalls for a moment stalls its clock too, and
    # that must not end a mission that tests the service
    return config(f"udpin://127.0.0.1:{port}", "px4", link={"time_scale": SPEEDUP, "vehicle_clock": True},
                  mission=MISSION, readiness={"settle_s": 1.0}, **sections)  # fmt: skip


# PX4's offboard loss at 3 s of vehicle time (1 s by default): at a 3x speed-up 1 s is a third of a wall second, which
# a busy machine's stall of one process can take (the vehicle then leaves OFFBOARD: ``mode_change``). The service is
# under test here; the failsafe has its own tests (``tests/offboard/test_failsafes.py``).
PATIENT_OFFBOARD_LOSS = ("--param", "COM_OF_LOSS_T=3")


def sitl_on(port: int, *extra: str) -> Any:
    return sitl_process("--autopilot", "px4", "--connect", f"udpout://127.0.0.1:{port}", "--speedup", str(SPEEDUP),
                        *MOCAP, *PATIENT_OFFBOARD_LOSS, *extra)  # fmt: skip


async def until(cond: Callable[[], bool], what: str, timeout_s: float = 120.0) -> None:
    """Wait on the condition itself; the bound only stops a hung test."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


async def serving(svc: Service, body: Callable[[Service], Awaitable[None]]) -> int:
    task = asyncio.create_task(svc.run())
    try:
        await body(svc)
    finally:
        svc.stop()
    return await asyncio.wait_for(task, 120)


async def ready(svc: Service, what: str) -> None:
    """Idle, with the vehicle disarmed (after a failsafe the autopilot lands it first)."""
    await until(lambda: svc.state == "idle" and not svc.link.armed, what)


async def fly_mission(svc: Service, number: int) -> None:
    await ready(svc, f"idle before mission {number}")
    assert svc.request_takeoff("the test") is None
    await until(lambda: len(svc.missions) == number and svc.state != "flying", f"mission {number} to end")


async def hovering(svc: Service, number: int) -> None:
    """Until mission ``number`` hovers; a mission that ended before is a failure, with its reason."""
    await until(lambda: (svc.flight is not None and svc.flight.phase == "hover") or len(svc.missions) > number
                or (len(svc.missions) == number and svc.flight is None), f"mission {number} hovering")  # fmt: skip
    assert svc.flight is not None, f"mission {number} ended before hovering: {svc.missions[-1].reason}"


def test_three_missions_in_one_process_each_with_its_logs(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Three missions in one service, each with its own directory of logs; the second's on a full disk (its files
    are /dev/full: every write is ENOSPC) flies all the same, its report says its log is not complete, and the
    error is logged once per file, not once per row."""
    port = free_port()
    full = tmp_path / "mission-0002"
    full.mkdir()
    for name in ("flight.csv", "flight.tlog"):
        (full / name).symlink_to("/dev/full")

    async def body(svc: Service) -> None:
        for n in (1, 2, 3):
            await fly_mission(svc, n)
            await until(lambda: svc.state == "idle", f"idle after mission {n}")

    with sitl_on(port):
        svc = Service(serve_config(port), log_dir=tmp_path)
        rc = asyncio.run(serving(svc, body))
    assert [m.ok for m in svc.missions] == [True, True, True], [m.reason for m in svc.missions]
    assert rc == 0
    for r in svc.reports:
        assert r.landed and r.disarmed and r.hover_rms_lateral_m <= 0.03
    dirs = sorted(tmp_path.glob("mission-*"))
    assert [d.name for d in dirs] == ["mission-0001", "mission-0002", "mission-0003"]
    for d in dirs:
        assert json.loads((d / "report.json").read_text())["ok"]
    for d in (dirs[0], dirs[2]):
        assert (d / "flight.csv").stat().st_size > 10_000 and (d / "flight.tlog").stat().st_size > 10_000
    assert any("log not complete" in n and "No space left" in n for n in svc.reports[1].notes), svc.reports[1].notes
    assert not any("log not complete" in n for n in svc.reports[0].notes + svc.reports[2].notes)
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert 1 <= sum("No space left" in e for e in errors) <= 2, errors  # two files
    assert svc.link.reconnects == 0


def test_sitl_killed_and_restarted_between_missions_and_in_flight(tmp_path: Path) -> None:
    """The autopilot reboots while idle (between missions) and while a mission flies: the service says
    link_lost, comes back to idle by itself, and the next mission flies — without a restart of the service."""
    port = free_port()
    states: list[str] = []

    async def body(svc: Service) -> None:
        with sitl_on(port):
            await fly_mission(svc, 1)
        await until(lambda: svc.state == "link_lost", "link_lost after the SITL stopped")
        with sitl_on(port):
            await until(lambda: svc.state == "idle", "idle after the reboot")
            assert svc.request_takeoff("the test") is None
            await hovering(svc, 2)
        # rebooted mid-flight (killed, started again): the flight's own failsafe ends the mission once the
        # autopilot is back and disarmed, and the service goes back to idle by itself
        with sitl_on(port):
            await until(lambda: len(svc.missions) == 2 and svc.flight is None, "mission 2 to end", 180)
            await fly_mission(svc, 3)

    svc = Service(serve_config(port), log_dir=tmp_path, say=states.append)
    asyncio.run(serving(svc, body))
    ok = [m.ok for m in svc.missions]
    assert ok == [True, False, True], [m.reason for m in svc.missions]
    # the flight's own failsafe: the link silent, or the autopilot back from its reboot in another mode
    assert any(k in svc.missions[1].reason for k in ("heartbeat_lost", "telemetry_stale", "mode_change"))
    assert sum(s.startswith("service link_lost") for s in states) >= 2
    assert len(list(tmp_path.glob("mission-*/report.json"))) == 3


def test_commands_refused_with_reasons_on_events(tmp_path: Path) -> None:
    """A take-off while a mission runs, two take-offs in a row, a land with nothing flying: refused, and the
    reason is on the events topic; the broker gone for the whole of the next mission changes nothing."""
    port = free_port()
    got: list[tuple[str, dict[str, Any]]] = []

    async def collect(broker_port: int, stop: asyncio.Event) -> None:
        import aiomqtt

        while not stop.is_set():
            try:
                async with aiomqtt.Client("127.0.0.1", broker_port) as c:
                    await c.subscribe("pvtol/7/#")
                    async for m in c.messages:
                        got.append((str(m.topic), json.loads(bytes(m.payload))))  # type: ignore[arg-type]
            except aiomqtt.MqttError:
                await asyncio.sleep(0.2)

    async def publish(broker_port: int, body: bytes) -> None:
        import aiomqtt

        async with aiomqtt.Client("127.0.0.1", broker_port) as c:
            await c.publish("pvtol/7/cmd", body, qos=1)

    def rejected() -> list[str]:
        return [p["detail"] for t, p in got if t.endswith("/events") and p.get("kind") == "rejected"]

    with mosquitto(tmp_path) as broker, sitl_on(port):
        spec = MqttSpec(f"mqtt://127.0.0.1:{broker.port}", vehicle_id="7", queue_size=50)
        svc = Service(serve_config(port), mqtt=spec)

        async def body(svc: Service) -> None:
            stop = asyncio.Event()
            sub = asyncio.create_task(collect(broker.port, stop))
            await until(lambda: svc.state == "idle", "idle")
            await publish(broker.port, b'{"v":1,"cmd":"land"}')
            await until(lambda: len(rejected()) == 1, "the land refused")
            await publish(broker.port, b'{"v":1,"cmd":"takeoff"}')
            await publish(broker.port, b'{"v":1,"cmd":"takeoff"}')
            await until(lambda: len(rejected()) == 2, "the second take-off refused")
            await hovering(svc, 1)
            await publish(broker.port, b'{"v":1,"cmd":"takeoff"}')
            await until(lambda: len(rejected()) == 3, "the take-off in flight refused")
            await until(lambda: len(svc.missions) == 1 and svc.state == "idle", "mission 1 to end")
            await until(lambda: any(t.endswith("/status") and p.get("service") == "idle" and p.get("missions") == 1
                                    for t, p in got), "the status: idle after one mission")  # fmt: skip
            broker.stop()  # gone for the whole of mission 2
            await ready(svc, "ready for mission 2")
            assert svc.request_takeoff("the test") is None
            await until(lambda: len(svc.missions) == 2 and svc.state == "idle", "mission 2 to end")
            assert svc.telemetry is not None and svc.telemetry.pending() <= 2 * 50 + 1  # bounded, whatever was queued
            stop.set()
            sub.cancel()

        asyncio.run(serving(svc, body))
    r = rejected()
    assert "no mission is flying" in r[0]
    assert "already starting" in r[1] or "is flying" in r[1]
    assert "mission 1 is flying" in r[2]
    assert [m.ok for m in svc.missions] == [True, True]
    assert svc.telemetry is not None and svc.telemetry.counters["dropped"] > 0


def _status(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


def _wait_status(path: Path, cond: Callable[[dict[str, Any]], bool], what: str, proc: Any) -> dict[str, Any]:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        st = _status(path)
        if st and cond(st):
            return st
        assert proc.poll() is None, f"serve exited ({proc.returncode}) waiting for {what}"
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}: {_status(path)}")


def test_serve_command_line_health_and_sigterm(tmp_path: Path) -> None:
    """`pvtol-mav serve` as a user runs it: the health check follows the link; SIGTERM in flight lands first, then
    exits; SIGTERM while idle exits at once."""
    port = free_port()
    conf = tmp_path / "serve.toml"
    conf.write_text(
        f"[link]\ntime_scale = {SPEEDUP}\nvehicle_clock = true\n[mission]\nhover_s = 30.0\n"
        "[readiness]\nsettle_s = 1.0\n"
    )
    status = tmp_path / "status.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")

    def health() -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "pvtol_mav", "health", "--status-file", str(status)], cwd=ROOT,
                              capture_output=True, text=True, timeout=60)  # fmt: skip

    with mosquitto(tmp_path) as broker:
        cmd = [sys.executable, "-m", "pvtol_mav", "serve", "--connect", f"udpin://127.0.0.1:{port}", "--autopilot",
               "px4", "--config", str(conf), "--status-file", str(status), "--log", str(tmp_path / "logs"),
               "--mqtt", f"mqtt://127.0.0.1:{broker.port}", "--mqtt-id", "9"]  # fmt: skip
        serve = start_child(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            _wait_status(status, lambda s: s["service"] == "link_lost", "link_lost with no autopilot", serve)
            h = health()
            assert h.returncode == 1 and "unhealthy: autopilot link" in h.stdout
            with sitl_on(port):
                _wait_status(status, lambda s: s["service"] == "idle", "idle", serve)
                assert health().returncode == 0

                async def takeoff() -> None:
                    import aiomqtt

                    async with aiomqtt.Client("127.0.0.1", broker.port) as c:
                        await c.publish("pvtol/9/cmd", b'{"v":1,"cmd":"takeoff"}', qos=1)

                asyncio.run(takeoff())
                _wait_status(status, lambda s: s["phase"] == "hover" or (s["service"] == "idle" and s["missions"] >= 1),
                             "hovering", serve)  # fmt: skip
                assert _status(status)["phase"] == "hover", _status(status)
                serve.send_signal(signal.SIGTERM)
                out, _ = serve.communicate(timeout=120)
            assert serve.returncode == 0, out
            report = json.loads((tmp_path / "logs" / "mission-0001" / "report.json").read_text())
            assert report["landed"] and report["disarmed"]
            assert any("landing on a signal" in n for n in report["notes"])
            assert "mission 1: OK" in out or "mission 1: FAILED" in out
            # again, idle: SIGTERM exits at once; the numbering goes on from the last mission
            serve = start_child(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            _wait_status(status, lambda s: s["pid"] == serve.pid, "the second service's status", serve)
            serve.send_signal(signal.SIGTERM)
            serve.communicate(timeout=30)
            assert serve.returncode == 0
            assert _status(status)["service"] == "stopping"
        finally:
            if serve.poll() is None:
                serve.kill()
                serve.communicate()
