"""MQTT telemetry: publish throughput against mosquitto and amqtt, and the control loop's setpoint jitter with
MQTT telemetry on and off, in one run.

    python -m benchmarks.mqtt_telemetry

Throughput: 5,000 state messages queued at once, timed until the sender task has published them all (QoS 0).
Jitter: real-time flights of the built-in SITL at 50 Hz (pymavlink), see ``benchmarks.service_latency``.
"""

from __future__ import annotations

import asyncio
import contextlib
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from benchmarks import service_latency
from benchmarks.common import machine, markdown_table
from pvtol_mav.offboard.controller import Tick
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.setpoint import Setpoint
from pvtol_mav.procs import free_port, start_child
from pvtol_mav.telemetry.mqtt import EmbeddedBroker, MqttSpec, MqttTelemetry, broker_address

N = 5000


def _tick(i: int) -> Tick:
    st = PlaneState(i * 0.1, 0.01, 0.0, 1.0, 0.0, 0.001, 0.0, 0.0, 0.0, 0.0, 0.0)
    return Tick(
        i * 0.1, st, (0.0,) * 6, 1.0, 0.0, 0.0, 1.0, Setpoint((1.0, 0.0, 0.0, 0.0), 0.55, 0.0, 0.0, 0.0, 0.0, 0.55)
    )


async def _throughput(url: str) -> float:
    t = MqttTelemetry(MqttSpec(url, queue_size=N + 100, state_rate_hz=100.0), broker_address(url))
    task = asyncio.get_running_loop().create_task(t.run(lambda cmd: "no"))
    while not t.connected:
        await asyncio.sleep(0.01)
    await asyncio.sleep(0.2)
    base = t.counters["published"]
    t0 = time.perf_counter()
    for i in range(N):
        t.tick(_tick(i), "hover")
    while t.counters["published"] - base < N:
        await asyncio.sleep(0.001)
    dt = time.perf_counter() - t0
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    return N / dt


@contextlib.contextmanager
def _mosquitto() -> Iterator[str | None]:
    exe = shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)
    if exe is None:
        yield None
        return
    port = free_port(socket.SOCK_STREAM)
    with tempfile.TemporaryDirectory() as d:
        conf = Path(d) / "m.conf"
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n")
        proc = start_child([exe, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(0.5)
        try:
            yield f"mqtt://127.0.0.1:{port}"
        finally:
            proc.kill()
            proc.wait()


async def _amqtt_throughput() -> float:
    async with EmbeddedBroker() as b:
        return await _throughput(f"mqtt://127.0.0.1:{b.port}")


def run() -> dict[str, Any]:
    res: dict[str, Any] = {"machine": machine()}
    with _mosquitto() as url:
        if url is not None:
            res["throughput_mosquitto_msg_s"] = asyncio.run(_throughput(url))
            res["jitter_mqtt_on"] = service_latency.measure(50.0, "pymavlink", url)
        res["throughput_amqtt_msg_s"] = asyncio.run(_amqtt_throughput())
    res["jitter_mqtt_off"] = service_latency.measure(50.0, "pymavlink")
    return res


def table(res: dict[str, Any]) -> str:
    rows = []
    for key, name in (("throughput_mosquitto_msg_s", "mosquitto"), ("throughput_amqtt_msg_s", "amqtt")):
        if key in res:
            rows.append([f"publish throughput, {name}", f"{res[key]:.0f} msg/s", ""])
    for key, name in (("jitter_mqtt_off", "MQTT off"), ("jitter_mqtt_on", "MQTT on (mosquitto)")):
        if key in res:
            r = res[key]
            rows.append([f"50 Hz setpoint jitter, {name}", f"p99 {r['jitter_p99_ms']:.3f} ms",
                         f"latency p99 {r['latency_p99_ms']:.3f} ms"])  # fmt: skip
    return markdown_table(["measurement", "value", ""], rows)


def main() -> None:
    res = run()
    print(table(res))
    print(f"\n{res['machine']}")


if __name__ == "__main__":
    main()
