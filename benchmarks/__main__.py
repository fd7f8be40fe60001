"""Every benchmark of the project in one run: ``python -m benchmarks [--quick] [--out FILE.md]``; prints Markdown
tables, and with ``--out`` writes the same report to a file (``docs/performance/measured.md`` is what the
documentation's performance page includes: ``python -m benchmarks --out docs/performance/measured.md``)."""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
from typing import Any

from benchmarks import (
    batched_sim,
    control_step,
    mqtt_telemetry,
    receive_floor,
    service_cpu,
    service_latency,
    sitl_rtf,
)
from benchmarks.common import machine


def _paced(res: dict[str, Any]) -> str:
    return f"\n\nThe quad at `--speedup 10` with MAVLink: {res['quad_paced_10x']:.2f}x (goal: 10 within 15 %)."


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run, not for quoting)")
    ap.add_argument("--json", type=Path, help="also write all results to this JSON file")
    ap.add_argument("--out", type=Path, metavar="FILE.md", help="also write the Markdown report to this file")
    args = ap.parse_args()
    results = {}
    command = "python -m benchmarks" + (" --quick" if args.quick else "")
    day = datetime.date.today().isoformat()
    load = os.getloadavg()[0]  # a shared machine's other work shows in every figure: said with them
    parts = [f"Measured by `{command}` on {day}: {machine()}, load average {load:.1f} at the start.\n"]

    def section(title: str, text: str) -> None:
        parts.append(f"## {title}\n\n{text}\n")
        print(f"## {title}\n\n{text}\n", flush=True)

    print(f"# pvtol-mav benchmarks\n\n{machine()}\n", flush=True)
    results["control_step"] = res = control_step.run(3 if args.quick else 7, 0.05 if args.quick else 0.2)
    section("Control step", control_step.table(res))
    results["batched_sim"] = res = batched_sim.run(200, 5.0, n_single=2) if args.quick else batched_sim.run()
    section("Batched simulation", batched_sim.table(res))
    results["sitl_rtf"] = res = sitl_rtf.run(0.5, 1) if args.quick else sitl_rtf.run()
    section("Built-in SITL real-time factor", sitl_rtf.table(res) + _paced(res))
    if args.quick:  # one flight at 250 Hz
        results["service_cpu"] = res = service_cpu.run(1, 2.0, rates=(250.0,), keep_rates=())
    else:
        results["service_cpu"] = res = service_cpu.run()
    section("Offboard service CPU per control tick", service_cpu.table(res))
    results["receive_floor"] = res = receive_floor.run(3.0 if args.quick else 10.0)
    section("The floor: a bare reader of the same telemetry", receive_floor.table(res))
    if not args.quick:  # the ArduPilot flavour, then real-time flights: about a minute
        results["sitl_rtf_ardupilot"] = res = sitl_rtf.run(autopilot="ardupilot")
        section("Built-in SITL real-time factor, ArduPilot flavour", sitl_rtf.table(res) + _paced(res))
        results["service_latency"] = res = service_latency.run()
        section("Offboard service latency and jitter", service_latency.table(res))
        results["mqtt_telemetry"] = res = mqtt_telemetry.run()
        section("MQTT telemetry", mqtt_telemetry.table(res))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    if args.out:
        parts[0] = parts[0].rstrip("\n").rstrip(".") + f", {os.getloadavg()[0]:.1f} at the end.\n"
        args.out.parent.mkdir(parents=True, exist_ok=True)
        # the page that includes this file gives the title: the sections one level down
        args.out.write_text("\n".join(p.replace("## ", "### ", 1) if p.startswith("## ") else p for p in parts))


if __name__ == "__main__":
    main()
