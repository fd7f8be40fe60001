"""Lockstep repeatability stress: the same campaign flights flown several times each, two at a time, and compared.

    python -m benchmarks.lockstep_repeat [--seeds 18] [--runs 3] [--seed 7171] [--workers 2]

A lockstep flight is a function of its seed alone (docs/lockstep.md): every run of a seed must give the same
campaign row (``FlightOutcome`` without its wall time) and the same report (``Report`` without what is measured
on the wall clock: the setpoints' wall-clock jitter, the link's round trip, the link's counters, which count the
wall-paced HEARTBEATs, the note on the link flown with, and the wall seconds the set-up's notes give its waits on
a lossy link). The runs of a seed are spread over the stress (all seeds once, then all again, ...), so that they
meet different loads of the machine. Prints one line per seed that differed (which fields, and how), and a last
line ``differing: K of N seeds``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from typing import Any

WALL_FIELDS = ("setpoint_jitter_p99_ms", "link", "counters")  # the report's wall-clock figures: not compared
# the set-up's waits on a lossy link are told in wall seconds (link/persistent.py): their tries are compared
LINK_NOTE = "the link: "  # the link flown with (offboard/linkstats.py): its round trip is on the wall clock
WALL_TEXT = re.compile(r"(waited|tries in) [0-9.]+ s")


def _unwalled(text: Any) -> Any:
    return WALL_TEXT.sub(lambda m: f"{m.group(1)} ... s", text) if isinstance(text, str) else text


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def fly(seed: int) -> dict[str, Any]:
    """One lockstep campaign flight: its row and its report, the wall-clock fields left out."""
    from pvtol_mav.batch import campaign

    flights: list[Any] = []
    real = campaign.fly_in_sitl

    def keep(*args: Any, **kwargs: Any) -> Any:
        flights.append(real(*args, **kwargs))
        return flights[-1]

    campaign.fly_in_sitl = keep  # type: ignore[assignment]
    try:
        out = campaign.fly_one(seed)
    finally:
        campaign.fly_in_sitl = real  # type: ignore[assignment]
    row = asdict(out)
    row.pop("wall_s")
    row.pop("attempts")
    report = asdict(flights[-1].report) if flights and flights[-1].report is not None else {}
    for k in WALL_FIELDS:
        report.pop(k, None)
    report["notes"] = [_unwalled(n) for n in report.get("notes", []) if not n.startswith(LINK_NOTE)]
    report["reason"] = _unwalled(report.get("reason"))
    row["reason"] = _unwalled(row.get("reason"))
    return {"row": _clean(row), "report": _clean(report)}


def _diff(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    keys = sorted(set(a["row"]) | set(a["report"]) | set(b["row"]) | set(b["report"]))
    return [k for k in keys if a["row"].get(k) != b["row"].get(k) or a["report"].get(k) != b["report"].get(k)]


def _show(a: Any, b: Any) -> str:
    """The first place two values differ (a list's first differing item), shortened."""
    if isinstance(a, list) and isinstance(b, list):
        for x, y in zip(a, b, strict=False):
            if x != y:
                return _show(x, y)
        return f"{len(a)} items against {len(b)}"
    return f"{str(a)[:160]!r} against {str(b)[:160]!r}"


def run(seeds: list[int], runs: int, workers: int) -> dict[int, list[str]]:
    """The seeds whose runs differed, with the fields that did (and how, the first run against another)."""
    order = [s for _ in range(runs) for s in seeds]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(fly, order))
    by_seed: dict[int, list[dict[str, Any]]] = {}
    for s, r in zip(order, results, strict=True):
        by_seed.setdefault(s, []).append(r)
    differing = {}
    for s, rs in by_seed.items():
        shown = {}
        for r in rs[1:]:
            for k in _diff(rs[0], r):
                where = "row" if rs[0]["row"].get(k) != r["row"].get(k) else "report"
                shown.setdefault(k, f"{k}: {_show(rs[0][where].get(k), r[where].get(k))}")
        if shown:
            differing[s] = [shown[k] for k in sorted(shown)]
    return differing


def main() -> None:
    from pvtol_mav.batch.campaign import campaign_seeds

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=18)
    ap.add_argument("--runs", type=int, default=3, help="flights of each seed (default 3)")
    ap.add_argument("--seed", type=int, default=7171, help="the campaign seed the flights' seeds come from")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    seeds = campaign_seeds(args.seeds, args.seed)
    differing = run(seeds, args.runs, args.workers)
    for s, fields in differing.items():
        print(f"seed {s} differed: {'; '.join(fields)}")
    print(json.dumps({"seeds": len(seeds), "runs": args.runs, "differing": len(differing)}))
    print(f"differing: {len(differing)} of {len(seeds)} seeds")


if __name__ == "__main__":
    main()
