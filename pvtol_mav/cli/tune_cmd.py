"""``pvtol-mav tune``: search the gains and L0 for the user's conditions (Optuna on Dask), check the best few in
the built-in SITL, write a configuration, a Pareto plot and a report."""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pvtol_mav.cli.common import library_logs, progress_bar
from pvtol_mav.extras import need

if TYPE_CHECKING:  # Dask and Optuna are imported only when the command runs
    from pvtol_mav.cluster import Progress
    from pvtol_mav.tuning.search import Trial


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    t = sub.add_parser("tune", help="tune the gains and L0 for a control period, estimator, noise and latency",
                       description="Search the gains (a, b, c, d, a1, a2) and L0 with Optuna on the batched "
                       "simulation (its trials as Dask tasks), fly the best few in the built-in SITL beside the "
                       "baseline, and write OUT/tuned.toml (for fly --config), OUT/pareto.png and "
                       "OUT/report.json.")  # fmt: skip
    t.add_argument("--period-ms", type=float, default=71.0, help="control period [ms] (default 71)")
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
                   help="output directory (default pvtol-tune)")  # fmt: skip
    t.add_argument("--quiet", action="store_true", help="no progress bar (default: one on a terminal)")
    t.set_defaults(func=run_tune_cmd)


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
    need("distributed", "batch", "pvtol-mav tune")
    need("optuna", "batch", "pvtol-mav tune")
    from pvtol_mav.tuning.objective import Conditions
    from pvtol_mav.tuning.search import baseline_candidate, candidate, config_toml, plot_pareto, report, run_tune

    library_logs(args.verbose)  # distributed set its own level on import
    cond = Conditions(period_s=args.period_ms / 1e3, estimator=args.estimator, noise_m=args.noise_mm / 1e3,
                      latency_s=(args.latency_ms[0] / 1e3, args.latency_ms[1] / 1e3), eps_m=args.eps_m)  # fmt: skip
    baseline = baseline_candidate(args.baseline)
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
    args.out.mkdir(parents=True, exist_ok=True)
    best = candidate(res.best.params)
    ok = [k for k, v in rep["constraints"].items() if v]
    lo, hi = args.latency_ms
    header = (f"Tuned by pvtol-mav tune: period {args.period_ms:g} ms, {args.estimator} derivative, noise "
              f"{args.noise_mm:g} mm, latency {lo:g}-{hi:g} ms, eps {args.eps_m:g} m ({len(res.trials)} trials)."
              f"\nConstraints satisfied: {', '.join(ok) or 'none'} (delta = 1e-3).")  # fmt: skip
    (args.out / "tuned.toml").write_text(config_toml(cond, best, header))
    plot_pareto(res, args.out / "pareto.png")
    (args.out / "report.json").write_text(json.dumps(rep, indent=2, default=str))
    b, s = res.baseline, res.best
    print(f"{len(res.trials)} trials in {wall:.0f} s")
    print(f"baseline: simulated hover RMS {b.scores.hover_rms_lateral_m * 100:.2f} cm, SITL "
          f"{_cm(b.sitl_hover_rms_lateral_m)}")  # fmt: skip
    print(f"tuned (trial {s.number}): simulated hover RMS {s.scores.hover_rms_lateral_m * 100:.2f} cm, SITL "
          f"{_cm(s.sitl_hover_rms_lateral_m)}; settling {s.scores.settling_s:.1f} s; max |phi| "
          f"{s.scores.max_phi_rad:.2f} rad")  # fmt: skip
    print("constraints: " + ", ".join(f"{k} {'ok' if v else 'FAIL'}" for k, v in rep["constraints"].items()))
    print(f"wrote {args.out / 'tuned.toml'}, {args.out / 'pareto.png'}, {args.out / 'report.json'}")
    return 0


def _cm(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 100:.2f} cm"
