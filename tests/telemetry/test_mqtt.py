"""MQTT telemetry and commands against real brokers (mosquitto, amqtt): state at its rate, retained status and
the last will, commands validated, and a broker that dies mid-flight changing nothing in the flight."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from pvtol_mav.procs import start_child, stop_process
from pvtol_mav.runner import fly
from pvtol_mav.telemetry.mqtt import EmbeddedBroker, MqttSpec
from pvtol_mav.telemetry.schema import CommandError, parse_command
from tests.offboard.harness import MOCAP, ROOT, config, sitl_for
from tests.telemetry.harness import Mosquitto, mosquitto

pytestmark = pytest.mark.integration
LOCKSTEP = ("--lockstep", "--speedup", "0")


async def _collect(port: int, topic: str, out: list[tuple[float, str, dict[str, Any], bool]], stop: asyncio.Event,
                   on_connect: asyncio.Event | None = None) -> None:  # fmt: skip
    """Subscribe (reconnecting) and keep (wall time, topic, payload, retained) until ``stop``."""
    while not stop.is_set():
        try:
            async with aiomqtt.Client("127.0.0.1", port, timeout=2) as c:
                await c.subscribe(topic, qos=1)
                if on_connect is not None:
                    on_connect.set()
                async for m in c.messages:
                    try:
                        doc = json.loads(m.payload)  # type: ignore[arg-type]
                    except ValueError:
                        doc = {"raw": True}  # e.g. the bad commands a test sends on .../cmd
                    out.append((time.monotonic(), str(m.topic), doc if isinstance(doc, dict) else {}, bool(m.retain)))
                    if stop.is_set():
                        return
        except aiomqtt.MqttError:
            await asyncio.sleep(0.1)


async def _until(cond: Any, what: str, bound_s: float = 30.0) -> None:
    """Wait for ``cond()``; ``bound_s`` bounds a hang, it is not a measure."""
    try:
        async with asyncio.timeout(bound_s):
            while not cond():
                await asyncio.sleep(0.02)
    except TimeoutError:
        raise AssertionError(f"not within {bound_s}s: {what}") from None


def test_state_rate_retained_status_and_events(tmp_path: Path) -> None:
    async def scenario(broker: Mosquitto) -> tuple[list[Any], Any, list[Any]]:
        got: list[Any] = []
        stop, ready = asyncio.Event(), asyncio.Event()
        sub = asyncio.create_task(_collect(broker.port, "pvtol/7/#", got, stop, ready))
        await ready.wait()
        with sitl_for("px4", *MOCAP, *LOCKSTEP) as url:
            report = await fly(config(url, "px4"), mqtt=MqttSpec(f"mqtt://127.0.0.1:{broker.port}", vehicle_id="7"))
        await _until(lambda: any(p.get("detail") == "disarmed" for _, _, p, _ in got), "the last event delivered")
        stop.set()
        sub.cancel()
        late: list[Any] = []  # a subscriber that comes later gets the retained status
        stop2 = asyncio.Event()
        sub2 = asyncio.create_task(_collect(broker.port, "pvtol/7/status", late, stop2))
        await _until(lambda: bool(late), "the retained status delivered")
        sub2.cancel()
        return got, report, late

    with mosquitto(tmp_path) as broker:
        got, report, late = asyncio.run(scenario(broker))
    assert report.ok, report.reason
    states = [p for _, t, p, _ in got if t.endswith("/state")]
    assert states and all(p["v"] == 1 and "position_m" in p and "setpoint" in p for p in states)
    flying = [p["t_s"] for p in states if p["phase"] in ("hover", "trajectory")]
    rate = (len(flying) - 1) / (flying[-1] - flying[0])
    assert rate == pytest.approx(10.0, rel=0.2)
    events = [p for _, t, p, _ in got if t.endswith("/events")]
    phases = [e["detail"] for e in events if e["kind"] == "phase"]
    assert phases[-4:] == ["trajectory", "land", "touchdown", "disarmed"]
    assert late and late[0][3] and late[0][2]["phase"] == "disarmed"  # retained


WAITING = "waiting for take-off"


def test_last_will_marks_the_service_offline(tmp_path: Path) -> None:
    async def scenario(broker: Mosquitto) -> list[Any]:
        got: list[Any] = []
        stop, ready = asyncio.Event(), asyncio.Event()
        sub = asyncio.create_task(_collect(broker.port, "pvtol/9/status", got, stop, ready))
        await ready.wait()
        # the mission waits for a take-off command that never comes: the service stays connected, streaming, for
        # as long as the test takes to see it (lockstep: the vehicle waits for it on a busy machine)
        cfg = tmp_path / "wait.toml"
        cfg.write_text("[mission]\nautostart = false\n")
        svc = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--config", str(cfg), "--quiet", "--mqtt",
                           f"mqtt://127.0.0.1:{broker.port}", "--mqtt-id", "9", "--log", str(tmp_path / "log")],
                          cwd=ROOT, stdout=subprocess.DEVNULL)  # fmt: skip
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not any(p.get("phase") == WAITING for _, _, p, _ in got):
                await asyncio.sleep(0.1)
            svc.send_signal(signal.SIGKILL)
            svc.wait(timeout=5)
            deadline = time.monotonic() + 30  # the broker notices with the keepalive (5 s x 1.5)
            while time.monotonic() < deadline and not any(p.get("online") is False for _, _, p, _ in got):
                await asyncio.sleep(0.1)
        finally:
            if svc.poll() is None:
                svc.kill()
            stop.set()
            sub.cancel()
        return got

    with mosquitto(tmp_path) as broker:
        got = asyncio.run(scenario(broker))
    assert any(p.get("phase") == WAITING and p["online"] for _, _, p, _ in got)
    assert got[-1][2]["online"] is False


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"{not json", "not UTF-8 JSON"),
        (b"x" * 2000, "too large"),
        (b'{"v": 1, "cmd": "fly-away"}', "cmd must be one of"),
        (b'{"v": 2, "cmd": "land"}', "schema version"),
        (b'{"v": 1, "cmd": "target", "lateral_m": 50}', "outside the geofence"),
        (b'{"v": 1, "cmd": "target", "altitude_m": 0.0}', "outside the geofence"),
        (b'{"v": 1, "cmd": "target", "lateral_m": NaN}', "finite number"),
        (b'{"v": 1, "cmd": "land", "lateral_m": 1}', "takes no lateral_m"),
    ],
)
def test_bad_commands_are_refused_with_a_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(CommandError, match=reason):
        parse_command(payload, 10.0, 10.0)


def test_commands_over_amqtt_land_and_refuse() -> None:
    """Against an in-process amqtt broker: bad and unsigned commands answered on events, never acted on;
    a valid target moves the vehicle; a valid land lands it."""

    async def scenario() -> tuple[Any, list[Any], Any]:
        async with EmbeddedBroker() as broker:
            got: list[Any] = []
            stop, ready = asyncio.Event(), asyncio.Event()
            sub = asyncio.create_task(_collect(broker.port, "pvtol/3/#", got, stop, ready))
            await ready.wait()
            url = f"mqtt://127.0.0.1:{broker.port}"
            # speed-up 2 and PX4's offboard loss at 3 s of vehicle time (1.5 s of wall time; 1 s by default, half a
            # wall second, which a loaded machine's stall can take): the telemetry is under test, not that failsafe
            with sitl_for("px4", *MOCAP, "--speedup", "2", "--param", "COM_OF_LOSS_T=3") as link_url:
                cfg = config(link_url, "px4", link={"time_scale": 2.0}, mission={"hover_s": 30.0, "trajectory": "none"})
                flight = asyncio.create_task(fly(cfg, mqtt=MqttSpec(url, vehicle_id="3")))
                await _until(lambda: any(p.get("detail") == "hover" for _, _, p, _ in got) or flight.done(), "hover")
                assert not flight.done(), flight.result().reason
                async with aiomqtt.Client("127.0.0.1", broker.port) as c:
                    for bad in (b"{oops", b'{"v":1,"cmd":"target","lateral_m":99}', b"y" * 5000):
                        await c.publish("pvtol/3/cmd", bad, qos=1)
                    await c.publish("pvtol/3/cmd", b'{"v":1,"cmd":"target","lateral_m":1.0}', qos=1)
                    await _until(lambda: flight.done() or any(abs(p["position_m"]["lateral"] - 1.0) < 0.02
                                             for _, t, p, _ in got if t.endswith("/state")),
                                 "the vehicle at its new target")  # fmt: skip
                    assert not flight.done(), flight.result().reason
                    await c.publish("pvtol/3/cmd", b'{"v":1,"cmd":"land"}', qos=1)
                report = await asyncio.wait_for(flight, 120)
            stop.set()
            sub.cancel()
            # require_auth (with the operator's key): an unsigned command refused
            from pvtol_mav.telemetry.mqtt import MqttTelemetry, broker_address

            t = MqttTelemetry(MqttSpec(url, require_auth=True, command_key=bytes(32)), broker_address(url))
            t.handle_command(b'{"v":1,"cmd":"land"}', lambda cmd: None)
            return report, got, t

    report, got, auth = asyncio.run(scenario())
    assert report.landed and report.disarmed
    assert any("MQTT command" in n for n in report.notes) and any("new target lateral 1.00" in n for n in report.notes)
    rejected = [p["detail"] for _, t, p, _ in got if t.endswith("/events") and p["kind"] == "rejected"]
    assert len(rejected) == 3 and any("geofence" in r for r in rejected) and any("too large" in r for r in rejected)
    lats = [p["position_m"]["lateral"] for _, t, p, _ in got if t.endswith("/state")]
    assert max(lats) == pytest.approx(1.0, abs=0.05)
    assert auth.counters["rejected"] == 1 and auth.counters["commands"] == 0


def test_broker_killed_mid_flight_changes_nothing(tmp_path: Path) -> None:
    async def scenario(broker: Mosquitto) -> tuple[Any, list[Any], float]:
        got: list[Any] = []
        stop = asyncio.Event()
        sub = asyncio.create_task(_collect(broker.port, "pvtol/5/state", got, stop))
        t_restart = 0.0
        with sitl_for("px4", *MOCAP, "--speedup", "3", "--param", "COM_OF_LOSS_T=3") as url:
            cfg = config(url, "px4", link={"time_scale": 3.0})
            flight = asyncio.create_task(fly(cfg, mqtt=MqttSpec(f"mqtt://127.0.0.1:{broker.port}", vehicle_id="5",
                                                                queue_size=20)))  # fmt: skip
            await _until(lambda: any(p["phase"] == "hover" for _, _, p, _ in got) or flight.done(), "hover")
            assert not flight.done(), flight.result().reason
            # in threads: the broker's stop and start wait for its process, which must not stall the flight's loop
            await asyncio.to_thread(broker.stop)
            await asyncio.sleep(1.5)
            await asyncio.to_thread(broker.start)
            t_restart = time.monotonic()
            report = await asyncio.wait_for(flight, 120)
        stop.set()
        sub.cancel()
        return report, got, t_restart

    broker = Mosquitto(tmp_path)
    broker.start()
    try:
        report, got, t_restart = asyncio.run(scenario(broker))
    finally:
        broker.stop()
    assert report.ok, report.reason
    # Nothing in the control path awaits the broker: every state frame of the vehicle got its setpoint (the rate
    # is counted in vehicle time) and the flight is as good as a quiet one. What the broker's loss costs on the
    # wall clock (setpoint jitter with MQTT on and off) is measured by ``python -m benchmarks.mqtt_telemetry``.
    assert report.hover_rms_lateral_m <= 0.02 and report.hover_rms_altitude_m <= 0.02
    assert report.setpoint_rate_hz == pytest.approx(50.0, rel=0.05)
    assert report.counters["mqtt_reconnects"] >= 1 and report.counters["mqtt_dropped"] > 0
    assert any(t > t_restart for t, _, _, _ in got)  # telemetry resumed


def test_monitor_shows_vehicles(tmp_path: Path) -> None:
    """What the broker holds is shown: retained before the monitor starts, so that no start-up time can race it."""

    async def publish(port: int) -> None:
        async with aiomqtt.Client("127.0.0.1", port) as c:
            status = {"v": 1, "online": True, "armed": True, "mode": "OFFBOARD", "phase": "hover"}
            await c.publish("pvtol/alpha/status", json.dumps(status), qos=1, retain=True)
            state = {"v": 1, "t_s": 12.5, "phase": "hover", "position_m": {"lateral": 0.012, "up": 1.0},
                     "attitude_rad": {"roll": 0.01}}  # fmt: skip
            await c.publish("pvtol/alpha/state", json.dumps(state), qos=1, retain=True)
            await c.publish("pvtol/alpha/events", json.dumps({"v": 1, "kind": "phase", "detail": "hover"}), qos=1,
                            retain=True)  # fmt: skip

    with mosquitto(tmp_path) as broker:
        asyncio.run(publish(broker.port))
        mon = start_child([sys.executable, "-m", "pvtol_mav", "monitor", "--mqtt", f"mqtt://127.0.0.1:{broker.port}",
                           "--duration", "3"], cwd=ROOT, stdout=subprocess.PIPE, text=True)  # fmt: skip
        try:
            out, _ = mon.communicate(timeout=60)
        finally:
            stop_process(mon)
    last = out.strip().split("vehicle")[-1]
    assert "alpha" in last and "OFFBOARD" in last and "hover" in last and "12.50" in last
