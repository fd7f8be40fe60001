"""``pvtol-mav campaign``: fault-campaign flights on Dask, rows as they finish, a progress line, a summary."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from pvtol_mav.cli.common import library_logs, progress_bar
from pvtol_mav.extras import need

if TYPE_CHECKING:  # dask is imported only by the commands that use it: every other command starts fast
    from pvtol_mav.batch.cluster import Progress


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    c = sub.add_parser("campaign", help="N SITL flights on Dask, each with random faults from a seed",
                       description="Fly N built-in-SITL missions as Dask tasks, each with faults drawn from its seed "
                       "(packet loss, latency, outages, gusts, sensor dropouts, a pilot taking over); a row per "
                       "flight as it finishes, then a summary (JSON). Exit 0 when every flight passed.")  # fmt: skip
    c.add_argument("-n", "--flights", type=int, default=20, help="number of flights (default 20)")
    c.add_argument("--seed", type=int, default=1, help="campaign seed (default 1)")
    c.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask scheduler (default: embedded)")
    c.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: one per core)")
    c.add_argument("--realtime", action="store_true", help="real time sped up (--speedup) instead of lockstep")
    c.add_argument("--speedup", type=float, default=3.0, help="SITL speed-up with --realtime (default 3)")
    c.add_argument("--gains", choices=("scheduled", "fixed"), default="scheduled",
                   help="scheduled: the gain schedule picks the set for the link each flight measures; fixed: the "
                   "default gains at L0 = 2 m throughout (default scheduled)")  # fmt: skip
    c.add_argument("--out", type=Path, metavar="DIR",
                   help="write the table (Markdown) and the summary (JSON) here (default: print only)")  # fmt: skip
    c.add_argument("--quiet", action="store_true", help="no progress bar (default: one on a terminal)")
    c.set_defaults(func=run_campaign_cmd)


class ProgressLine:
    """``flights done/total`` with ``failed F · running R · retried K`` and an ETA: a tqdm bar on stderr on a
    terminal (none with ``--quiet`` or when stderr is not one: logs and pipes get the rows alone). ``row()``
    prints a table row on stdout above it."""

    def __init__(self, total: int, quiet: bool = False) -> None:
        self._lock = threading.Lock()
        self.bar = progress_bar(total, "flights", quiet=quiet, unit="flight")

    def __call__(self, p: Progress) -> None:
        with self._lock:
            self.bar.n = p.done
            self.bar.set_postfix_str(f"failed {p.failed} · running {p.running} · retried {p.retried}", refresh=False)
            self.bar.refresh()

    def row(self, text: str) -> None:
        with self._lock:
            self.bar.write(text, file=sys.stdout)
            sys.stdout.flush()

    def close(self) -> None:
        self.bar.close()


def run_campaign_cmd(args: argparse.Namespace) -> int:
    need("distributed", "batch", "pvtol-mav campaign")
    from pvtol_mav.batch.campaign import TABLE_HEAD, TABLE_RULE, iter_campaign, summary, table, table_row

    library_logs(args.verbose)  # distributed set its own level on import
    if not 1 <= args.flights <= 10_000:
        raise ValueError(f"--flights must be in 1..10000, got {args.flights}")
    if args.workers is not None and args.scheduler:
        raise ValueError("--workers sizes the embedded cluster; an existing scheduler has its own workers")
    t0 = time.monotonic()
    line = ProgressLine(args.flights, quiet=args.quiet)
    print(TABLE_HEAD + "\n" + TABLE_RULE, flush=True)
    rows = []
    try:
        for r in iter_campaign(args.flights, args.seed, scheduler=args.scheduler, workers=args.workers,
                               speedup=args.speedup, lockstep=not args.realtime, progress=line,
                               gains=args.gains):  # fmt: skip
            rows.append(r)
            line.row(table_row(r))
    finally:
        line.close()
    rows.sort(key=lambda r: r.seed)
    summ = summary(rows)
    wall = time.monotonic() - t0
    run = {
        "wall_s": round(wall, 1),
        "flights_per_min": round(60.0 * len(rows) / wall, 1),
        "retried_after_worker_loss": sum(r.attempts > 1 for r in rows),
        "scheduler": args.scheduler or "embedded",
        "clock": f"real time x{args.speedup:g}" if args.realtime else "lockstep",
    }
    print(json.dumps(summ, indent=2))
    print("run: " + json.dumps(run))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "campaign.md").write_text(table(rows) + "\n")
        (args.out / "summary.json").write_text(json.dumps(summ, indent=2))
        (args.out / "run.json").write_text(json.dumps(run, indent=2))
        (args.out / "flights.json").write_text(json.dumps([r.__dict__ for r in rows], indent=2, default=str))
    return 0 if summ["passed"] == summ["flights"] else 1
