"""The gain schedule against the fixed default gains on the built-in SITL (lockstep, its injected latency each
way, mocap sensors, the campaign's mission): ``python -m benchmarks.gain_schedule [--seeds 1 2] [--latency-ms
0 100 150 200 250 350] [--verify]``. Prints one row per latency and gain choice (medians over the seeds, the
flights that were ok), and with ``--verify`` each shipped set flown as fixed gains at the round trip it claims."""

from __future__ import annotations

import argparse
import math
import statistics

from pvtol_mav.batch.tuning.schedule import Flown, compare, verify
from pvtol_mav.control.schedule import DEFAULT_SCHEDULE


def _med(xs: list[float]) -> str:
    ok = [x for x in xs if math.isfinite(x)]
    return f"{statistics.median(ok):.2f}" if ok else "-"


def table(rows: list[tuple[str, Flown]]) -> str:
    out = ["| latency each way ms | gains | set flown | ok | hover RMS lateral cm | hover RMS altitude cm | "
           "step settling s | step final error cm | round trip measured ms |", "|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r.latency_ms, m) for m, r in rows}, key=lambda k: (k[0], k[1] != "off"))
    for lat, mode in keys:
        rs = [r for m, r in rows if m == mode and r.latency_ms == lat]
        name = "fixed default" if mode == "off" else "scheduled" if mode == "on" else mode
        out.append(f"| {lat:g} | {name} | {', '.join(sorted({r.gain_set for r in rs}))} | "
                   f"{sum(r.ok for r in rs)}/{len(rs)} | {_med([r.hover_rms_lateral_cm for r in rs])} | "
                   f"{_med([r.hover_rms_altitude_cm for r in rs])} | {_med([r.step_settling_s for r in rs])} | "
                   f"{_med([r.final_error_lateral_cm for r in rs])} | {_med([r.rtt_measured_ms for r in rs])} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--latency-ms", type=float, nargs="+", default=[0.0, 100.0, 150.0, 200.0, 250.0, 350.0])
    ap.add_argument("--sensors", default="mocap")
    ap.add_argument("--verify", action="store_true", help="also fly each shipped set at its verified round trip")
    args = ap.parse_args()
    print(table(compare(args.latency_ms, args.seeds, args.sensors)), flush=True)
    if args.verify:
        rows = verify(DEFAULT_SCHEDULE, args.seeds, args.sensors)
        print("\n" + table([(f"set {name}", r) for name, r in rows]))


if __name__ == "__main__":
    main()
