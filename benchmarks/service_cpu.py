"""The offboard service's CPU per control tick and per second of flight, the transport included, at 50 Hz and
250 Hz: the service (``pvtol_mav.runner.fly``, pymavlink backend, its CSV and tlog written) flies the built-in
SITL in real time, the SITL in its own process, so that this process's CPU time is the service's alone.

    python -m benchmarks.service_cpu [--runs 3] [--hover-s 10]

CPU is ``time.process_time()`` of this process over the hover (steady flight: from the phase ``hover`` to the next
phase, told by ``fly``'s ``progress``), as a share of one core (CPU seconds over wall seconds), and per control tick
(over the hover's setpoints: the report's ``setpoint_rate_hz`` times the hover's wall seconds); the whole flight's
share (connection, set-up and start-up included) beside it. The setpoint jitter is the report's
``setpoint_jitter_p99_ms`` (wall clock, the law's ticks), beside the telemetry's own arrival jitter (the report's
``link``): the setpoints go out on each position sample, so what the SITL's sending and the transport add is in
both, and the service's share is the difference. Medians over ``--runs`` flights per rate; the load
average with them, as the machine's other work shows in every figure. Goals: at most 3 % of one core at 50 Hz in
steady flight, and the 250 Hz flight keeping its period (jitter p99 ≤ 1 ms).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import machine, markdown_table, median
from pvtol_mav.config import load_config
from pvtol_mav.procs import sitl_link, start_sitl, stop_process
from pvtol_mav.runner import fly

ROOT = Path(__file__).resolve().parents[1]
GOAL_50HZ_PERCENT = 3.0
GOAL_JITTER_MS = 1.0


def flight(rate_hz: float, hover_s: float, streams: str = "auto") -> dict[str, Any]:
    """One real-time flight at ``rate_hz``: the hover's CPU share and per tick, the whole flight's share, the
    report's setpoint rate and jitter; ``streams``: ``control.unused_streams``."""
    sitl_url, connect = sitl_link("px4")
    cfg = load_config(None, {
        "link": {"connect": connect, "autopilot": "px4"},
        "control": {"period_s": 1.0 / rate_hz, "unused_streams": streams},
        "mission": {"hover_s": hover_s, "trajectory": "none", "takeoff_ramp_s": 3.0, "land_ramp_s": 3.0},
    })  # fmt: skip
    marks: dict[str, tuple[float, float]] = {}
    phase = [""]

    def progress(name: str, state: object) -> None:
        if state is not None or name == phase[0]:
            return  # a periodic update, not a phase change
        if phase[0] == "hover":
            marks["hover_end"] = (time.perf_counter(), time.process_time())
        phase[0] = name
        if name == "hover":
            marks["hover"] = (time.perf_counter(), time.process_time())

    sitl = start_sitl(["--connect", sitl_url, "--speedup", "1", "--boot-s", "0", "-q"], cwd=ROOT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            wall0, cpu0 = time.perf_counter(), time.process_time()
            report = asyncio.run(asyncio.wait_for(fly(cfg, log_dir=Path(tmp), progress=progress), 120.0))
            wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    finally:
        stop_process(sitl)
    if "hover" not in marks or "hover_end" not in marks:
        raise RuntimeError(f"no hover in the flight at {rate_hz:g} Hz: {report.reason or report.phases}")
    hover_wall = marks["hover_end"][0] - marks["hover"][0]
    hover_cpu = marks["hover_end"][1] - marks["hover"][1]
    ticks = report.setpoint_rate_hz * hover_wall
    return {
        "ok": report.ok,
        "hover_cpu_percent": 100.0 * hover_cpu / hover_wall,
        "cpu_per_tick_us": 1e6 * hover_cpu / ticks,
        "flight_cpu_percent": 100.0 * cpu / wall,
        "setpoint_rate_hz": report.setpoint_rate_hz,
        "jitter_p99_ms": report.setpoint_jitter_p99_ms,
        # the telemetry's own arrival jitter (the report's link figures: the SITL's send timing and the transport),
        # which the setpoints, sent on each position sample, inherit
        "telemetry_jitter_p99_ms": report.link.get("telemetry_jitter_p99_ms", float("nan")),
    }


def run(runs: int = 3, hover_s: float = 10.0, rates: tuple[float, ...] = (50.0, 250.0),
        keep_rates: tuple[float, ...] = (50.0,)) -> dict[str, Any]:  # fmt: skip
    """The flights at ``rates`` as configured by default (the built-in PX4's unused streams off: ``auto``), and at
    ``keep_rates`` with all its streams kept."""
    logger = logging.getLogger("pvtol_mav")
    level = logger.level
    logger.setLevel(logging.ERROR)  # the flights' warnings (gains, disarm refused) are not the benchmark's output
    res: dict[str, Any] = {"runs": runs, "hover_s": hover_s, "load_start": os.getloadavg()[0]}
    try:
        for rate, streams in [(r, "auto") for r in rates] + [(r, "keep") for r in keep_rates]:
            flights = [flight(rate, hover_s, streams) for _ in range(runs)]
            res[f"{int(rate)}hz" + ("" if streams == "auto" else "-streams-kept")] = {
                k: median([f[k] for f in flights]) for k in flights[0] if k != "ok"} | {
                "rate_hz": rate, "ok": sum(f["ok"] for f in flights), "runs": runs, "streams": streams}  # fmt: skip
    finally:
        logger.setLevel(level)
    res["load_end"] = os.getloadavg()[0]
    res["machine"] = machine()
    res["goal"] = (f"<= {GOAL_50HZ_PERCENT:g} % of one core at 50 Hz in the hover; jitter p99 <= {GOAL_JITTER_MS:g} "
                   "ms at 250 Hz")  # fmt: skip
    return res


def table(res: dict[str, Any]) -> str:
    rows = []
    for r in res.values():
        if not isinstance(r, dict):
            continue
        off = ", all streams kept" if r.get("streams") == "keep" else ""
        rows.append([f"{r['rate_hz']:g} Hz{off}", f"{r['ok']}/{r['runs']}", f"{r['setpoint_rate_hz']:.1f}",
                     f"{r['hover_cpu_percent']:.1f} %", f"{r['cpu_per_tick_us']:.0f} µs",
                     f"{r['flight_cpu_percent']:.1f} %", f"{r['jitter_p99_ms']:.3f}",
                     f"{r['telemetry_jitter_p99_ms']:.3f}"])  # fmt: skip
    head = ["control rate", "flights ok", "setpoints [Hz]", "service CPU, hover (one core)", "CPU per tick",
            "CPU, whole flight", "setpoint jitter p99 [ms]", "telemetry arrival jitter p99 [ms]"]  # fmt: skip
    note = (f"\n\nMedians of {res['runs']} real-time flights per rate ({res['hover_s']:g} s hover), the built-in SITL "
            f"in its own process; load average {res['load_start']:.1f} before, {res['load_end']:.1f} after. Goals: "
            f"{res['goal']}.")  # fmt: skip
    return markdown_table(head, rows) + note


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="flights per rate (default 3)")
    ap.add_argument("--hover-s", type=float, default=10.0, help="the hover's length [s] (default 10)")
    args = ap.parse_args()
    res = run(args.runs, args.hover_s)
    print(table(res))
    print(f"\n{res['machine']}")


if __name__ == "__main__":
    main()
