"""MQTT over TLS against a real mosquitto whose TLS listener requires a client certificate, with certificates
made for the test: a demo flies with ``--mqtt mqtts://`` and ``--mqtt-ca/--mqtt-cert/--mqtt-key``; a broker whose
certificate the given CA did not sign is refused in one clear line, and the flight goes on without telemetry."""

from __future__ import annotations

import asyncio
import json
import logging
import ssl
import subprocess
import sys
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from pvtol_mav.procs import start_child, stop_process
from pvtol_mav.telemetry.mqtt import MqttConfigError, MqttSpec, MqttTelemetry, broker_address
from tests.offboard.harness import LOCKSTEP_TIMEOUT_S, ROOT, TELEMETRY_TIMEOUT_S
from tests.telemetry.harness import Pki, make_pki, mosquitto

pytestmark = pytest.mark.integration
BOUND_S = 120.0  # a bound for a hang, not a measure


def _client_context(pki: Pki, with_cert: bool = True) -> ssl.SSLContext:
    ctx = ssl.create_default_context(cafile=str(pki.ca))
    if with_cert:
        ctx.load_cert_chain(str(pki.client_cert), str(pki.client_key))
    return ctx


def test_mqtts_with_client_certificates_flies_a_demo(tmp_path: Path) -> None:
    pki = make_pki(tmp_path / "pki")
    short = tmp_path / "short.toml"
    short.write_text(
        f"[mission]\nhover_s = 3.0\nstep_m = 1.0\ntrajectory_s = 8.0\n"
        f"[failsafe]\ntelemetry_timeout_s = {TELEMETRY_TIMEOUT_S}\n"
    )  # the harness's, see there
    with mosquitto(tmp_path, tls=pki) as broker:
        url = f"mqtts://127.0.0.1:{broker.port}"

        async def scenario() -> tuple[int, list[dict[str, Any]]]:
            got: list[dict[str, Any]] = []
            async with aiomqtt.Client("127.0.0.1", broker.port, tls_context=_client_context(pki), timeout=10) as c:
                await c.subscribe("pvtol/tls/#", qos=1)
                demo = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--quiet", "--config", str(short),
                                    f"--sitl-arg=--lockstep-timeout={LOCKSTEP_TIMEOUT_S}",
                                    "--log", str(tmp_path / "log"), "--mqtt", url, "--mqtt-id", "tls",
                                    "--mqtt-ca", str(pki.ca),
                                    "--mqtt-cert", str(pki.client_cert), "--mqtt-key", str(pki.client_key),
                                    "--report", str(tmp_path / "report.json")],
                                   cwd=ROOT, stdout=subprocess.DEVNULL)  # fmt: skip
                try:
                    async with asyncio.timeout(BOUND_S):
                        async for m in c.messages:
                            doc = json.loads(m.payload)  # type: ignore[arg-type]
                            got.append({"topic": str(m.topic), **doc})
                            if doc.get("kind") == "phase" and doc.get("detail") == "disarmed":
                                break
                    rc = await asyncio.to_thread(demo.wait, BOUND_S)
                finally:
                    stop_process(demo)
            return rc, got

        rc, got = asyncio.run(scenario())

        # the listener really requires a client certificate: without one the broker does not let the client in
        async def without_cert() -> None:
            async with aiomqtt.Client("127.0.0.1", broker.port, tls_context=_client_context(pki, False), timeout=3):
                pass

        with pytest.raises(aiomqtt.MqttError):
            asyncio.run(without_cert())
    assert rc == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ok"] and report["counters"]["mqtt_refused"] == 0 and report["counters"]["mqtt_published"] > 50
    states = [g for g in got if g["topic"].endswith("/state")]
    assert {"hover", "trajectory"} <= {s["phase"] for s in states}


def test_broker_signed_by_another_ca_is_refused_in_one_line(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    pki = make_pki(tmp_path / "pki")
    with mosquitto(tmp_path, tls=pki) as broker:
        url = f"mqtts://127.0.0.1:{broker.port}"
        spec = MqttSpec(url, ca_file=str(pki.other_ca), cert_file=str(pki.client_cert), key_file=str(pki.client_key))
        telemetry = MqttTelemetry(spec, broker_address(url))
        with caplog.at_level(logging.WARNING, logger="pvtol_mav.telemetry.mqtt"):
            asyncio.run(asyncio.wait_for(telemetry.run(lambda cmd: None), BOUND_S))  # returns: no retrying
    lines = [r for r in caplog.records if r.name == "pvtol_mav.telemetry.mqtt"]
    assert len(lines) == 1 and lines[0].levelno == logging.ERROR and lines[0].exc_info is None
    text = lines[0].getMessage()
    assert "\n" not in text and f"127.0.0.1:{broker.port} refused" in text
    assert f"not trusted by the CA in {pki.other_ca}" in text and "telemetry off" in text
    assert telemetry.counters["refused"] == 1


def test_unreadable_tls_files_are_named_before_the_flight(tmp_path: Path) -> None:
    pki = make_pki(tmp_path / "pki")
    with pytest.raises(MqttConfigError, match=r"cannot load the MQTT CA file .*missing\.pem.* \(--mqtt-ca\)"):
        MqttSpec("mqtts://127.0.0.1:8883", ca_file=str(tmp_path / "missing.pem"))
    with pytest.raises(MqttConfigError, match=r"cannot load the MQTT client certificate .*\(--mqtt-cert\)"):
        MqttSpec("mqtts://127.0.0.1:8883", ca_file=str(pki.ca), cert_file=str(pki.client_cert),
                 key_file=str(pki.server_key))  # fmt: skip
    with pytest.raises(MqttConfigError, match=r"needs its certificate \(--mqtt-cert\)"):
        MqttSpec("mqtts://127.0.0.1:8883", key_file=str(pki.client_key))
