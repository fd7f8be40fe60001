"""``pvtol-mav tune``: Optuna searches the gains (a, b, c, d, a1, a2) and L0 on the batched simulation, its trials
evaluated in parallel as Dask tasks (ask a batch, tell each result as it finishes); the best few are then flown
in the built-in SITL (lockstep) beside the current gains, and the one with the best hover there is written as a
TOML configuration ready for ``fly --config``, with a Pareto plot and a report of the chapter's constraints."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pvtol_mav.batch.cluster import Progress, connect, run_tasks
from pvtol_mav.batch.tuning.objective import Candidate, Conditions, Scores, evaluate
from pvtol_mav.control import Gains

log = logging.getLogger(__name__)

SAMPLERS = ("tpe", "cmaes")
DELTA = 1e-3  # the chapter's delta for the constraint report
# the gains to beat when no --baseline is given: section 2.4.1's, as examples/chapter-71ms.toml has them (a test
# holds the two equal); in code, so that an installed `pvtol-mav tune` needs no file from the repository
CHAPTER_71MS: dict[str, dict[str, Any]] = {
    "control": {"period_s": 0.071, "estimator": "backward"},
    "gains": {"a": 1.2, "b": 0.6, "c": 0.3, "d": 0.15, "a1": 1.6, "a2": 0.64, "tuned": True},
}


@dataclass
class Trial:
    number: int
    params: dict[str, float]
    scores: Scores
    sitl_hover_rms_lateral_m: float | None = None


@dataclass
class TuneResult:
    trials: list[Trial]
    baseline: Trial
    best: Trial
    verified: list[Trial] = field(default_factory=list)


def candidate(params: Mapping[str, float]) -> Candidate:
    """The search's parameters as gains: ``b``, ``c``, ``d`` as fractions of the level above (nested saturations
    shrink inwards) and ``L0``."""
    a = params["a"]
    b = a * params["b_frac"]
    c = b * params["c_frac"]
    d = c * params["d_frac"]
    return Candidate(Gains(a=a, b=b, c=c, d=d, a1=params["a1"], a2=params["a2"]), params["L0"])


def baseline_candidate(path: Path | None = None) -> Candidate:
    """The gains and L0 of the configuration at ``path``; the chapter's 71 ms set (``CHAPTER_71MS``) without."""
    from pvtol_mav.config import load_config

    cfg = load_config(path, {}) if path is not None else load_config(None, CHAPTER_71MS)
    return Candidate(cfg.flight.control.gains, cfg.flight.vehicle.length_scale_m)


def params_of(cand: Candidate) -> dict[str, float]:
    g = cand.gains
    return {"a": g.a, "b_frac": g.b / g.a, "c_frac": g.c / g.b, "d_frac": g.d / g.c, "a1": g.a1, "a2": g.a2,
            "L0": cand.length_m}  # fmt: skip


def _score(params: dict[str, float], cond: Conditions, n: int) -> Scores:
    return evaluate(candidate(params), cond, n)


def search(
    cond: Conditions,
    baseline: Candidate,
    *,
    trials: int,
    sampler: str = "tpe",
    seed: int = 0,
    n: int = 256,
    client: Any,
    on_trial: Callable[[Trial], None] | None = None,
    optuna_verbosity: int = logging.WARNING,
) -> TuneResult:
    """``trials`` Optuna trials in batches of the cluster's size; the baseline is enqueued as trial 0. With
    ``cond.altitude_gains``, a1 and a2 are those in every trial, not searched."""
    import optuna

    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    optuna.logging.set_verbosity(optuna_verbosity)
    samp = optuna.samplers.TPESampler(seed=seed) if sampler == "tpe" else optuna.samplers.CmaEsSampler(seed=seed)
    study = optuna.create_study(direction="minimize", sampler=samp)
    held = {} if cond.altitude_gains is None else dict(zip(("a1", "a2"), cond.altitude_gains, strict=True))
    study.enqueue_trial({k: v for k, v in params_of(baseline).items() if k not in held})
    dists: dict[str, optuna.distributions.BaseDistribution] = {
        "a": optuna.distributions.FloatDistribution(0.3, 4.0, log=True),
        "b_frac": optuna.distributions.FloatDistribution(0.1, 0.95),
        "c_frac": optuna.distributions.FloatDistribution(0.1, 0.95),
        "d_frac": optuna.distributions.FloatDistribution(0.1, 0.95),
        "a1": optuna.distributions.FloatDistribution(0.3, 5.0, log=True),
        "a2": optuna.distributions.FloatDistribution(0.1, 5.0, log=True),
        "L0": optuna.distributions.FloatDistribution(0.3, 4.0, log=True),
    }
    for k in held:
        del dists[k]
    batch = max(1, 2 * len(client.scheduler_info().get("workers", {})))
    done: list[Trial] = []
    while len(done) < trials:
        asked = [study.ask(dists) for _ in range(min(batch, trials - len(done)))]
        by_number = {t.number: t for t in asked}
        params = {k: {**t.params, **held} for k, t in by_number.items()}

        def task_args(k: int, p: dict[int, dict[str, float]] = params) -> tuple[Any, ...]:
            return (p[k], cond, n)

        for r in run_tasks(client, _score, list(params), task_args, name="trial"):
            t = by_number[r.item]
            if r.error:
                study.tell(t, state=optuna.trial.TrialState.FAIL)
                continue
            scores: Scores = r.value
            study.tell(t, scores.objective)
            done.append(Trial(t.number, params[t.number], scores))
            if on_trial is not None:
                on_trial(done[-1])
    done.sort(key=lambda t: t.number)
    base = next((t for t in done if t.number == 0), None)
    if base is None:
        first = {**params_of(baseline), **held}
        base = Trial(0, first, evaluate(candidate(first), cond, n))
    best = min(done, key=lambda t: t.scores.objective)
    return TuneResult(done, base, best)


def pareto(trials: list[Trial]) -> list[Trial]:
    """The trials no other beats on both hover RMS (lateral) and settling time."""
    ok = [t for t in trials if t.scores.objective < 10.0]
    return [t for t in ok if not any(
        o.scores.hover_rms_lateral_m <= t.scores.hover_rms_lateral_m and o.scores.settling_s <= t.scores.settling_s
        and (o.scores.hover_rms_lateral_m, o.scores.settling_s) != (t.scores.hover_rms_lateral_m, t.scores.settling_s)
        for o in ok)]  # fmt: skip


def plot_pareto(result: TuneResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [t for t in result.trials if t.scores.objective < 10.0]
    front = sorted(pareto(result.trials), key=lambda t: t.scores.hover_rms_lateral_m)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.scatter([t.scores.hover_rms_lateral_m * 100 for t in ok], [min(t.scores.settling_s, 60) for t in ok], s=10,
               c="0.7", label="trials")  # fmt: skip
    ax.plot([t.scores.hover_rms_lateral_m * 100 for t in front], [min(t.scores.settling_s, 60) for t in front], "o-",
            c="C0", ms=4, label="Pareto front")  # fmt: skip
    for t, name, colour in ((result.baseline, "current gains", "C3"), (result.best, "chosen", "C2")):
        ax.scatter([t.scores.hover_rms_lateral_m * 100], [min(t.scores.settling_s, 60)], s=60, c=colour, marker="*",
                   label=name, zorder=3)  # fmt: skip
    ax.set_xlabel("hover RMS, lateral [cm] (worst over the latency range)")
    ax.set_ylabel("step settling time, 5 cm band [s]")
    ax.set_title("Gain tuning on the batched simulation")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def constraints(g: Gains) -> dict[str, bool]:
    """Each of (2.53)-(2.57) and phibar < 1/7 for ``DELTA``: True when satisfied."""
    failed = set(g.violations(DELTA))
    return {name: name not in failed for name in ("2.53", "2.54", "2.55", "2.56", "2.57", "phibar<1/7")}


def config_toml(cond: Conditions, cand: Candidate, header: str) -> str:
    """A configuration for ``pvtol-mav fly --config`` (the chapter-71ms example's mission)."""
    g = cand.gains
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [
        "[control]", f"period_s = {cond.period_s:.4f}", f'estimator = "{cond.estimator}"', "",
        "[vehicle]", f"length_scale_m = {cand.length_m:.4f}", "",
        "[mission]", "takeoff_alt_m = 0.20", "takeoff_ramp_s = 3.0", "hover_s = 20.0", 'trajectory = "none"',
        "land_ramp_s = 3.0", "",
        "[gains]", f"a = {g.a:.4f}", f"b = {g.b:.4f}", f"c = {g.c:.4f}", f"d = {g.d:.4f}", f"a1 = {g.a1:.4f}",
        f"a2 = {g.a2:.4f}", "tuned = true",
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


def sitl_overrides(cond: Conditions, cand: Candidate) -> dict[str, dict[str, Any]]:
    g = cand.gains
    return {
        "control": {"period_s": cond.period_s, "estimator": cond.estimator},
        "vehicle": {"length_scale_m": cand.length_m},
        "mission": {"takeoff_alt_m": 0.2, "takeoff_ramp_s": 3.0, "hover_s": 20.0, "trajectory": "none",
                    "land_ramp_s": 3.0},
        "gains": {"a": g.a, "b": g.b, "c": g.c, "d": g.d, "a1": g.a1, "a2": g.a2, "tuned": True},
    }  # fmt: skip


def sitl_hover_rms(params: dict[str, float], cond: Conditions, seed: int) -> float:
    """The hover RMS (lateral) [m] of one lockstep flight of the built-in SITL with these gains (polhemus
    sensors, the latency range's middle each way, the conditions' inner loop and hover thrust when given); NaN
    when the flight failed."""
    from pvtol_mav.batch.sitl_flight import fly_in_sitl

    lat = 0.5 * sum(cond.latency_s)
    args = ["--sensors", "polhemus", "--latency-ms", f"{lat * 1e3:.1f}"]
    if cond.inner_att_p is not None:
        args += ["--inner-att-p", f"{cond.inner_att_p:.3f}"]
    if cond.hover_thrust is not None:
        args += ["--hover-thrust", f"{cond.hover_thrust:.3f}"]
    flight = fly_in_sitl(sitl_overrides(cond, candidate(params)), seed=seed, sitl_args=args)
    rep = flight.report
    if rep is None or not rep.disarmed or rep.failsafes:
        return math.nan
    return float(rep.hover_rms_lateral_m)


def verify(result: TuneResult, cond: Conditions, client: Any, k: int = 3, flights: int = 2,
           progress: Callable[[Progress], None] | None = None) -> None:  # fmt: skip
    """Fly the baseline and the ``k`` best trials ``flights`` times each in the SITL; ``best`` becomes the one
    with the lowest median hover RMS there (the baseline stays out of the choice)."""
    import statistics

    top = sorted(result.trials, key=lambda t: t.scores.objective)
    chosen = [t for t in top if t.number != 0][:k]
    todo = [(t.number, s) for t in [result.baseline, *chosen] for s in range(flights)]
    by_number = {t.number: t for t in [result.baseline, *chosen]}
    got: dict[int, list[float]] = {n: [] for n in by_number}
    for r in run_tasks(client, sitl_hover_rms, todo, lambda it: (by_number[it[0]].params, cond, 100 + it[1]),
                       name="verify", progress=progress):  # fmt: skip
        got[r.item[0]].append(math.nan if r.error else float(r.value))
    for number, values in got.items():
        ok = [v for v in values if math.isfinite(v)]
        by_number[number].sitl_hover_rms_lateral_m = statistics.median(ok) if len(ok) == len(values) else None
    result.verified = chosen
    flown = [t for t in chosen if t.sitl_hover_rms_lateral_m is not None]
    if flown:
        result.best = min(flown, key=lambda t: t.sitl_hover_rms_lateral_m or math.inf)


def run_tune(
    cond: Conditions,
    baseline: Candidate,
    *,
    trials: int,
    sampler: str,
    seed: int,
    n: int,
    verify_k: int,
    scheduler: str | None,
    workers: int | None,
    on_trial: Callable[[Trial], None] | None = None,
    on_verify: Callable[[Progress], None] | None = None,
    optuna_verbosity: int = logging.WARNING,
) -> TuneResult:
    """``search`` then ``verify`` on one cluster; ``on_trial`` after each trial, ``on_verify`` with the SITL
    flights' progress."""
    with connect(scheduler, workers) as client:
        result = search(cond, baseline, trials=trials, sampler=sampler, seed=seed, n=n, client=client,
                        on_trial=on_trial, optuna_verbosity=optuna_verbosity)  # fmt: skip
        if verify_k > 0:
            verify(result, cond, client, verify_k, progress=on_verify)
    return result


def report(result: TuneResult, cond: Conditions) -> dict[str, Any]:
    best, base = result.best, result.baseline
    cb = candidate(best.params)
    out: dict[str, Any] = {
        "conditions": asdict(cond),
        "trials": len(result.trials),
        "best": {"trial": best.number, "gains": asdict(cb.gains), "length_scale_m": cb.length_m,
                 "scores": asdict(best.scores), "sitl_hover_rms_lateral_m": best.sitl_hover_rms_lateral_m},
        "baseline": {"gains": asdict(candidate(base.params).gains), "length_scale_m": candidate(base.params).length_m,
                     "scores": asdict(base.scores), "sitl_hover_rms_lateral_m": base.sitl_hover_rms_lateral_m},
        "constraints": constraints(cb.gains),
        "pareto": [{"trial": t.number, "hover_rms_lateral_m": t.scores.hover_rms_lateral_m,
                    "settling_s": t.scores.settling_s} for t in pareto(result.trials)],
    }  # fmt: skip
    b, s = base.sitl_hover_rms_lateral_m, best.sitl_hover_rms_lateral_m
    if b and s:
        out["sitl_hover_improvement"] = 1.0 - s / b
    return out
