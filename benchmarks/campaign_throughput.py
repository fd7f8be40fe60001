"""Fault-campaign throughput on Dask: lockstep flights per minute with 1 and 2 workers, in one run, and the
scheduler's overhead per task.

    python -m benchmarks.campaign_throughput [--flights 12] [--runs 3] [--seed 901]

Two embedded LocalClusters (1 and 2 single-threaded worker processes) live side by side; each is warmed up with
one flight per worker, then they take turns flying the same ``--flights`` flights ``--runs`` times, so that the
noise of a shared machine falls on both alike. A run's throughput is its flights over the wall time from the
first submission to the last result; the table gives medians and the ratio. The overhead per task is the wall
time per no-op task (submitted in a batch of 2000, collected with ``as_completed``) on the 2-worker cluster,
which bounds what N workers can do: at most 1 / overhead tasks a second, whatever N.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from benchmarks.common import machine, markdown_table, median
from pvtol_mav.batch.campaign import campaign_seeds, fly_one
from pvtol_mav.batch.cluster import connect, run_tasks


def _noop(i: int) -> int:
    return i


def campaign_wall_s(client: Any, seeds: list[int]) -> tuple[float, list[float], int]:
    """Wall time [s] of one campaign, the flights' own wall times [s], and the flights that did not pass."""
    t0 = time.monotonic()
    rows = list(run_tasks(client, fly_one, seeds, lambda s: (s, 3.0, True), name="flight"))
    wall = time.monotonic() - t0
    not_passed = sum(bool(r.error) or not r.value.passed for r in rows)
    return wall, [r.value.wall_s for r in rows if not r.error], not_passed


def overhead_per_task_s(client: Any, n: int = 2000, repeats: int = 3) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.monotonic()
        for _ in run_tasks(client, _noop, list(range(n)), name="noop"):
            pass
        out.append((time.monotonic() - t0) / n)
    return median(out)


def run(flights: int = 12, runs: int = 3, seed: int = 901) -> dict[str, Any]:
    seeds = campaign_seeds(flights, seed)
    walls: dict[int, list[float]] = {1: [], 2: []}
    per_flight: dict[int, list[float]] = {1: [], 2: []}
    not_passed = {1: 0, 2: 0}
    with connect(workers=1) as one, connect(workers=2) as two:
        clients = {1: one, 2: two}
        for n, client in clients.items():  # warm-up: the workers import the service and the SITL once
            campaign_wall_s(client, campaign_seeds(n, seed + 1))
        for _ in range(runs):
            for n, client in clients.items():
                wall, each, bad = campaign_wall_s(client, seeds)
                walls[n].append(wall)
                per_flight[n] += each
                not_passed[n] += bad
        overhead = overhead_per_task_s(two)
    rate = {n: 60.0 * flights / median(w) for n, w in walls.items()}
    return {
        "flights": flights, "runs": runs, "seed": seed, "flights_per_min": rate, "wall_s": walls,
        "flight_wall_median_s": {n: median(v) for n, v in per_flight.items()}, "not_passed": not_passed,
        "ratio_2_to_1": rate[2] / rate[1], "overhead_per_task_s": overhead,
    }  # fmt: skip


def table(res: dict[str, Any]) -> str:
    rate, fw = res["flights_per_min"], res["flight_wall_median_s"]
    rows = [
        (n, f"{rate[n]:.1f}", f"{median(res['wall_s'][n]):.1f}", f"{fw[n]:.2f}", res["not_passed"][n]) for n in (1, 2)
    ]
    head = ("workers", "flights/min (median)", f"campaign of {res['flights']} [s]", "one flight [s]", "not passed")
    over = res["overhead_per_task_s"]
    per_worker = rate[1]
    return (
        markdown_table(head, rows)
        + f"\n\n2 workers / 1 worker: {res['ratio_2_to_1']:.2f}x; scheduler overhead per task: {over * 1e3:.2f} ms "
        f"(at most {1 / over:.0f} tasks/s). On paper, N workers on N cores: about N x {per_worker:.1f} flights/min "
        f"while that stays far below {60 / over:.0f} a minute (the scheduler's bound)."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", type=int, default=12)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=901)
    args = ap.parse_args()
    res = run(args.flights, args.runs, args.seed)
    print(f"# Campaign throughput (lockstep flights)\n\n{machine()}\n\n{table(res)}")


if __name__ == "__main__":
    main()
