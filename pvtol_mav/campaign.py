"""``pvtol-mav campaign``: many SITL flights in parallel processes, each with random faults drawn from a seed.

Each flight is a built-in SITL process and the offboard service (in the worker process) flying a short mission
(take-off to 1 m, hover, a 1.5 m lateral step, land) in real time sped up, with L0 = 2 m for the latency.
Faults per flight, from its seed: packet loss 0-30 % and latency 0-100 ms with jitter (both directions), a link
outage of 0-3 s, gusts, a sensor preset, a sensor dropout, and in some flights a pilot who switches to POSCTL and
then lands. A flight passes when
it ends landed and disarmed — by the mission or by a failsafe — and its true position never leaves the geofence
by more than 1 m. The table has one row per flight; the summary counts the outcomes.
"""

from __future__ import annotations

import asyncio
import json
import logging
import multiprocessing
import os
import random
import socket
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pvtol_mav.procs import start_sitl, stop_process

log = logging.getLogger(__name__)

FENCE_LATERAL_M = 4.0
FENCE_ALONG_M = 4.0
FENCE_ALT_M = 4.0
BREACH_MARGIN_M = 1.0


@dataclass
class FlightFaults:
    seed: int
    loss: float
    latency_s: float
    jitter_s: float
    outage: tuple[float, float] | None
    gust_m_s: float
    sensors: str
    dropout: tuple[float, float] | None
    pilot_switch_s: float | None

    def toml(self) -> str:
        link = f"loss = {self.loss:.3f}\nlatency_s = {self.latency_s:.3f}\njitter_s = {self.jitter_s:.3f}\n"
        lines = []
        if self.dropout:
            lines.append(f"sensor_dropouts = [[{self.dropout[0]:.2f}, {self.dropout[1]:.2f}]]")
        if self.pilot_switch_s is not None:
            t = self.pilot_switch_s
            lines.append(f"pilot_mode_switch = [[{t:.2f}, 'POSCTL'], [{t + 3:.2f}, 'AUTO.LAND']]")
        out = "\n".join(lines) + "\n[uplink]\n" + link
        out += "[downlink]\n" + link
        if self.outage:
            out += f"outages = [[{self.outage[0]:.2f}, {self.outage[1]:.2f}]]\n"
        out += f"[wind]\ngust_peak_m_s = {self.gust_m_s:.2f}\ngust_duration_s = 2.0\ngust_rate_hz = 0.3\n"
        return out


def draw_faults(seed: int) -> FlightFaults:
    r = random.Random(seed)
    return FlightFaults(
        seed=seed,
        loss=r.uniform(0.0, 0.3),
        latency_s=r.uniform(0.0, 0.1),
        jitter_s=r.uniform(0.0, 0.02),
        outage=(r.uniform(6.0, 20.0), r.uniform(0.0, 3.0)) if r.random() < 0.6 else None,
        gust_m_s=r.uniform(0.0, 3.0),
        sensors=r.choice(["mocap", "polhemus", "vision"]),
        dropout=(r.uniform(6.0, 20.0), r.uniform(0.1, 1.0)) if r.random() < 0.4 else None,
        pilot_switch_s=r.uniform(8.0, 18.0) if r.random() < 0.2 else None,
    )


@dataclass
class FlightOutcome:
    seed: int
    faults: dict[str, Any]
    passed: bool = False
    landed: bool = False
    disarmed: bool = False
    mission_ok: bool = False
    failsafes: list[str] = field(default_factory=list)
    autopilot_failsafes: list[str] = field(default_factory=list)
    max_excursion_m: float = 0.0
    breach_m: float = 0.0
    hover_rms_lateral_m: float | None = None
    wall_s: float = 0.0
    error: str = ""


def _free_udp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly_one(seed: int, speedup: float = 3.0) -> FlightOutcome:
    """One flight in this process (the SITL in a child process)."""
    from pvtol_mav.config import load_config
    from pvtol_mav.runner import fly

    logging.getLogger("pvtol_mav").setLevel(logging.ERROR)
    faults = draw_faults(seed)
    out = FlightOutcome(seed, asdict(faults))
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        ftoml = Path(tmp) / "faults.toml"
        ftoml.write_text(faults.toml())
        summary = Path(tmp) / "summary.json"
        port = _free_udp()
        sitl = start_sitl(
            ["--mavlink", f"udpout://127.0.0.1:{port}", "--speedup", str(speedup),
             "--seed", str(seed), "--faults", str(ftoml), "--sensors", faults.sensors, "--summary", str(summary),
             "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            # L0 = 2 m: with up to 100 ms of latency each way (0.2 s and more of round trip) the loops of L0 = 1 m
            # (altitude crossover ~6.5 rad/s) lose their phase margin and the thrust limit-cycles between its
            # limits; L0 = 2 m halves the bandwidth in time and keeps a margin (see README, "latency")
            cfg = load_config(None, {
                "link": {"connect": f"udpin://127.0.0.1:{port}", "autopilot": "px4", "time_scale": speedup},
                "vehicle": {"length_scale_m": 2.0},
                "mission": {"hover_s": 8.0, "step_m": 1.5, "trajectory_s": 8.0},
                "failsafe": {"fence_lateral_m": FENCE_LATERAL_M, "fence_along_m": FENCE_ALONG_M,
                             "fence_alt_m": FENCE_ALT_M},
            })  # fmt: skip
            report = asyncio.run(asyncio.wait_for(fly(cfg), 240.0))
            out.mission_ok = report.ok
            out.failsafes = [f.kind for f in report.failsafes]
            rms = report.hover_rms_lateral_m
            out.hover_rms_lateral_m = rms if rms == rms else None
            # after the service yielded to the pilot, the pilot lands: give the vehicle 20 s to do it
            time.sleep(0.5 if report.disarmed else 20.0 / speedup)
        except Exception as exc:  # a crash of the service is an outcome to report, not to hide
            out.error = repr(exc)
        finally:
            stop_process(sitl, 10.0)
        if summary.exists():
            truth = json.loads(summary.read_text())
            out.landed, out.disarmed = bool(truth["landed"]), not truth["armed"]
            out.autopilot_failsafes = truth["failsafes"]
            lat, along, up = truth["max_abs_east_m"], truth["max_abs_north_m"], truth["max_up_m"]
            out.max_excursion_m = max(lat, along)
            out.breach_m = max(0.0, lat - FENCE_LATERAL_M, along - FENCE_ALONG_M, up - FENCE_ALT_M)
        else:
            out.error = out.error or "the SITL wrote no summary"
    out.passed = out.landed and out.disarmed and out.breach_m <= BREACH_MARGIN_M and not out.error
    out.wall_s = time.monotonic() - t0
    return out


def _worker(args: tuple[int, float]) -> FlightOutcome:
    return fly_one(*args)


def run_campaign(n: int, seed: int, workers: int | None = None, speedup: float = 3.0) -> list[FlightOutcome]:
    seeds = [seed * 1000 + i for i in range(n)]
    procs = workers or os.cpu_count() or 2
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(procs) as pool:
        return list(pool.imap_unordered(_worker, [(s, speedup) for s in seeds]))


def table(rows: list[FlightOutcome]) -> str:
    head = "| seed | loss | latency ms | outage s | gust m/s | sensors | dropout | pilot | service failsafes | " \
           "autopilot failsafes | max excursion m | landed | disarmed | pass |"  # fmt: skip
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in sorted(rows, key=lambda r: r.seed):
        f = r.faults
        outage = f"{f['outage'][1]:.1f}" if f["outage"] else "-"
        dropout = f"{f['dropout'][1]:.1f}" if f["dropout"] else "-"
        pilot = "switch" if f["pilot_switch_s"] is not None else "-"
        lines.append(
            f"| {r.seed} | {f['loss']:.2f} | {f['latency_s'] * 1e3:.0f} | {outage} | {f['gust_m_s']:.1f} | "
            f"{f['sensors']} | {dropout} | {pilot} | {', '.join(r.failsafes) or '-'} | "
            f"{len(r.autopilot_failsafes)} | {r.max_excursion_m:.2f} | {r.landed} | {r.disarmed} | "
            f"{'yes' if r.passed else 'NO ' + r.error} |"
        )
    return "\n".join(lines)


def summary(rows: list[FlightOutcome]) -> dict[str, Any]:
    return {
        "flights": len(rows),
        "passed": sum(r.passed for r in rows),
        "not_landed_and_disarmed": sum(not (r.landed and r.disarmed) for r in rows),
        "geofence_breaches_over_1m": sum(r.breach_m > BREACH_MARGIN_M for r in rows),
        "errors": sum(bool(r.error) for r in rows),
        "mission_completed": sum(r.mission_ok for r in rows),
        "ended_by_failsafe": sum(bool(r.failsafes) or bool(r.autopilot_failsafes) for r in rows),
        "max_excursion_m": max((r.max_excursion_m for r in rows), default=0.0),
    }
