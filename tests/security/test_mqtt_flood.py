"""A flood of commands in flight: rate-limited (10/s, burst 20), the excess refused and counted and answered
once per burst; every command acted on answered; state still flowing; the report keeps counts, not a note per
command; and a ``land`` in the middle of the flood is obeyed."""

from __future__ import annotations

import asyncio
import itertools
import json
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from pvtol_mav.runner import fly
from pvtol_mav.telemetry.commands import CommandGate
from pvtol_mav.telemetry.mqtt import MqttSpec
from tests.offboard.harness import MOCAP, config, sitl_for
from tests.security.harness import listening, until
from tests.telemetry.harness import mosquitto

pytestmark = pytest.mark.integration
FLOOD = 1000  # commands before the land, and as many after it


def test_token_bucket_limits_and_answers_once_per_burst() -> None:
    """The gate alone, on a fake clock: 100 targets at once → 20 taken (the burst), 80 refused as rate-limited
    with one answer; 1 s later 10 more are taken; after a quiet second a new burst is answered again. A land is
    never rate-limited."""
    clock = {"t": 0.0}
    answers: list[tuple[str, dict[str, Any]]] = []
    acted: list[str] = []
    g = CommandGate(lambda kind, detail, **extra: answers.append((kind, extra)), {}, fence=(10.0, 10.0),
                    mono=lambda: clock["t"])  # fmt: skip

    def send(n: int, cmd: bytes = b'{"v":1,"cmd":"target","lateral_m":0.5}') -> None:
        for _ in range(n):
            g.handle(cmd, lambda c: acted.append(c.cmd) or None)  # type: ignore[func-returns-value]

    send(100)
    assert len(acted) == 20 and g.counters["rejected_rate_limited"] == 80
    assert [k for k, _ in answers].count("rate_limited") == 1
    send(1, b'{"v":1,"cmd":"land"}')  # the bucket is empty: the land still goes through
    assert acted[-1] == "land"
    clock["t"] += 0.5  # still the same burst: 5 tokens back, then refusals without an answer
    send(20)
    assert len(acted) == 26 and [k for k, _ in answers].count("rate_limited") == 1
    clock["t"] += 2.0  # quiet, then a new burst: answered again, and the answer says what went unanswered
    send(40)
    limited = [e for k, e in answers if k == "rate_limited"]
    assert len(limited) == 2 and limited[1].get("unanswered", 0) == 0
    assert g.counters["commands"] == len(acted)
    assert g.counters["unanswered"] == g.counters["rejected_rate_limited"] - 2  # all but the two answered


async def _flood(port: int, n: int, rate_hz: float = 1000.0) -> None:
    async with aiomqtt.Client("127.0.0.1", port, identifier="flooder", timeout=10) as c:
        for i in range(n):
            lat = 0.2 if i % 2 else 0.3
            await c.publish("pvtol/f1/cmd", json.dumps({"v": 1, "cmd": "target", "lateral_m": lat}), qos=0)
            if i % 50 == 49:
                await asyncio.sleep(50 / rate_hz)


def test_a_flood_in_flight_is_limited_counted_and_the_land_in_it_obeyed(tmp_path: Path) -> None:
    async def scenario(port: int) -> tuple[Any, Any]:
        async with listening(port, "pvtol/f1/+") as lis:
            # PX4's offboard loss at 3 s of vehicle time (1 s by default, half a wall second at 2x, which a busy
            # machine's stall can take): the flood is under test here, not that failsafe
            with sitl_for("px4", *MOCAP, "--speedup", "2", "--param", "COM_OF_LOSS_T=3") as link_url:
                cfg = config(link_url, "px4", link={"time_scale": 2.0}, mission={"hover_s": 40.0, "trajectory": "none"})
                flight = asyncio.create_task(fly(cfg, mqtt=MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="f1")))
                await until(lambda: any(e["detail"] == "hover" for e in lis.events("phase")) or flight.done(),
                            "hover", 120)  # fmt: skip
                assert not flight.done(), flight.result().reason
                await _flood(port, FLOOD)
                async with aiomqtt.Client("127.0.0.1", port, identifier="operator", timeout=10) as op:
                    await op.publish("pvtol/f1/cmd", b'{"v":1,"cmd":"land"}', qos=1)
                await _flood(port, FLOOD)
                report = await asyncio.wait_for(flight, 120)
                await until(lambda: any(e.get("detail") == "disarmed" for e in lis.events("phase")),
                            f"the last event (the flight: {report.reason or 'ok'})")  # fmt: skip
            return report, lis

    with mosquitto(tmp_path) as broker:
        report, lis = asyncio.run(scenario(broker.port))
    c = {k[5:]: v for k, v in report.counters.items() if k.startswith("mqtt_")}
    # the land in the middle of the flood was obeyed, and the flight ended well
    assert report.ok and report.landed and report.disarmed, report.reason
    assert any("landing on an MQTT command" in n for n in report.notes), report.notes
    assert any(e["detail"] == "land" for e in lis.events("command"))
    # every command has an outcome; the excess is counted as rate-limited
    # (the first flood and the land all reach the flight; of the second, what came before the landing ended it: on a
    # busy machine the flight can be down and done while the broker still delivers the tail)
    assert FLOOD + 1 <= c["commands_received"] <= 2 * FLOOD + 1
    assert c["commands"] + c["rejected"] == c["commands_received"]
    assert c["rejected_rate_limited"] >= FLOOD  # 10/s with a burst of 20: most of 2000 in a few seconds
    assert c["errors"] == 0 and c["task_restarts"] == 0
    # answered once per burst, not once per message; every command acted on answered, none dropped
    limited = lis.events("rate_limited")
    assert 1 <= len(limited) <= 6, len(limited)
    assert len(lis.events("command")) == c["commands"]
    assert c["dropped_events"] == 0 and c["dropped_state"] == 0
    # state kept flowing through the flood: no gap of vehicle time in what a subscriber got
    ts = [p["t_s"] for p in lis.on("state") if p.get("phase") in ("hover", "target", "land")]
    assert ts and max(b - a for a, b in itertools.pairwise(ts)) <= 0.25
    # the report counts (above); it does not note every command
    assert 1 <= sum("new target" in n for n in report.notes) <= 10 and len(report.notes) < 40, report.notes
