"""The command path is supervised and health tells the truth: an exception that escapes into the MQTT task is
logged with its traceback, counted and the task restarted (the next command is answered); the retained status,
the status file and ``pvtol-mav health`` say when MQTT is down, when the task was restarted and when the service
is gone — the last will and the dead pid, not the last thing it said."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from pvtol_mav.cli.serve_cmd import health
from pvtol_mav.procs import free_port, start_child
from pvtol_mav.telemetry.mqtt import MqttSpec
from tests.security.harness import ROOT, endpoint, listening, publish, until
from tests.telemetry.harness import Mosquitto, mosquitto

pytestmark = pytest.mark.integration


def test_an_exception_in_the_task_is_logged_counted_and_the_task_restarted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    async def scenario(port: int) -> tuple[Any, dict[str, Any]]:
        async with listening(port, "pvtol/s1/#") as lis, \
                endpoint(MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="s1")) as ep:  # fmt: skip
            t = ep.telemetry
            real = t.handle_command
            calls = {"n": 0}

            def flaky(payload: bytes, on_command: Any, *, retained: bool = False) -> None:
                calls["n"] += 1
                if calls["n"] == 1:  # a bug below the gate, as a RecursionError from a decoder was
                    raise RecursionError("injected: maximum recursion depth exceeded")
                real(payload, on_command, retained=retained)

            t.handle_command = flaky  # type: ignore[method-assign]
            await publish(port, "pvtol/s1/cmd", b'{"v":1,"cmd":"land"}')
            await until(lambda: t.counters["task_restarts"] == 1, "the task restarted")
            await until(lambda: t.connected, "connected again")
            await publish(port, "pvtol/s1/cmd", b'{"v":1,"cmd":"land"}')
            await until(lambda: bool(lis.events("command")), "the next land answered")
            await until(lambda: any(s.get("mqtt_restarts") == 1 for s in lis.on("status")), "the status says so")
            return ep, t.health()

    caplog.set_level(logging.ERROR, logger="pvtol_mav.telemetry.mqtt")
    with mosquitto(tmp_path) as broker:
        ep, h = asyncio.run(scenario(broker.port))
    assert [c.cmd for c in ep.acted] == ["land"]  # the message that met the bug is lost, the next one is not
    failed = [r for r in caplog.records if "MQTT task failed" in r.getMessage()]
    assert len(failed) == 1 and failed[0].exc_info is not None and "RecursionError" in caplog.text
    assert h["task_restarts"] == 1 and h["state"] == "up"
    assert ep.telemetry.counters["reconnects"] >= 1


def _status_file(d: Path, **fields: Any) -> Path:
    st = {"service": "idle", "link": "up", "link_reason": "", "missions": 0, "pid": os.getpid(), "t_wall": time.time(),
          "mqtt": {"state": "up", "reason": "connected", "task_restarts": 0}}  # fmt: skip
    st.update(fields)
    p = d / "status.json"
    p.write_text(json.dumps(st))
    return p


def test_health_says_what_is_dead(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    ok, line = health(_status_file(tmp_path), 5.0)
    assert ok and "MQTT up" in line
    ok, line = health(_status_file(tmp_path, mqtt={"state": "up", "task_restarts": 2}), 5.0)
    assert ok and "2 task restart(s)" in line
    cases = [
        ({"t_wall": time.time() - 60}, "has not written its status for 60 s"),
        ({"t_wall": "never"}, "no status from the service"),
        ({"pid": dead.pid}, f"the service (pid {dead.pid}) is not running"),
        ({"service": "stopping"}, "the service is stopping"),
        ({"mqtt": {"state": "down", "reason": "[Errno 111] Connection refused", "task_restarts": 1}},
         "MQTT down: [Errno 111] Connection refused (1 task restart(s))"),
        ({"mqtt": {"state": "off", "reason": "broker refused: certificate", "task_restarts": 0}}, "MQTT off"),
    ]  # fmt: skip
    for fields, says in cases:
        ok, line = health(_status_file(tmp_path, **fields), 5.0)
        assert not ok and says in line, (fields, line)
    ok, _ = health(_status_file(tmp_path, mqtt={"state": "down", "reason": "x", "task_restarts": 0}), 5.0,
                   allow_mqtt_down=True)  # fmt: skip
    assert ok


def test_the_serve_command_line_tells_the_truth_about_mqtt_and_about_being_gone(tmp_path: Path) -> None:
    """`pvtol-mav serve` with no autopilot (health --allow-link-lost): healthy with the broker up; unhealthy,
    saying MQTT is down, while the broker is away; healthy again when it is back; killed (SIGKILL), the health
    check says at once that it is not running, and the broker's last will says it is offline."""
    status = tmp_path / "status.json"

    def check() -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "pvtol_mav", "health", "--status-file", str(status),
                               "--allow-link-lost"], cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip

    def st() -> dict[str, Any]:
        try:
            return dict(json.loads(status.read_text()))
        except (OSError, ValueError):
            return {}

    def wait(cond: Any, what: str) -> None:
        deadline = time.monotonic() + 60
        while not cond(st()):
            assert serve.poll() is None, f"serve exited waiting for {what}"
            assert time.monotonic() < deadline, f"not within 60 s: {what}: {st()}"
            time.sleep(0.1)

    broker = Mosquitto(tmp_path)
    broker.start()
    cmd = [sys.executable, "-m", "pvtol_mav", "serve", "--connect", f"udpin://127.0.0.1:{free_port()}",
           "--status-file", str(status), "--mqtt", f"mqtt://127.0.0.1:{broker.port}", "--mqtt-id", "s2",
           "--quiet"]  # fmt: skip
    serve = start_child(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait(lambda s: s.get("pid") == serve.pid and (s.get("mqtt") or {}).get("state") == "up", "MQTT up")
        h = check()
        assert h.returncode == 0 and "MQTT up" in h.stdout, h.stdout
        broker.stop()
        wait(lambda s: (s.get("mqtt") or {}).get("state") == "down", "MQTT down in the status file")
        h = check()
        assert h.returncode == 1 and "unhealthy: MQTT down" in h.stdout, h.stdout
        broker.start()  # the same port
        wait(lambda s: (s.get("mqtt") or {}).get("state") == "up", "MQTT up again")

        async def last_will() -> list[dict[str, Any]]:
            async with listening(broker.port, "pvtol/s2/status") as lis:
                await until(lambda: any(p.get("online") for p in lis.on("status")), "the retained status: online")
                serve.send_signal(signal.SIGKILL)
                serve.wait(timeout=30)
                await until(lambda: lis.on("status")[-1].get("online") is False, "the last will")
                return lis.on("status")

        statuses = asyncio.run(last_will())
        h = check()  # the file is fresh (written a moment ago), the process is gone
        assert h.returncode == 1 and f"(pid {serve.pid}) is not running" in h.stdout, h.stdout
        assert statuses[-1]["online"] is False and "without a goodbye" in statuses[-1].get("reason", "")
    finally:
        if serve.poll() is None:
            serve.kill()
            serve.wait()
        broker.stop()
