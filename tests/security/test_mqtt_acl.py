"""The broker config docker ships (docker/mosquitto-auth.conf with docker/mosquitto.acl), run for real: only the
operator's login may publish commands, only the service's may publish telemetry, nobody anonymous; and behind
it the operator's key — a mission flies on the operator's signed command and on nobody else's."""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from pvtol_mav.procs import free_port
from pvtol_mav.serve.daemon import Service
from pvtol_mav.telemetry.auth import sign_command
from pvtol_mav.telemetry.mqtt import MqttSpec
from tests.security.harness import DOCKER, ROOT, endpoint, key_file, listening, publish, shipped_mosquitto, until
from tests.serve.test_serve import hovering, ready, serve_config, serving, sitl_on

pytestmark = pytest.mark.integration


def _service_spec(port: int, vid: str, key: bytes, passwords: dict[str, str]) -> MqttSpec:
    return MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id=vid, username="pvtol-service",
                    password=passwords["pvtol-service"], command_key=key, require_auth=True)  # fmt: skip


def test_mosquitto_accepts_the_shipped_config_and_enforces_the_acl(tmp_path: Path) -> None:
    _, key = key_file(tmp_path)

    async def scenario(b: Any) -> dict[str, Any]:
        out: dict[str, Any] = {}
        with pytest.raises(aiomqtt.MqttError, match=r"[Nn]ot authori[sz]ed"):  # anonymous: refused at connect
            async with aiomqtt.Client("127.0.0.1", b.port, timeout=5):
                pass
        with pytest.raises(aiomqtt.MqttError):  # a wrong password: refused
            async with aiomqtt.Client("127.0.0.1", b.port, username="operator", password="guess", timeout=5):
                pass
        async with endpoint(_service_spec(b.port, "k1", key, b.passwords)) as ep, \
                listening(b.port, "pvtol/k1/#", **b.login("operator")) as op:  # fmt: skip
            # a viewer (a valid login, not the operator's) commands, and forges telemetry and an answer
            await publish(b.port, "pvtol/k1/cmd", b'{"v":1,"cmd":"takeoff"}', **b.login("viewer"))
            await publish(b.port, "pvtol/k1/events", b'{"v":1,"kind":"command","detail":"forged"}',
                          **b.login("viewer"))  # fmt: skip
            await publish(b.port, "pvtol/k1/state", b'{"v":1,"t_s":1,"phase":"forged"}', **b.login("viewer"))
            # the service's own login cannot command (a compromised companion computer commands nobody)
            await publish(b.port, "pvtol/k1/cmd", b'{"v":1,"cmd":"abort"}', **b.login("pvtol-service"))
            # anonymous on the health-check listener: the uptime only
            await publish(b.health_port, "pvtol/k1/cmd", b'{"v":1,"cmd":"land"}')
            # the operator's login without the key (a stolen password): reaches the service, refused there
            await publish(b.port, "pvtol/k1/cmd", b'{"v":1,"cmd":"takeoff"}', **b.login("operator"))
            body, nonce = sign_command(key, "pvtol/k1/cmd", "land", ts_s=time.time())
            await publish(b.port, "pvtol/k1/cmd", body, **b.login("operator"))
            # the broker forwards in order: when the signed land is in, whatever came before it was forwarded too
            await until(lambda: any(e.get("nonce") == nonce for e in op.events()), "the operator's land answered")
            out.update(acted=[c.cmd for c in ep.acted], counters=dict(ep.telemetry.counters), events=op.events(),
                       states=op.on("state"))  # fmt: skip
        async with listening(b.health_port, "$SYS/broker/uptime") as sys_, listening(b.health_port, "pvtol/#") as any_:
            await until(lambda: bool(sys_.got), "the uptime on the health-check listener")
            out.update(uptime=len(sys_.got), leaked=len(any_.got))
        return out

    with shipped_mosquitto(tmp_path) as broker:
        out = asyncio.run(scenario(broker))
    # only two commands reached the service (the operator's login): one refused unsigned, one acted on signed
    assert out["acted"] == ["land"]
    c = out["counters"]
    assert c["commands_received"] == 2 and c["rejected_unauthenticated"] == 1 and c["commands"] == 1
    assert [e["detail"] for e in out["events"] if e.get("kind") == "command"] == ["land"]  # not "forged"
    assert not any(s.get("phase") == "forged" for s in out["states"])
    assert out["uptime"] >= 1 and out["leaked"] == 0


def test_compose_override_with_the_broker_logins_validates() -> None:
    exe = shutil.which("docker-compose") or shutil.which("docker-compose", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("docker-compose is not installed (the 'test' extra installs compose-go)")
    for profile in ("builtin", "serve"):
        p = subprocess.run([exe, "-f", str(DOCKER / "compose.yaml"), "-f", str(DOCKER / "compose.auth.yaml"),
                            "--profile", profile, "config"], capture_output=True, text=True, timeout=60)  # fmt: skip
        assert p.returncode == 0, p.stderr
        assert "mosquitto-auth.conf" in p.stdout and "PVTOL_COMMAND_KEY_FILE: /run/secrets/command_key" in p.stdout
        assert "PVTOL_MQTT_USERNAME: pvtol-service" in p.stdout and '"1880"' in p.stdout


def test_a_mission_flies_on_the_operators_signed_command_and_on_nobody_elses(tmp_path: Path) -> None:
    """`serve` behind the shipped broker, its key set: a viewer's takeoff never arrives, the operator's login
    without the key is refused; `pvtol-mav command takeoff` (key and password from files) flies the mission; in
    flight a stranger's land never arrives and the mission ends as planned."""
    path, key = key_file(tmp_path)
    port = free_port()

    def cli(b: Any, *args: str) -> subprocess.CompletedProcess[str]:
        pw = tmp_path / "operator.password"
        pw.write_text(b.passwords["operator"] + "\n")
        pw.chmod(0o600)
        return subprocess.run([sys.executable, "-m", "pvtol_mav", "command", *args, "--mqtt",
                               f"mqtt://operator@127.0.0.1:{b.port}", "--mqtt-id", "m1", "--mqtt-password-file",
                               str(pw), "--command-key-file", str(path)], cwd=ROOT, capture_output=True, text=True,
                              timeout=120, env=dict(os.environ))  # fmt: skip

    with shipped_mosquitto(tmp_path) as b, sitl_on(port):
        svc = Service(serve_config(port), mqtt=_service_spec(b.port, "m1", key, b.passwords))
        t = svc.telemetry
        assert t is not None

        async def body(svc: Service) -> None:
            await ready(svc, "idle")
            await publish(b.port, "pvtol/m1/cmd", b'{"v":1,"cmd":"takeoff"}', **b.login("viewer"))
            await publish(b.port, "pvtol/m1/cmd", b'{"v":1,"cmd":"takeoff"}', **b.login("operator"))
            await until(lambda: t.counters["rejected_unauthenticated"] == 1, "the unsigned takeoff refused")
            assert svc.state == "idle" and not svc.missions
            took = await asyncio.to_thread(cli, b, "takeoff")
            assert took.returncode == 0 and "acted on: takeoff" in took.stdout, took.stdout + took.stderr
            await hovering(svc, 1)
            await publish(b.port, "pvtol/m1/cmd", b'{"v":1,"cmd":"land"}', **b.login("viewer"))
            await until(lambda: len(svc.missions) == 1 and svc.state == "idle", "mission 1 to end", 180)

        asyncio.run(serving(svc, body))
    assert [m.ok for m in svc.missions] == [True], svc.missions[0].reason
    assert not any("landing on" in n for n in svc.reports[0].notes)  # the stranger's land never arrived
    rc = svc.reports[0].counters
    assert rc["mqtt_commands_received"] == 0 and rc["mqtt_commands"] == 0  # in flight: nothing reached it
    assert t.counters["commands_received"] == 2 and t.counters["commands"] == 1
