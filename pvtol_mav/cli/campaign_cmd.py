"""``pvtol-mav campaign``: fault-campaign flights on Dask, rows as they finish, a progress line, a summary."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:  # dask is imported only by the commands that use it: every other command starts fast
    from pvtol_mav.cluster import Progress


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    c = sub.add_parser("campaign", help="N SITL flights on Dask, each with random faults from a seed")
    c.add_argument("-n", "--flights", type=int, default=20, help="number of flights (default 20)")
    c.add_argument("--seed", type=int, default=1, help="campaign seed (default 1)")
    c.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask scheduler (default: embedded)")
    c.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: one per core)")
    c.add_argument("--realtime", action="store_true", help="real time sped up (--speedup) instead of lockstep")
    c.add_argument("--speedup", type=float, default=3.0, help="SITL speed-up with --realtime (default 3)")
    c.add_argument("--out", type=Path, help="write the table (Markdown) and the summary (JSON) here, a directory")
    c.set_defaults(func=run_campaign_cmd)


def _duration(s: float | None) -> str:
    if s is None:
        return "--"
    m, sec = divmod(round(s), 60)
    return f"{m}m{sec:02d}s" if m else f"{sec}s"


class ProgressLine:
    """``[done/total] failed F · running R · retried K · ETA``: rewritten in place on a terminal, a line every
    ``every_s`` otherwise. ``row()`` prints a table row above it."""

    def __init__(self, stream: TextIO, every_s: float = 10.0) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.every_s = every_s
        self._lock = threading.Lock()
        self._last_line = 0.0
        self._text = ""

    def __call__(self, p: Progress) -> None:
        now = time.monotonic()
        self._text = (f"[{p.done}/{p.total}] failed {p.failed} · running {p.running} · retried {p.retried} · "
                      f"ETA {_duration(p.eta_s(now))}")  # fmt: skip
        with self._lock:
            if self.tty:
                self.stream.write("\r\033[K" + self._text)
                self.stream.flush()
            elif now - self._last_line >= self.every_s or p.done == p.total:
                self._last_line = now
                print(self._text, file=self.stream, flush=True)

    def row(self, text: str) -> None:
        with self._lock:
            if self.tty:
                self.stream.write("\r\033[K")
            print(text, flush=True)
            if self.tty:
                self.stream.write(self._text)
                self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def run_campaign_cmd(args: argparse.Namespace) -> int:
    from pvtol_mav.campaign import TABLE_HEAD, TABLE_RULE, iter_campaign, summary, table, table_row

    if not 1 <= args.flights <= 10_000:
        raise ValueError(f"--flights must be in 1..10000, got {args.flights}")
    if args.workers is not None and args.scheduler:
        raise ValueError("--workers sizes the embedded cluster; an existing scheduler has its own workers")
    t0 = time.monotonic()
    line = ProgressLine(sys.stderr)
    print(TABLE_HEAD + "\n" + TABLE_RULE, flush=True)
    rows = []
    try:
        for r in iter_campaign(args.flights, args.seed, scheduler=args.scheduler, workers=args.workers,
                               speedup=args.speedup, lockstep=not args.realtime, progress=line):  # fmt: skip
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
