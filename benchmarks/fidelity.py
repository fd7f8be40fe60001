"""Fidelity of the built-in SITL: the same scripted probe (``benchmarks.fidelity_probe``) on the built-in flavour
and on the real SITL, side by side, with the differences and a verdict against issue 10's goal (every figure
within 20 % of the real SITL's, or within 0.5 s for times).

    python -m benchmarks.fidelity [ardupilot] [px4] [--speedup S] [--builtin-speedup S] [--sitl-arg=ARG ...]
                                  [--service] [--real-boots N] [--builtin-boots M]

The built-in runs with the sensor and ground models that match each real SITL (``BUILTIN_ARGS``, the flavours'
defaults said explicitly: ArduPilot's ``ekf3`` estimate and its SITL's held ground, PX4 SIH's ``gps`` estimate)
unless ``--no-matching-models`` (a motion-capture estimate, a plain ground); ``--sitl-arg``s come after them.

The real SITLs' figures vary from boot to boot (PX4 SIH's roll overshoot 8-15 %: docs/fidelity.md).
``--real-boots N`` flies N cold boots of the real SITL (``--builtin-boots M``: M of the built-in, seeds 0..M-1) and
judges the built-in's median against the real median and range: a figure passes when it is within the goal of the
real median or within the real boots' range (N > 1).

``--service`` also flies the service's own mission (``pvtol_mav.runner.fly``, default configuration; on PX4 the
velocities from the positions, as ``tests/real_sitl`` flies SIH) on both, and compares its figures against the
issue's goal for them: the built-in's within a factor 1.5 of the real one's.

The real SITLs come from ``benchmarks.real_sitl`` (``PVTOL_ARDUCOPTER``, ``PVTOL_PX4_BUILD``; default parameters,
cold boot); PX4 runs hold the machine's PX4 lock. The built-in SITL runs with its defaults plus ``--sitl-arg``s.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import logging
import math
import shutil
import socket
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from benchmarks.common import markdown_table
from benchmarks.fidelity_probe import Probe, ProbeResult
from benchmarks.native_flights import px4_lock
from benchmarks.real_sitl import PX4_SIH_RANGE_AID_OFF, arducopter, px4_build, px4_sih
from pvtol_mav.procs import sitl_link, start_sitl, stop_process
from sitl.cli import MATCHING_SENSORS, matching_models

log = logging.getLogger(__name__)

# figure -> (what it is, absolute tolerance beside the relative 20 %: 0.5 s for times, else none)
FIGURES: dict[str, tuple[str, float]] = {
    "boot_to_ready_s": ("boot to ready (arming accepted) [s]", 0.5),
    "first_local_position_s": ("first LOCAL_POSITION_NED [s]", 0.5),
    "liftoff_delay_s": ("lift-off delay after the first climb demand [s]", 0.5),
    "climb_rate_m_s": ("climb rate at thrust 0.7 [m/s]", 0.0),
    "hover_collective": ("hover collective (VFR_HUD throttle)", 0.0),
    "roll_rise_s": ("roll step 10°: rise time 10-90 % [s]", 0.0),
    "roll_overshoot_pct": ("roll step 10°: overshoot [%]", 2.0),
}
RELATIVE = 0.2
SERVICE_FIGURES = {
    "hover_rms_lateral_m": "service: hover RMS lateral [m]",
    "hover_rms_altitude_m": "service: hover RMS altitude [m]",
    "takeoff_overshoot_m": "service: take-off overshoot [m]",
    "step_settling_time_s": "service: 2 m step settling [s]",
}
SERVICE_FACTOR = 1.5
# the built-in's models that match each real SITL: ArduCopter's EKF3 estimate (sitl.sensors "ekf3": a wandering
# position error of 0.5 cm, its attitude bias) and its SITL's ground, which holds the vehicle until it rises at
# 1.2 m/s (SIM_Aircraft::update_dynamics: on_ground within 1 mm, at 1200 Hz); PX4 SIH's GPS-aided EKF2 estimate
# (sitl.sensors "gps": its position and height wander, its attitude integrating SIH's gyro noise). These are the
# flavours' defaults on their quads (sitl.cli), said explicitly so that the report shows them.
BUILTIN_ARGS: dict[str, list[str]] = {
    flavour: ["--sensors", preset, "--ground-release", f"{release:g}"]
    for flavour, (preset, release) in ((f, matching_models(f)) for f in MATCHING_SENSORS)
}
OWN_MODELS = ["--sensors", "mocap", "--ground-release", "0"]  # --no-matching-models: a motion-capture estimate
SERVICE_SECTIONS: dict[str, dict[str, dict[str, Any]]] = {
    "px4": {"control": {"estimator": "filtered"}},
    "ardupilot": {},
}


def _free_arducopter_instance(first: int = 20, last: int = 60) -> int:
    """An ArduCopter SITL instance number whose TCP port (5760 + 10 N) nobody listens on."""
    for n in range(first, last):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            if s.connect_ex(("127.0.0.1", 5760 + 10 * n)) != 0:
                return n
    raise RuntimeError("no free ArduCopter SITL instance")


@contextlib.contextmanager
def builtin(autopilot: str, speedup: float, sitl_args: list[str]) -> Iterator[str]:
    """The built-in SITL as a child process; yields the URL to connect to."""
    url, connect = sitl_link(autopilot)
    proc = start_sitl(["--autopilot", autopilot, "--connect", url, "--speedup", f"{speedup:g}", "-q", *sitl_args])
    try:
        yield connect
    finally:
        stop_process(proc)


@contextlib.contextmanager
def real(autopilot: str, speedup: float, ulog_dir: str = "", tag: str = "") -> Iterator[str]:
    """The real SITL from a cold boot; yields the URL to connect to. PX4: its ulogs are copied to ``ulog_dir`` (if
    given) as ``tag-NAME.ulg`` when the flight is over."""
    if autopilot == "ardupilot":
        with arducopter(speedup, instance=_free_arducopter_instance()) as s:
            yield s.connect
    else:
        # the range aid off, as the built-in's PX4 default estimate ("gps") models it (px4-stock: PX4's default)
        with px4_lock(), px4_sih(speedup, params=PX4_SIH_RANGE_AID_OFF) as s:
            try:
                yield s.connect
            finally:
                if ulog_dir:
                    time.sleep(2.0)  # the logger closes the file at the disarming
                    Path(ulog_dir).mkdir(parents=True, exist_ok=True)
                    for f in (s.workdir / "log").rglob("*.ulg"):
                        shutil.copy(f, Path(ulog_dir) / f"{tag}-{f.name}")


def probe(target: contextlib.AbstractContextManager[str], autopilot: str, speedup: float) -> ProbeResult:
    build = px4_build()
    events = str(build / "events" / "all_events.json.xz") if build is not None and autopilot == "px4" else ""
    with target as connect:
        return asyncio.run(Probe(connect, autopilot, speedup, events=events if Path(events).is_file() else "").run())


def service(target: contextlib.AbstractContextManager[str], autopilot: str, speedup: float) -> dict[str, Any]:
    """The service's mission on ``target``: its report's figures, ``ok`` and ``reason``."""
    from pvtol_mav.config import load_config
    from pvtol_mav.runner import fly

    with target as connect:
        link = {"connect": connect, "autopilot": autopilot, "time_scale": speedup}
        cfg = load_config(None, {"link": link, **SERVICE_SECTIONS[autopilot]})
        r = asyncio.run(asyncio.wait_for(fly(cfg), 900.0))
    out: dict[str, Any] = {k: _finite(getattr(r, k)) for k in SERVICE_FIGURES}
    return {**out, "ok": r.ok, "reason": r.reason, "off_reference_share": _finite(r.off_reference_share)}


def _finite(v: float) -> float | None:
    return round(v, 4) if math.isfinite(v) else None


def spread(values: list[float | None]) -> dict[str, float | int | None]:
    """The median, range and count of the boots' values of one figure (None where a boot did not get that far)."""
    vs = sorted(v for v in values if v is not None)
    if not vs:
        return {"median": None, "min": None, "max": None, "n": 0}
    return {"median": round(statistics.median(vs), 4), "min": vs[0], "max": vs[-1], "n": len(vs)}


def _judge(key: str, what: str, b: list[float | None], r: list[float | None], ok_median: Any) -> dict[str, Any]:
    """One row: the built-in's median against the real median (``ok_median(bv, rv)``) or, with several real
    boots, the real boots' range."""
    bs, rs = spread(b), spread(r)
    bv, rv = bs["median"], rs["median"]
    if bv is None or rv is None:
        return {"figure": key, "what": what, "builtin": bv, "real": rv, "diff": None, "ok": None,
                "builtin_spread": bs, "real_spread": rs}  # fmt: skip
    ok = bool(ok_median(bv, rv)) or (rs["n"] > 1 and rs["min"] <= bv <= rs["max"])  # type: ignore[operator]
    diff = round(bv - rv, 4)
    return {"figure": key, "what": what, "builtin": bv, "real": rv, "diff": diff, "ok": ok,
            "builtin_spread": bs, "real_spread": rs}  # fmt: skip


def compare_service(
    b: dict[str, Any] | list[dict[str, Any]], r: dict[str, Any] | list[dict[str, Any]]
) -> list[dict[str, Any]]:
    bl, rl = (b if isinstance(b, list) else [b]), (r if isinstance(r, list) else [r])
    return [_judge(key, what, [x.get(key) for x in bl], [x.get(key) for x in rl],
                   lambda bv, rv: rv / SERVICE_FACTOR <= bv <= rv * SERVICE_FACTOR)
            for key, what in SERVICE_FIGURES.items()]  # fmt: skip


def within(builtin_value: float | None, real_value: float | None, abs_tol: float) -> bool | None:
    """The goal: within 20 % of the real value, or within ``abs_tol``; None when either is missing."""
    if builtin_value is None or real_value is None:
        return None
    return abs(builtin_value - real_value) <= max(RELATIVE * abs(real_value), abs_tol)


def compare(b: ProbeResult | list[ProbeResult], r: ProbeResult | list[ProbeResult]) -> list[dict[str, Any]]:
    bl, rl = (b if isinstance(b, list) else [b]), (r if isinstance(r, list) else [r])
    return [_judge(key, what, [getattr(x, key) for x in bl], [getattr(x, key) for x in rl],
                   lambda bv, rv, tol=tol: within(bv, rv, tol))
            for key, (what, tol) in FIGURES.items()]  # fmt: skip


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "pass" if v else "**fail**"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _timeline(res: ProbeResult) -> str:
    flags = ", ".join(f"0x{f:x} @ {t:.1f}" for t, f in res.flags[:8])
    texts = "; ".join(f"{t:.1f}: {x}" for t, x in res.texts[:10])
    refusals = "; ".join(f"{t:.1f}: {x}" for t, x in res.refusals[:4]) + (
        f" (+{len(res.refusals) - 4} more)" if len(res.refusals) > 4 else ""
    )
    resets = ", ".join(f"{j:g} m @ {t:.1f}" for t, j in res.resets) or "none"
    return (f"flags {flags or 'none'}\n  texts {texts or 'none'}\n  refusals {refusals or 'none'}\n"
            f"  position resets {resets}" + (f"\n  stopped: {res.stopped}" if res.stopped else ""))  # fmt: skip


def _cell(x: dict[str, Any], side: str) -> str:
    sp = x[f"{side}_spread"]
    v = _fmt(x[side])
    return v if sp["n"] <= 1 else f"{v} ({_fmt(sp['min'])} to {_fmt(sp['max'])}, {sp['n']})"


def report(autopilot: str, b: list[ProbeResult], r: list[ProbeResult],
           service_rows: list[dict[str, Any]] | None = None) -> str:  # fmt: skip
    rows = compare(b, r)
    several = len(b) > 1 or len(r) > 1
    goal = "goal (20 % or 0.5 s; service: x1.5" + ("; or in the real range)" if several else ")")
    side = " (median (range, boots))" if several else ""
    table = markdown_table(
        ["figure", f"built-in{side}", f"real {autopilot}{side}", "built-in - real", goal],
        [[x["what"], _cell(x, "builtin"), _cell(x, "real"), _fmt(x["diff"]), _fmt(x["ok"])]
         for x in rows + (service_rows or [])],
    )  # fmt: skip
    return f"### {autopilot}\n\n{table}\n\nbuilt-in: {_timeline(b[0])}\n\nreal: {_timeline(r[0])}\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("autopilots", nargs="*", choices=["ardupilot", "px4"], default=["ardupilot", "px4"])
    ap.add_argument("--speedup", type=float, default=1.0, help="the real SITLs' speed-up (default 1)")
    ap.add_argument("--builtin-speedup", type=float, default=2.0, help="the built-in SITL's (default 2)")
    ap.add_argument("--sitl-arg", action="append", default=[], metavar="ARG", help="extra built-in SITL argument")
    ap.add_argument(
        "--no-matching-models",
        action="store_true",
        help="the built-in with a motion-capture estimate and a plain ground, not the models matching each real "
        "SITL (BUILTIN_ARGS, the flavours' defaults)",
    )
    ap.add_argument("--service", action="store_true", help="also fly the service's mission on both")
    ap.add_argument(
        "--real-boots",
        type=int,
        default=1,
        metavar="N",
        help="cold boots of the real SITL (default 1); N > 1: judged against their median or range",
    )
    ap.add_argument(
        "--builtin-boots",
        type=int,
        default=1,
        metavar="M",
        help="boots of the built-in, seeds 0..M-1 (default 1); its median is judged",
    )
    ap.add_argument("--ulog-dir", default="", metavar="DIR", help="PX4: keep each real boot's ulogs here")
    ap.add_argument("--json", metavar="FILE", help="also write both probes' results here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(asctime)s %(message)s")
    out: dict[str, Any] = {}
    for autopilot in args.autopilots:
        sitl_args = (OWN_MODELS if args.no_matching_models else BUILTIN_ARGS[autopilot]) + args.sitl_arg
        seeded = [[*sitl_args, "--seed", str(i)] if args.builtin_boots > 1 else sitl_args
                  for i in range(args.builtin_boots)]  # fmt: skip
        b = [probe(builtin(autopilot, args.builtin_speedup, a), autopilot, args.builtin_speedup) for a in seeded]
        r = [probe(real(autopilot, args.speedup, args.ulog_dir, f"probe{i}"), autopilot, args.speedup)
             for i in range(args.real_boots)]  # fmt: skip
        out[autopilot] = {"builtin": [dataclasses.asdict(x) for x in b], "real": [dataclasses.asdict(x) for x in r],
                          "rows": compare(b, r), "builtin_args": sitl_args}  # fmt: skip
        service_rows = None
        if args.service:
            bs = [service(builtin(autopilot, args.builtin_speedup, a), autopilot, args.builtin_speedup) for a in seeded]
            rs = [service(real(autopilot, args.speedup, args.ulog_dir, f"service{i}"), autopilot, args.speedup)
                  for i in range(args.real_boots)]  # fmt: skip
            service_rows = compare_service(bs, rs)
            out[autopilot].update(service_builtin=bs, service_real=rs, service_rows=service_rows)
        print(report(autopilot, b, r, service_rows), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
