"""No input stops the command path: every payload of at most the size limit is answered — acted on or refused
with its reason and class — and a valid ``land`` after the worst of them is still acted on and answered, over a
real broker and in a real flight."""

from __future__ import annotations

import asyncio
import contextlib
import json
import random
from pathlib import Path
from typing import Any

import pytest

from pvtol_mav.runner import fly
from pvtol_mav.telemetry.mqtt import MqttSpec
from pvtol_mav.telemetry.schema import MAX_COMMAND_BYTES, Command, CommandError, parse_command
from tests.offboard.harness import MOCAP, config, sitl_for
from tests.security.harness import endpoint, listening, publish, until
from tests.telemetry.harness import mosquitto

pytestmark = pytest.mark.integration

DIGITS_400 = "1" * 400
# (payload, the class of its refusal): each at most 1 KB but the last, each of them a crash or a misreading before
POISON: list[tuple[bytes, str]] = [
    (b"[" * 1024, "malformed"),  # RecursionError in the decoder
    (b"{" * 1024, "malformed"),
    (b'{"v":1,"cmd":"target","lateral_m":' + DIGITS_400.encode() + b"}", "malformed"),  # OverflowError
    (b'{"v":1,"cmd":"target","altitude_m":' + DIGITS_400.encode() + b".5}", "malformed"),
    (b'{"v":1,"cmd":"target","lateral_m":1e400}', "malformed"),  # inf
    (b'{"v":1,"cmd":"target","lateral_m":NaN}', "malformed"),
    (b'{"v":1,"cmd":"target","lateral_m":-Infinity}', "malformed"),
    (b'{"v":1,"cmd":"land","x":[[[[[[[[1]]]]]]]]}', "malformed"),  # deep nesting inside a command
    (b'{"v":1,"cmd":"land\xff\xfe"}', "malformed"),  # invalid UTF-8
    (b"\xc0\x80", "malformed"),
    (b'{"v":1,"cmd":"land","cmd":"takeoff"}', "malformed"),  # which one? neither
    (b'{"v":1,"cmd":"land"}\x00', "malformed"),
    (b"", "malformed"),
    (b"null", "malformed"),
    (b'"takeoff"', "malformed"),
    (b'{"v":true,"cmd":"land"}', "invalid"),  # True == 1 in Python: not a version
    (b'{"v":1.0,"cmd":"land"}', "invalid"),
    (b'{"v":"1","cmd":"land"}', "invalid"),
    (b'{"v":1,"cmd":"\\ud800"}', "invalid"),  # a lone surrogate
    (b'{"v":1,"cmd":{"cmd":"takeoff"}}', "invalid"),
    (b'{"v":1,"cmd":"target","lateral_m":true}', "invalid"),
    (b'{"v":1,"cmd":"target","lateral_m":"1"}', "invalid"),
    (b"x" * (MAX_COMMAND_BYTES + 1), "malformed"),
]


@pytest.mark.parametrize(("payload", "kind"), POISON, ids=[f"poison{i}" for i in range(len(POISON))])
def test_poison_is_refused_with_its_class(payload: bytes, kind: str) -> None:
    with pytest.raises(CommandError) as info:
        parse_command(payload, 10.0, 10.0)
    assert info.value.kind == kind, str(info.value)
    assert 0 < len(str(info.value)) <= 200  # a reason, short enough for an event


def test_any_bytes_get_a_command_or_a_reason() -> None:
    """5000 random payloads (bytes, and mutations of valid commands): each a Command or a CommandError, never
    another exception."""
    rng = random.Random(18)
    seeds = [b'{"v":1,"cmd":"target","lateral_m":1.5,"altitude_m":2}', b'{"v":1,"cmd":"land"}']
    alphabet = b'{}[]",:0123456789.eE+-truefalsnNaIiy\\u\xff '
    for i in range(5000):
        if i % 2:
            body = bytearray(rng.choice(seeds))
            for _ in range(rng.randint(1, 8)):
                body.insert(rng.randrange(len(body) + 1), rng.choice(alphabet))
        else:
            body = bytearray(rng.choice(alphabet) for _ in range(rng.randint(0, 300)))
        with contextlib.suppress(CommandError):
            assert isinstance(parse_command(bytes(body), 10.0, 10.0), Command)


def test_every_poison_answered_then_a_land_acted_on(tmp_path: Path) -> None:
    """Over a real mosquitto: each poison payload gets one ``rejected`` answer with its class, the counters say
    so, and the ``land`` sent after them all is acted on and answered — the path did not stop."""
    small = [(p, k) for p, k in POISON if len(p) <= MAX_COMMAND_BYTES]

    async def scenario(port: int) -> tuple[Any, Any]:
        async with endpoint(MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="p1")) as ep, \
                listening(port, "pvtol/p1/events") as lis:  # fmt: skip
            await publish(port, "pvtol/p1/cmd", *(p for p, _ in small), b'{"v":1,"cmd":"land"}')
            await until(lambda: bool(lis.events("command")), "the land answered")
            assert not ep.task.done()  # the command task still runs
            return ep, lis

    with mosquitto(tmp_path) as broker:
        ep, lis = asyncio.run(scenario(broker.port))
    rejected = lis.events("rejected")
    assert [e["reason"] for e in rejected] == [k for _, k in small]
    assert lis.events("command")[0]["detail"] == "land"
    assert [c.cmd for c in ep.acted] == ["land"]
    c = ep.telemetry.counters
    assert c["commands_received"] == len(small) + 1 and c["commands"] == 1 and c["rejected"] == len(small)
    assert c["rejected_malformed"] == sum(k == "malformed" for _, k in small)
    assert c["rejected_invalid"] == sum(k == "invalid" for _, k in small)
    assert c["task_restarts"] == 0 and c["errors"] == 0


def test_poison_in_flight_changes_nothing_and_land_still_lands() -> None:
    """In a flight (built-in SITL, PX4 flavour): the poison during hover is refused and counted in the report, the
    flight goes on without a failsafe at its full setpoint rate, and a ``land`` after it lands the vehicle."""

    async def scenario() -> tuple[Any, Any]:
        from pvtol_mav.telemetry.mqtt import EmbeddedBroker

        async with EmbeddedBroker() as broker:
            url = f"mqtt://127.0.0.1:{broker.port}"
            async with listening(broker.port, "pvtol/p2/#") as lis:
                with sitl_for("px4", *MOCAP, "--speedup", "2", "--param", "COM_OF_LOSS_T=3") as link_url:
                    cfg = config(link_url, "px4", link={"time_scale": 2.0},
                                 mission={"hover_s": 30.0, "trajectory": "none"})  # fmt: skip
                    flight = asyncio.create_task(fly(cfg, mqtt=MqttSpec(url, vehicle_id="p2")))
                    await until(lambda: any(e["detail"] == "hover" for e in lis.events("phase")) or flight.done(),
                                "hover", 120)  # fmt: skip
                    assert not flight.done(), flight.result().reason
                    await publish(broker.port, "pvtol/p2/cmd", *(p for p, _ in POISON[:12]))
                    await until(lambda: len(lis.events("rejected")) == 12 or flight.done(), "12 refusals")
                    await publish(broker.port, "pvtol/p2/cmd", json.dumps({"v": 1, "cmd": "land"}).encode())
                    report = await asyncio.wait_for(flight, 120)
            return report, lis

    report, lis = asyncio.run(scenario())
    assert report.landed and report.disarmed, report.reason
    assert any("landing on an MQTT command" in n for n in report.notes), report.notes
    assert report.counters["mqtt_rejected"] == 12 and report.counters["mqtt_commands"] == 1
    assert report.counters["mqtt_rejected_malformed"] == 12 and report.counters["mqtt_task_restarts"] == 0
    # the flight did not notice: no failsafe, and every state frame of the vehicle got its setpoint
    assert report.ok and not report.failsafes, report.reason
    assert report.setpoint_rate_hz == pytest.approx(50.0, rel=0.05)
    assert any(e["detail"] == "land" for e in lis.events("command"))
