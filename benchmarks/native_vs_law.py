"""The same mission flown by the autopilot's own position controller and by the service, side by side, each from
a cold boot of the real SITL: take-off to 1 m, hover 12 s, a 2 m step to the right, hold 12 s, land.

    PVTOL_ARDUCOPTER=… PVTOL_PX4_BUILD=… python -m benchmarks.native_vs_law [--runs 3] [--only ardupilot|px4]

One table per autopilot (ArduCopter with GUID_OPTIONS 0 and 8 for the service; its own GUIDED position
controller does not depend on it), medians over ``--runs`` cold boots; figures from the estimate
(LOCAL_POSITION_NED), with the same definitions as the service's report. Real time: ~90 s a flight.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks import native_flights, real_sitl
from benchmarks.common import markdown_table
from pvtol_mav.config import load_config
from pvtol_mav.runner import fly

FIGURES = (
    ("completed", "completes the mission"),
    ("hover_rms_lateral_m", "hover RMS lateral [cm]"),
    ("hover_rms_altitude_m", "hover RMS altitude [cm]"),
    ("takeoff_overshoot_m", "take-off overshoot [cm]"),
    ("steady_lateral_offset_m", "steady lateral offset [cm]"),
    ("step_settling_time_s", "2 m step settles to 5 cm [s]"),
    ("final_error_lateral_m", "lateral error, last second of the step [cm]"),
)


def law_flight(sitl: real_sitl.RealSitl, **sections: dict[str, Any]) -> dict[str, Any]:
    """The service on a started SITL (configuration ``sections`` over the defaults): its report's figures, as the
    native flights have them (``native_flights.FIGURES``)."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config(None, sitl.overrides(**sections))
        r = asyncio.run(asyncio.wait_for(fly(cfg, log_dir=Path(tmp)), 400.0))
    return {
        "completed": r.ok, "reason": r.reason, **{k: getattr(r, k) for k in native_flights.FIGURES},
        "estimate_resets": r.estimate_resets, "failsafes": [f.kind for f in r.failsafes],
    }  # fmt: skip


def _median(runs: list[dict[str, Any]], key: str) -> str:
    if key == "completed":
        return f"{sum(bool(r.get(key)) for r in runs)}/{len(runs)}"
    vals = [abs(v) if key == "steady_lateral_offset_m" else v for r in runs if isinstance(v := r.get(key), float)]
    vals = [v for v in vals if v == v]  # NaN: not measured
    if not vals:
        return "—"
    m = statistics.median(vals)
    return f"{m:.2f}" if key == "step_settling_time_s" else f"{100 * m:.1f}"


def table(columns: dict[str, list[dict[str, Any]]]) -> str:
    rows = [[label, *(_median(runs, key) for runs in columns.values())] for key, label in FIGURES]
    return markdown_table(["", *columns], rows)


def _repeat(n: int, flight: Callable[[], dict[str, Any]], what: str) -> list[dict[str, Any]]:
    out = []
    for i in range(n):
        r = flight()
        print(f"  {what} run {i + 1}/{n}: {json.dumps(r, default=str)}", flush=True)
        out.append(r)
    return out


def ardupilot(runs: int) -> str:
    def law(options: int) -> dict[str, Any]:
        with real_sitl.arducopter(1.0, instance=3, params={"GUID_OPTIONS": options}) as s:
            return law_flight(s)

    cols = {
        "ArduCopter GUIDED (its own)": _repeat(runs, lambda: native_flights.fly_arducopter(1.0, None, 3), "native"),
        "service, GUID_OPTIONS 0": _repeat(runs, lambda: law(0), "law, climb rate"),
        "service, GUID_OPTIONS 8": _repeat(runs, lambda: law(8), "law, thrust"),
    }
    return table(cols)


def px4(runs: int, changed: bool = False) -> str:
    """PX4's stock parameters and the service with no configuration, as a new user flies them; ``changed``: an
    extra column with PX4's range aid off (``real_sitl.PX4_SIH_RANGE_AID_OFF``)."""

    def law(params: dict[str, int | float] | None = None) -> dict[str, Any]:
        with native_flights.px4_lock(), real_sitl.px4_sih(1.0, params=params) as s:  # one PX4 SITL per machine
            return law_flight(s)

    native: list[dict[str, Any]] = []
    ours: list[dict[str, Any]] = []
    off: list[dict[str, Any]] = []
    for i in range(runs):  # interleaved: the same machine state for both; fly_px4 takes the lock itself
        native += _repeat(1, lambda: native_flights.fly_px4(1.0), f"native {i + 1}")
        ours += _repeat(1, law, f"law {i + 1}")
        if changed:
            off += _repeat(1, lambda: law(real_sitl.PX4_SIH_RANGE_AID_OFF), f"law, range aid off {i + 1}")
    cols = {"PX4 OFFBOARD position (its own)": native, "service (stock PX4, no configuration)": ours}
    if changed:
        cols["service, EKF2_RNG_CTRL 0"] = off
    return table(cols)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="cold boots per column (default 3)")
    ap.add_argument("--only", choices=("ardupilot", "px4"))
    ap.add_argument("--changed", action="store_true", help="PX4: an extra column with its range aid off")
    args = ap.parse_args()
    sets = (("ardupilot", "ArduCopter SITL", real_sitl.arducopter_binary, "PVTOL_ARDUCOPTER", ardupilot),
            ("px4", "PX4 v1.15 SIH", real_sitl.px4_build, "PVTOL_PX4_BUILD", px4))  # fmt: skip
    for name, title, binary, env, compare in sets:
        if args.only not in (None, name):
            continue
        if binary() is None:
            print(f"{title}: skipped ({env} not set)")
            continue
        print(f"\n{title}, medians of {args.runs} cold boots\n")
        print(compare(args.runs, args.changed) if name == "px4" else compare(args.runs))


if __name__ == "__main__":
    main()
