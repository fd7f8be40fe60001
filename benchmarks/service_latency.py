"""Telemetry-arrival-to-setpoint latency and setpoint period jitter of the offboard service, flying the built-in
SITL in real time (its own process) at 50 Hz and 250 Hz, pymavlink backend.

    python -m benchmarks.service_latency

Latency: from the moment a decoded LOCAL_POSITION_NED reaches the link's first subscriber to the moment that sample's
SET_ATTITUDE_TARGET has been handed to the link (validation, laws, setpoint, encode; pymavlink: written to the
socket; MAVSDK: queued to its sender). Jitter: the
deviation of the wall-clock intervals between consecutive setpoints from their median, p99 of its magnitude. Both
over the take-off and hover of one flight, medians and p99 in one run.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import statistics
import time
from pathlib import Path
from typing import Any

from benchmarks.common import machine, markdown_table
from pvtol_mav.config import load_config
from pvtol_mav.link.connection import MavlinkConnection
from pvtol_mav.link.urls import parse_url
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.states import Streaming
from pvtol_mav.procs import free_port, start_sitl, stop_process

ROOT = Path(__file__).resolve().parents[1]


def _p(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


async def _fly(port: int, rate_hz: float, backend: str, mqtt_url: str | None = None) -> dict[str, Any]:
    cfg = load_config(None, {
        "link": {"connect": f"udpin://127.0.0.1:{port}", "autopilot": "px4", "backend": backend},
        "control": {"period_s": 1.0 / rate_hz},
        "mission": {"hover_s": 6.0, "trajectory": "none", "takeoff_ramp_s": 3.0, "land_ramp_s": 3.0},
    })  # fmt: skip
    link: Any
    if backend == "mavsdk":
        from pvtol_mav.link.mavsdk_backend import MavsdkConnection

        link = MavsdkConnection(parse_url(cfg.link.connect))
    else:
        link = MavlinkConnection(parse_url(cfg.link.connect))
    await link.open()
    telemetry = None
    if mqtt_url is not None:
        from pvtol_mav.telemetry.mqtt import MqttSpec, MqttTelemetry, broker_address

        telemetry = MqttTelemetry(MqttSpec(mqtt_url), broker_address(mqtt_url))
        mqtt_task = asyncio.get_running_loop().create_task(telemetry.run(lambda cmd: "benchmark: no commands"))
    woke: list[float] = [0.0]
    latencies: list[float] = []
    sent: list[float] = []

    # through the link's public seams only: the first subscriber sees each sample as the dispatcher hands it out
    # (before the flight's own handler), and the link's send is wrapped to see each setpoint handed to it
    def on_message(msg: Any) -> None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            woke[0] = time.perf_counter()

    link.subscribe(on_message)
    flight = Flight(link, cfg.flight, observer=telemetry)
    send = link.send

    def timed_send(msg: Any) -> None:
        send(msg)
        if msg.get_type() == "SET_ATTITUDE_TARGET" and flight.streaming is Streaming.LAW:
            now = time.perf_counter()
            latencies.append(now - woke[0])
            sent.append(now)

    link.send = timed_send
    report = await flight.run()
    link.close()
    if telemetry is not None:
        mqtt_task.cancel()
        await asyncio.gather(mqtt_task, return_exceptions=True)
    intervals = [b - a for a, b in itertools.pairwise(sent)]
    med = statistics.median(intervals)
    jitter = [abs(i - med) for i in intervals]
    return {
        "rate_hz": rate_hz,
        "ok": report.ok,
        "samples": len(latencies),
        "latency_median_ms": statistics.median(latencies) * 1e3,
        "latency_p99_ms": _p(latencies, 0.99) * 1e3,
        "period_median_ms": med * 1e3,
        "jitter_median_ms": statistics.median(jitter) * 1e3,
        "jitter_p99_ms": _p(jitter, 0.99) * 1e3,
    }


def measure(rate_hz: float, backend: str = "pymavlink", mqtt_url: str | None = None) -> dict[str, Any]:
    port = free_port()
    sitl = start_sitl(["--connect", f"udpout://127.0.0.1:{port}", "--speedup", "1", "--boot-s", "0", "-q"], cwd=ROOT)
    try:
        return asyncio.run(_fly(port, rate_hz, backend, mqtt_url))
    finally:
        stop_process(sitl)


def run(rates: tuple[float, ...] = (50.0, 250.0)) -> dict[str, Any]:
    res: dict[str, Any] = {}
    for backend in ("pymavlink", "mavsdk"):
        for r in rates:
            res[f"{backend}_{int(r)}hz"] = measure(r, backend)
    res["machine"] = machine()
    res["goal"] = "p99 latency <= 1 ms and p99 jitter <= 1 ms at 250 Hz (pymavlink)"
    return res


def table(res: dict[str, Any]) -> str:
    rows = []
    for key, r in res.items():
        if not isinstance(r, dict):
            continue
        lat = f"{r['latency_median_ms']:.3f}", f"{r['latency_p99_ms']:.3f}"
        jit = f"{r['period_median_ms']:.2f}", f"{r['jitter_median_ms']:.3f}", f"{r['jitter_p99_ms']:.3f}"
        rows.append([key.replace("_", " "), r["samples"], *lat, *jit])
    return markdown_table(["backend, rate", "setpoints", "latency median [ms]", "latency p99 [ms]",
                           "period median [ms]", "jitter median [ms]", "jitter p99 [ms]"], rows)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.parse_args()
    res = run()
    print(table(res))
    print(f"\n{res['machine']}; goal: {res['goal']}")


if __name__ == "__main__":
    main()
