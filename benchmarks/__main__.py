"""Every benchmark of the project in one run: ``python -m benchmarks [--quick]``; prints Markdown tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks import batched_sim, control_step, mqtt_telemetry, service_latency, sitl_rtf
from benchmarks.common import machine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run, not for quoting)")
    ap.add_argument("--json", type=Path, help="also write all results to this JSON file")
    args = ap.parse_args()
    results = {}
    print(f"# pvtol-mav benchmarks\n\n{machine()}\n")
    results["control_step"] = res = control_step.run(3 if args.quick else 7, 0.05 if args.quick else 0.2)
    print("## Control step\n\n" + control_step.table(res) + "\n")
    results["batched_sim"] = res = batched_sim.run(200, 5.0, n_single=2) if args.quick else batched_sim.run()
    print("## Batched simulation\n\n" + batched_sim.table(res) + "\n")
    results["sitl_rtf"] = res = sitl_rtf.run(0.5, 1) if args.quick else sitl_rtf.run()
    print("## Built-in SITL real-time factor\n\n" + sitl_rtf.table(res) + "\n")
    if not args.quick:  # real-time flights: about a minute
        results["service_latency"] = res = service_latency.run()
        print("## Offboard service latency and jitter\n\n" + service_latency.table(res) + "\n")
        results["mqtt_telemetry"] = res = mqtt_telemetry.run()
        print("## MQTT telemetry\n\n" + mqtt_telemetry.table(res) + "\n")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
