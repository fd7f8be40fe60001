"""A retained message is never a command, and the service's client id cannot be taken over: a retained
``takeoff`` left on the broker, with a client connecting under the service's id to make it reconnect (and be
handed the retained message again), is refused, counted and answered once — nothing is acted on."""

from __future__ import annotations

import asyncio
import contextlib
import re
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from pvtol_mav.telemetry.mqtt import MqttSpec, MqttTelemetry, broker_address
from tests.security.harness import endpoint, listening, publish, until
from tests.telemetry.harness import mosquitto

pytestmark = pytest.mark.integration


async def _take_over(port: int, identifier: str) -> None:
    """Connect under ``identifier`` (the broker closes whoever held it), and stay a moment."""
    with contextlib.suppress(aiomqtt.MqttError):
        async with aiomqtt.Client("127.0.0.1", port, identifier=identifier, timeout=5) as c:
            await c.subscribe("pvtol/r1/cmd", qos=1)
            await asyncio.sleep(0.3)


def test_a_retained_takeoff_and_a_client_id_takeover_make_nothing_fly(tmp_path: Path) -> None:
    async def scenario(port: int) -> tuple[Any, Any, int]:
        await publish(port, "pvtol/r1/cmd", b'{"v":1,"cmd":"takeoff"}', retain=True)  # left on the broker
        async with listening(port, "pvtol/r1/events") as lis, \
                endpoint(MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="r1")) as ep:  # fmt: skip
            t = ep.telemetry
            await until(lambda: t.counters["rejected_retained"] == 1, "the retained takeoff refused")
            # the id of the old releases (fixed, guessable) takes nothing over: the service stays connected
            await _take_over(port, "pvtol-mav-r1")
            assert t.counters["reconnects"] == 0 and t.connected
            # the service's real id, if someone learnt it: the broker closes the service's connection, the service
            # reconnects and is handed the retained takeoff again: refused again, not answered again
            await _take_over(port, t.client_id)
            await until(lambda: t.counters["reconnects"] >= 1 and t.connected, "the service reconnected")
            await until(lambda: t.counters["rejected_retained"] >= 2, "the retained takeoff refused again")
            await publish(port, "pvtol/r1/cmd", b'{"v":1,"cmd":"land"}')  # live, not retained: acted on
            await until(lambda: bool(lis.events("command")), "the land answered")
            answered = len([e for e in lis.events("rejected") if e.get("reason") == "retained"])
            return ep, lis, answered

    with mosquitto(tmp_path) as broker:
        ep, lis, answered = asyncio.run(scenario(broker.port))
    assert [c.cmd for c in ep.acted] == ["land"]  # the takeoff never reached the handler
    assert answered == 1  # answered once, however often the broker hands it over
    assert "mosquitto_pub -r -n" in lis.events("rejected")[0]["detail"]  # and how to clear it
    c = ep.telemetry.counters
    assert c["rejected_retained"] >= 2 and c["rejected"] == c["rejected_retained"] and c["commands"] == 1


def test_the_client_id_is_random_per_process_and_the_session_clean(tmp_path: Path) -> None:
    """Two services of the same vehicle id get different client ids; a command sent while the service was away
    is not kept for it by the broker (clean session), even for a client that reuses its id."""
    url = "mqtt://127.0.0.1:1"
    a, b = (MqttTelemetry(MqttSpec(url, vehicle_id="r2"), broker_address(url)) for _ in range(2))
    assert a.client_id != b.client_id and re.fullmatch(r"pvtol-mav-r2-[0-9a-f]{8}", a.client_id)

    async def scenario(port: int) -> list[str]:
        spec = MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="r2")
        async with endpoint(spec) as first:
            ident = first.telemetry.client_id
        await publish(port, "pvtol/r2/cmd", b'{"v":1,"cmd":"takeoff"}')  # nobody there: must not be kept
        second = MqttTelemetry(spec, broker_address(spec.url))
        second.client_id = ident
        acted: list[str] = []
        task = asyncio.create_task(second.run(lambda c: acted.append(c.cmd) or None))  # type: ignore[func-returns-value]
        try:
            async with listening(port, "pvtol/r2/events") as lis:
                await until(lambda: second.connected, "the second session")
                await publish(port, "pvtol/r2/cmd", b'{"v":1,"cmd":"land"}')
                await until(lambda: bool(lis.events("command")), "the land answered")
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        return acted

    with mosquitto(tmp_path) as broker:
        assert asyncio.run(scenario(broker.port)) == ["land"]
