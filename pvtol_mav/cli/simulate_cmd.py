"""``pvtol-mav simulate``: the chapter's numerical closed loop from one initial state, with a summary."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from pvtol_mav.cli.common import progress_bar
from pvtol_mav.cli.gains_cmd import add_loop_gains
from pvtol_mav.control.estimators import ESTIMATORS
from pvtol_mav.control.gains import Gains
from pvtol_mav.control.reference import Constant, Trajectory, smooth_step
from pvtol_mav.errors import ParameterError
from pvtol_mav.extras import need
from pvtol_mav.model.units import Scaling
from pvtol_mav.sim.simulate import simulate

_DEFAULT_STATE = (2.0, 0.0, 0.0, 0.0, 0.3, 0.0)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "simulate",
        help="simulate the PVTOL (2.1) under the laws (2.8)-(2.10), (2.63); print final errors and bounds",
        description="All quantities are in the chapter's normalised units (gravity = 1) unless they say otherwise.",
    )
    p.add_argument(
        "--state", type=float, nargs=6, metavar=("X", "XD", "Y", "YD", "PHI", "PHID"), default=_DEFAULT_STATE,
        help=f"initial (x, x', y, y', phi [rad], phi') (default {' '.join(map(str, _DEFAULT_STATE))})",
    )  # fmt: skip
    p.add_argument("--x-ref", type=float, default=0.0, help="lateral target (default 0)")
    p.add_argument("--y-ref", type=float, default=1.0, help="altitude target y_d (default 1)")
    p.add_argument("--ramp", type=float, default=0.0,
                   help="reach the targets by a smooth ramp of this duration (default 0: a step)")  # fmt: skip
    p.add_argument("--c", type=float, default=0.13, help="saturation level c (default 0.13)")
    p.add_argument("--delta", type=float, default=1e-3, help="delta of the proof, for design and check (default 1e-3)")
    for name in ("a", "b", "d"):
        p.add_argument(f"--{name}", type=float,
                       help=f"saturation level {name}: give a, b, d to use tuned gains (default: designed from --c)")
    add_loop_gains(p)
    per = p.add_mutually_exclusive_group()
    per.add_argument("--period", type=float, help="controller sampling period T [normalised] (default: every dt)")
    per.add_argument("--period-ms", type=float,
                     help="sampling period [ms], scaled by --length-m (the chapter's: 71, 40; default: every dt)")
    p.add_argument("--length-m", type=float, default=1.0,
                   help="length scale L0 [m] for --period-ms and --eps-m (default 1)")  # fmt: skip
    p.add_argument("--estimator", choices=("exact", *ESTIMATORS), default="exact",
                   help="velocity estimator (default exact: the plant's own velocities)")  # fmt: skip
    p.add_argument("--noise", type=float, default=0.0,
                   help="std of the position/angle measurement noise [normalised, rad] (default 0)")  # fmt: skip
    p.add_argument("--delay", type=float, default=0.0, help="measurement delay [normalised] (default 0)")
    eps = p.add_mutually_exclusive_group()
    eps.add_argument("--eps", type=float, default=0.0, help="epsilon of the plant (2.1) [normalised] (default 0)")
    eps.add_argument("--eps-m", type=float, metavar="M",
                     help="epsilon of the plant [m], scaled by --length-m as sitl --eps-m and tune --eps-m "
                          "(default: --eps)")  # fmt: skip
    p.add_argument("--eps-model", type=float, help="epsilon the controller assumes [normalised] (default: the "
                   "plant's)")  # fmt: skip
    p.add_argument("--duration", type=float, default=100.0, help="simulated time (default 100)")
    p.add_argument("--dt", type=float, default=0.01, help="integration step (default 0.01)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--tol", type=float, default=1e-2, help="settling band (default 0.01)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw x, y, phi and u1, u2 against time (default: none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar (default: one on a terminal)")
    p.set_defaults(func=run)


def gains_from_args(args: argparse.Namespace) -> tuple[Gains, bool]:
    """Tuned gains when ``--a --b --d`` are all given, else ``Gains.design(--c, --delta)``; and whether tuned."""
    given = [getattr(args, n) is not None for n in ("a", "b", "d")]
    if any(given) and not all(given):
        raise ParameterError("give all of --a, --b, --d (tuned gains) or none of them (designed from --c)")
    if all(given):
        return Gains(a=args.a, b=args.b, c=args.c, d=args.d, p=args.p, a1=args.a1, a2=args.a2), True
    return Gains.design(args.c, args.delta, p=args.p, a1=args.a1, a2=args.a2), False


def run(args: argparse.Namespace) -> int:
    if args.plot:
        need("matplotlib", "plot", "simulate --plot")  # before the work, not after it
    gains, tuned = gains_from_args(args)
    period = args.period
    if args.period_ms is not None:
        period = float(Scaling(args.length_m).time_to_norm(args.period_ms / 1000.0))
    x0, y0 = args.state[0], args.state[2]
    if args.ramp > 0.0:
        reference = Trajectory(smooth_step(x0, args.x_ref, 0.0, args.ramp), smooth_step(y0, args.y_ref, 0.0, args.ramp))
    else:
        reference = Trajectory(Constant(args.x_ref), Constant(args.y_ref))
    eps = args.eps if args.eps_m is None else args.eps_m / args.length_m  # [m] over L0, as tune does
    bar = progress_bar(args.duration, "simulated", quiet=args.quiet, unit="t",
                       bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} [{elapsed}<{remaining}]")  # fmt: skip

    def advanced(t: float) -> None:
        bar.update(t - bar.n)

    try:
        result = simulate(
            args.state, gains, duration=args.duration, dt=args.dt, period=period, reference=reference,
            estimator=args.estimator, noise_std=args.noise, delay=args.delay, eps=eps, eps_model=args.eps_model,
            seed=args.seed, progress=advanced,
        )  # fmt: skip
    finally:
        bar.close()
    summary: dict[str, Any] = result.summary(args.tol)
    violations = gains.violations(args.delta)
    summary["gains"] = {k: getattr(gains, k) for k in ("a", "b", "c", "d", "p", "a1", "a2")}
    summary["certified"] = not violations
    summary["violations"] = violations
    summary["estimator"] = args.estimator
    ok = all(math.isfinite(summary[k]) for k in ("final_error_x", "final_error_y"))
    if args.plot:
        from pvtol_mav.figures import plot_simulation

        plot_simulation(result, args.plot, title=f"PVTOL, T={result.period:.3g}, estimator {args.estimator}")
        summary["plot"] = args.plot
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        label = "tuned" if tuned or violations else "certified"
        print(f"gains ({label}): a={gains.a:.4g} b={gains.b:.4g} c={gains.c:.4g} d={gains.d:.4g} "
              f"p={gains.p:.4g} a1={gains.a1:.4g} a2={gains.a2:.4g}")  # fmt: skip
        if violations:
            print(f"  outside the chapter's proof: {', '.join(violations)}")
        print(f"period T = {result.period:.4g}, dt = {result.dt:.4g}, duration = {summary['duration']:.4g}")
        print(f"final error x      {summary['final_error_x']: .3e}")
        print(f"final error y      {summary['final_error_y']: .3e}")
        print(f"final phi [rad]    {summary['final_phi_rad']: .3e}")
        print(f"settling time      {summary['settling_time']:.4g}  (band {args.tol:g})")
        print(f"max |u2|           {summary['max_abs_u2']:.4g}  (a = {gains.a:.4g})")
        print(f"max |phi| [rad]    {summary['max_abs_phi_rad']:.4g}")
        if args.plot:
            print(f"figure: {args.plot}")
    return 0 if ok else 1
