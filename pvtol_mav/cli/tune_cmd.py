"""``pvtol-mav tune``: search the gains and L0 for the user's conditions (Optuna on Dask), check the best few in
the built-in SITL, write a configuration, a Pareto plot and a report. ``--from-log FLIGHT.tlog``: the conditions
(period, noise, latency) and the SITL's inner loop and hover thrust identified from the user's own flight
(``pvtol_mav.batch.tuning.identify``), with the fit's figure and table."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pvtol_mav.cli.common import library_logs, progress_bar
from pvtol_mav.config import load_config
from pvtol_mav.extras import need

if TYPE_CHECKING:  # Dask and Optuna are imported only when the command runs
    from pvtol_mav.batch.cluster import Progress
    from pvtol_mav.batch.tuning.identify import Identification
    from pvtol_mav.batch.tuning.search import Trial


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    t = sub.add_parser("tune", help="tune the gains and L0 for a control period, estimator, noise and latency",
                       description="Search the gains (a, b, c, d, a1, a2) and L0 with Optuna on the batched "
                       "simulation (its trials as Dask tasks), fly the best few in the built-in SITL beside the "
                       "baseline, and write OUT/tuned.toml (for fly --config), OUT/pareto.png and "
                       "OUT/report.json. With --from-log, the conditions and the SITL's plant come from a flight's "
                       "tlog, and OUT/identify.png shows the roll fit.")  # fmt: skip
    t.add_argument("--from-log", type=Path, metavar="FLIGHT.tlog",
                   help="identify the roll delay and response, the hover thrust and the position noise from this "
                   "flight's tlog (the service's LOG/flight.tlog) and tune for them: --noise-mm and --latency-ms "
                   "then come from it, the SITL's inner loop and hover thrust too (default: none)")  # fmt: skip
    t.add_argument("--period-ms", type=float, default=None,
                   help="control period [ms] (default 71; with --from-log, the flight's)")  # fmt: skip
    t.add_argument("--estimator", choices=("backward", "filtered", "alpha-beta"), default="backward",
                   help="velocity estimator of the service (default backward)")  # fmt: skip
    t.add_argument("--noise-mm", type=float, default=5.0, help="position noise, 1 sigma [mm] (default 5)")
    t.add_argument("--latency-ms", type=float, nargs=2, default=(0.0, 0.0), metavar=("LO", "HI"),
                   help="one-way link latency range [ms] (default 0 0)")  # fmt: skip
    t.add_argument("--eps-m", type=float, default=0.0, help="the plant's epsilon [m] (default 0)")
    t.add_argument("--trials", type=int, default=200, help="Optuna trials (default 200)")
    t.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe",
                   help="Optuna sampler: tpe (TPESampler) or cmaes (CmaEsSampler) (default tpe)")  # fmt: skip
    t.add_argument("--batch", type=int, default=256, help="initial states per simulated batch (default 256)")
    t.add_argument("--verify", type=int, default=3, help="best trials flown in the SITL (default 3; 0: none)")
    t.add_argument("--baseline", type=Path, metavar="FILE.toml",
                   help="a configuration with the gains to beat (default: the chapter's 71 ms gains, "
                        "examples/chapter-71ms.toml)")  # fmt: skip
    t.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    t.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask scheduler (default: embedded)")
    t.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: one per core)")
    t.add_argument("--out", type=Path, default=Path("pvtol-tune"), metavar="DIR",
                   help="output directory (default pvtol-tune); a name ending in .toml: the configuration's file, "
                   "the rest beside it")  # fmt: skip
    t.add_argument("--schedule", type=float, nargs="+", metavar="EDGE_MS",
                   help="build a gain schedule instead: bands of the round trip split at these edges [ms], each "
                   "band's set the --schedule-l0 candidate (the baseline's gains at that L0) that flies the built-in "
                   "SITL best at the band's top; OUT is the schedule's TOML (control.gain_schedule_file) "
                   "(default: none, tune the gains)")  # fmt: skip
    t.add_argument("--schedule-l0", type=float, nargs="+", default=[1.0, 1.5, 2.0, 2.5], metavar="L0_M",
                   help="the L0 candidates of --schedule [m] (default 1 1.5 2 2.5)")  # fmt: skip
    t.add_argument("--quiet", action="store_true", help="no progress bar (default: one on a terminal)")
    t.set_defaults(func=run_tune_cmd)


def run_schedule(args: argparse.Namespace) -> int:
    """``tune --schedule``: a gain schedule from SITL flights (batch/tuning/schedule.py)."""
    from pvtol_mav.batch.tuning.schedule import build_schedule
    from pvtol_mav.control.schedule import GainSet

    base = (load_config(args.baseline, {}) if args.baseline else load_config(None, {})).flight.control.gains
    cands = [GainSet(f"L0 {L0:g} m", 0.0, base, L0) for L0 in args.schedule_l0]
    t0 = time.monotonic()
    sched = build_schedule(cands, sorted(args.schedule), seeds=(1, 2))
    path = args.out if args.out.suffix == ".toml" else args.out / "schedule.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(sched.to_toml())
    for k, g in enumerate(sched.sets):
        how = "certified" if g.certified() else "tuned beyond (2.53)-(2.57)"
        print(f"{g.from_rtt_ms:g}-{sched.upper_ms(k):g} ms: {g.describe()}, {how}, flown at {g.verified_rtt_ms:g} ms")
    print(f"wrote {path} ({time.monotonic() - t0:.0f} s)")
    return 0


class TrialProgress:
    """A bar on stderr (a terminal only, not with ``--quiet``): ``trials n/N`` with the last trial's objective
    and the best so far, then the SITL flights of the verification."""

    def __init__(self, trials: int, quiet: bool) -> None:
        self.quiet = quiet
        self.bar = progress_bar(trials, "trials", quiet=quiet, unit="trial")
        self.best: tuple[float, int] | None = None
        self.flights: Any = None

    def trial(self, t: Trial) -> None:
        v = t.scores.objective
        if self.best is None or v < self.best[0]:
            self.best = (v, t.number)
        self.bar.set_postfix_str(f"trial {t.number}: {v:.4g}, best {self.best[0]:.4g} (trial {self.best[1]})",
                                 refresh=False)  # fmt: skip
        self.bar.update(1)

    def verify(self, p: Progress) -> None:
        if self.flights is None:
            self.bar.close()
            self.flights = progress_bar(p.total, "SITL flights", quiet=self.quiet, unit="flight")
        self.flights.n = p.done
        self.flights.set_postfix_str(f"running {p.running}, failed {p.failed}", refresh=False)
        self.flights.refresh()

    def close(self) -> None:
        self.bar.close()
        if self.flights is not None:
            self.flights.close()


def run_tune_cmd(args: argparse.Namespace) -> int:
    if args.schedule:
        return run_schedule(args)
    need("distributed", "batch", "pvtol-mav tune")
    need("optuna", "batch", "pvtol-mav tune")
    from pvtol_mav.batch.tuning.identify import from_flight
    from pvtol_mav.batch.tuning.objective import Conditions
    from pvtol_mav.batch.tuning.search import baseline_candidate, candidate, config_toml, plot_pareto, report, run_tune

    library_logs(args.verbose)  # distributed set its own level on import
    toml_path = args.out if args.out.suffix == ".toml" else args.out / "tuned.toml"
    out_dir = toml_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    ident = None
    if args.from_log is not None:
        ident = _identified(args.from_log, out_dir)
        cond = from_flight(ident, period_s=None if args.period_ms is None else args.period_ms / 1e3,
                           estimator=args.estimator, eps_m=args.eps_m)  # fmt: skip
        args.noise_mm, args.latency_ms = cond.noise_m * 1e3, (cond.latency_s[0] * 1e3, cond.latency_s[1] * 1e3)
        args.period_ms = cond.period_s * 1e3
    else:
        args.period_ms = 71.0 if args.period_ms is None else args.period_ms
        cond = Conditions(period_s=args.period_ms / 1e3, estimator=args.estimator, noise_m=args.noise_mm / 1e3,
                          latency_s=(args.latency_ms[0] / 1e3, args.latency_ms[1] / 1e3), eps_m=args.eps_m)  # fmt: skip
    baseline = baseline_candidate(args.baseline)
    if ident is not None and ident.climb_rate:
        # the flight's altitude was the autopilot's own climb-rate loop, which the simulation does not fly: the
        # baseline's altitude gains stay (on ArduCopter GUID_OPTIONS 0 the searched ones held the height worse)
        cond = dataclasses.replace(cond, altitude_gains=(baseline.gains.a1, baseline.gains.a2))
        print(f"the thrust sent was a climb rate (GUID_OPTIONS 0): a1 = {baseline.gains.a1:g} and a2 = "
              f"{baseline.gains.a2:g} are kept from the baseline, the rest searched")  # fmt: skip
    t0 = time.monotonic()
    bar = TrialProgress(args.trials, args.quiet)
    try:
        res = run_tune(cond, baseline, trials=args.trials, sampler=args.sampler, seed=args.seed, n=args.batch,
                       verify_k=args.verify, scheduler=args.scheduler, workers=args.workers, on_trial=bar.trial,
                       on_verify=bar.verify,
                       optuna_verbosity=logging.getLogger("optuna").getEffectiveLevel())  # fmt: skip
    finally:
        bar.close()
    wall = time.monotonic() - t0
    rep = report(res, cond)
    rep["wall_s"] = round(wall, 1)
    if ident is not None:
        rep["identified"] = ident.summary()
    best = candidate(res.best.params)
    ok = [k for k, v in rep["constraints"].items() if v]
    lo, hi = args.latency_ms
    header = (f"Tuned by pvtol-mav tune: period {args.period_ms:g} ms, {args.estimator} derivative, noise "
              f"{args.noise_mm:g} mm, latency {lo:g}-{hi:g} ms, eps {args.eps_m:g} m ({len(res.trials)} trials)."
              f"\nConstraints satisfied: {', '.join(ok) or 'none'} (delta = 1e-3).")  # fmt: skip
    if cond.altitude_gains is not None:
        header += "\na1 and a2 kept from the baseline: the flight's thrust was a climb rate (GUID_OPTIONS 0)."
    if ident is not None:
        header += f"\nIdentified from {args.from_log}: " + ", ".join(
            f"{k} {v}" for k, v, _ in ident.rows()[1:])  # fmt: skip
    toml_path.write_text(config_toml(cond, best, header))
    plot_pareto(res, out_dir / "pareto.png")
    (out_dir / "report.json").write_text(json.dumps(rep, indent=2, default=str))
    b, s = res.baseline, res.best
    print(f"{len(res.trials)} trials in {wall:.0f} s")
    print(f"baseline: simulated hover RMS {b.scores.hover_rms_lateral_m * 100:.2f} cm, SITL "
          f"{_cm(b.sitl_hover_rms_lateral_m)}")  # fmt: skip
    print(f"tuned (trial {s.number}): simulated hover RMS {s.scores.hover_rms_lateral_m * 100:.2f} cm, SITL "
          f"{_cm(s.sitl_hover_rms_lateral_m)}; settling {s.scores.settling_s:.1f} s; max |phi| "
          f"{s.scores.max_phi_rad:.2f} rad")  # fmt: skip
    print("constraints: " + ", ".join(f"{k} {'ok' if v else 'FAIL'}" for k, v in rep["constraints"].items()))
    print("certified by (2.53)-(2.57) and phibar < 1/7" if all(rep["constraints"].values())
          else "tuned beyond the chapter's proof (not certified by (2.53)-(2.57))")  # fmt: skip
    print(f"wrote {toml_path}, {out_dir / 'pareto.png'}, {out_dir / 'report.json'}"
          + (f", {out_dir / 'identify.png'}" if ident is not None else ""))  # fmt: skip
    return 0


def _identified(tlog: Path, out_dir: Path) -> Identification:
    """The identification of ``tlog``, its table printed and its figure in ``out_dir/identify.png``."""
    from pvtol_mav.batch.tuning.identify import identify, plot_fit

    need("matplotlib", "plot", "pvtol-mav tune --from-log")
    ident = identify(tlog)
    print(ident.table())
    plot_fit(ident, out_dir / "identify.png")
    return ident


def _cm(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 100:.2f} cm"
