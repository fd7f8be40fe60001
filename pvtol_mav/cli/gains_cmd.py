"""``pvtol-mav gains check|design``: the chapter's constraints (2.53)-(2.57) for a gain set."""

from __future__ import annotations

import argparse
import json

from pvtol_mav.control.gains import DEFAULT_A1, DEFAULT_A2, DEFAULT_P, Gains


def add_loop_gains(p: argparse.ArgumentParser) -> None:
    """``--p``, ``--a1``, ``--a2``: the altitude loop of (2.8)-(2.10)."""
    p.add_argument(
        "--p", type=float, default=DEFAULT_P, help=f"roll saturation in (2.8), 0<p<pi/2 (default {DEFAULT_P})"
    )
    p.add_argument("--a1", type=float, default=DEFAULT_A1, help=f"altitude gain a1 of (2.10) (default {DEFAULT_A1})")
    p.add_argument("--a2", type=float, default=DEFAULT_A2, help=f"altitude gain a2 of (2.10) (default {DEFAULT_A2})")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    g = sub.add_parser("gains", help="check gains against (2.53)-(2.57), or design the smallest certified set",
                       description="The chapter's gain constraints (2.53)-(2.57) and phibar < 1/7: check a set "
                       "(gains check) or design the smallest certified one (gains design).")  # fmt: skip
    gsub = g.add_subparsers(dest="gains_command", required=True, parser_class=type(g))
    check = gsub.add_parser("check", help="each constraint with its equation number, pass or fail (exit 1 if any fail)",
                            description="Each of (2.53)-(2.57) and phibar < 1/7 for the given a, b, c, d, with its "
                            "two sides, pass or fail; exit 1 if any fails.")  # fmt: skip
    for name in ("a", "b", "c", "d"):
        check.add_argument(f"--{name}", type=float, required=True, help=f"saturation level {name} of (2.63)")
    check.add_argument("--delta", type=float, default=1e-3, help="the proof's delta > 0 (default 1e-3)")
    add_loop_gains(check)
    check.add_argument("--json", action="store_true", help="print the result as JSON")
    check.set_defaults(func=run_check)
    design = gsub.add_parser("design", help="the smallest a, b, d for c and delta (Gains.design)",
                             description="The smallest a, b, d that satisfy (2.53)-(2.57) for the given c and "
                             "delta (Gains.design), and the constraints' check.")  # fmt: skip
    design.add_argument("--c", type=float, required=True, help="saturation level c, 0 < c + 2 delta < 1/7")
    design.add_argument("--delta", type=float, default=1e-3, help="the proof's delta > 0 (default 1e-3)")
    add_loop_gains(design)
    design.add_argument("--json", action="store_true", help="print the result as JSON")
    design.set_defaults(func=run_design)


def _report(gains: Gains, delta: float, as_json: bool) -> int:
    checks = gains.check(delta)
    failed = [k.name for k in checks if not k.ok]
    if as_json:
        doc = {
            "gains": {k: getattr(gains, k) for k in ("a", "b", "c", "d", "p", "a1", "a2")},
            "delta": delta,
            "constraints": [{"name": k.name, "text": k.text, "lhs": k.lhs, "rhs": k.rhs, "ok": k.ok} for k in checks],
            "violations": failed,
            "certified": not failed,
        }
        print(json.dumps(doc, indent=2))
    else:
        print(
            f"gains: a={gains.a:.6g} b={gains.b:.6g} c={gains.c:.6g} d={gains.d:.6g} "
            f"p={gains.p:.6g} a1={gains.a1:.6g} a2={gains.a2:.6g}   delta={delta:g}"
        )
        for k in checks:
            verdict = "pass" if k.ok else "FAIL"
            print(f"  ({k.name:>10})  {k.text:<38} {k.lhs:>10.6g} {k.relation:>2} {k.rhs:<10.6g} {verdict}")
        print(
            "certified: the chapter's proof covers these gains" if not failed else f"not certified: {', '.join(failed)}"
        )
    return 0 if not failed else 1


def run_check(args: argparse.Namespace) -> int:
    gains = Gains(a=args.a, b=args.b, c=args.c, d=args.d, p=args.p, a1=args.a1, a2=args.a2)
    return _report(gains, args.delta, args.json)


def run_design(args: argparse.Namespace) -> int:
    gains = Gains.design(args.c, args.delta, p=args.p, a1=args.a1, a2=args.a2)
    return _report(gains, args.delta, args.json)
