"""``pvtol-mav campaign``: many SITL flights as Dask tasks, each with random faults drawn from a seed.

Each flight is a built-in SITL process and the offboard service (in the worker process) flying a short mission
(take-off to 1 m, hover, a 1.5 m lateral step, land), with the gain schedule's set for the link measured (or
fixed gains at L0 = 2 m): in real time sped up, or in
lockstep (simulated time: the SITL advances a frame per setpoint, the service runs on vehicle time). Faults per
flight, from its seed: packet loss 0-30 % and latency 0-100 ms with jitter (both directions), a link outage of
0-3 s, gusts, a sensor preset, a sensor dropout, and in some flights a pilot who switches to POSCTL and then
lands. Verdicts: ``not_flown`` when the vehicle never left the ground (its true height, the SITL's, never passed
``FLOWN_HEIGHT_M``); ``pass`` when it flew and ended landed and disarmed — by the mission or by a failsafe — with
its true position never more than 1 m outside the geofence; ``fail`` otherwise. The table has one row per flight
(sorted by seed); the summary counts the verdicts and outcomes and holds nothing of the wall clock, so the same
seed gives the same summary whatever runs it.
"""

from __future__ import annotations

import logging
import random
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pvtol_mav.batch.cluster import Progress, TaskResult, connect, run_tasks
from pvtol_mav.batch.sitl_flight import fly_in_sitl

log = logging.getLogger(__name__)

FENCE_LATERAL_M = 4.0
FENCE_ALONG_M = 4.0
FENCE_ALT_M = 4.0
BREACH_MARGIN_M = 1.0
FLOWN_HEIGHT_M = 0.1  # the true height a flight must pass to count as flown (lift-off is detected at 4 cm)
VERDICTS = ("pass", "fail", "not_flown")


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
    """The faults of flight ``seed``. Outages, dropouts and pilot switches fall in flight, at 20-30 s of vehicle
    time: the set-up over a lossy link and the readiness wait put the lift-off at 6-16 s, and the mission lasts
    24 s from there."""
    r = random.Random(seed)
    return FlightFaults(
        seed=seed,
        loss=r.uniform(0.0, 0.3),
        latency_s=r.uniform(0.0, 0.1),
        jitter_s=r.uniform(0.0, 0.02),
        outage=(r.uniform(20.0, 30.0), r.uniform(0.0, 3.0)) if r.random() < 0.6 else None,
        gust_m_s=r.uniform(0.0, 3.0),
        sensors=r.choice(["mocap", "polhemus", "vision"]),
        dropout=(r.uniform(20.0, 30.0), r.uniform(0.1, 1.0)) if r.random() < 0.4 else None,
        pilot_switch_s=r.uniform(20.0, 30.0) if r.random() < 0.2 else None,
    )


@dataclass
class FlightOutcome:
    seed: int
    faults: dict[str, Any]
    verdict: str = "fail"
    passed: bool = False
    landed: bool = False
    disarmed: bool = False
    mission_ok: bool = False
    failsafes: list[str] = field(default_factory=list)
    autopilot_failsafes: list[str] = field(default_factory=list)
    max_excursion_m: float = 0.0
    breach_m: float = 0.0
    max_up_m: float = 0.0
    hover_rms_lateral_m: float | None = None
    reason: str = ""  # the service's reason when the mission did not complete
    gain_set: str = ""  # the gain schedule's set at the end ("" with fixed gains) ...
    gain_switches: int = 0  # ... and how many times it changed (at arming included)
    rtt_vehicle_ms: float | None = None  # the round trip measured on the vehicle's clock (median)
    wall_s: float = 0.0
    attempts: int = 1  # > 1: a worker died running it and it ran again
    error: str = ""


GAINS = ("scheduled", "fixed")


def fly_one(seed: int, speedup: float = 3.0, lockstep: bool = True, gains: str = "scheduled") -> FlightOutcome:
    """One flight in this process (the SITL in a child process): in lockstep (simulated time, the service on
    vehicle time), or in real time sped up ``speedup`` times. ``gains``: ``scheduled``, the gain schedule on (the
    set for the link measured, offboard/schedule.py); ``fixed``, the default gains at L0 = 2 m throughout."""
    faults = draw_faults(seed)
    out = FlightOutcome(seed, asdict(faults))
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        ftoml = Path(tmp) / "faults.toml"
        ftoml.write_text(faults.toml())
        # scheduled: the set for the round trip and loss each flight measures (docs/guide/schedule.md); fixed: L0 =
        # 2 m throughout, the margin the campaign flew with before (docs/guide/flight.md, "Latency and L0")
        own: dict[str, dict[str, Any]] = {"control": {"gain_schedule": "on"}}  # the set for the link measured
        if gains == "fixed":
            own = {"vehicle": {"length_scale_m": 2.0}, "control": {"gain_schedule": "off"}}
        flight = fly_in_sitl({
            **own,
            "mission": {"hover_s": 8.0, "step_m": 1.5, "trajectory_s": 8.0},
            "failsafe": {"fence_lateral_m": FENCE_LATERAL_M, "fence_along_m": FENCE_ALONG_M,
                         "fence_alt_m": FENCE_ALT_M},
        }, seed=seed, sitl_args=["--faults", str(ftoml), "--sensors", faults.sensors], lockstep=lockstep,
            speedup=speedup)  # fmt: skip
    out.error = flight.error
    if flight.report is not None:
        report = flight.report
        out.mission_ok = report.ok
        out.reason = report.reason
        out.failsafes = [f.kind for f in report.failsafes]
        out.gain_set, out.gain_switches = report.gain_set, len(report.gain_switches)
        out.rtt_vehicle_ms = report.link.get("rtt_vehicle_ms_median")
        rms = report.hover_rms_lateral_m
        out.hover_rms_lateral_m = rms if rms == rms else None
    if flight.truth is not None:
        truth = flight.truth
        out.landed, out.disarmed = bool(truth["landed"]), not truth["armed"]
        out.autopilot_failsafes = truth["failsafes"]
        lat, along, up = truth["max_abs_east_m"], truth["max_abs_north_m"], truth["max_up_m"]
        out.max_excursion_m = max(lat, along)
        out.max_up_m = up
        out.breach_m = max(0.0, lat - FENCE_LATERAL_M, along - FENCE_ALONG_M, up - FENCE_ALT_M)
    else:
        out.error = out.error or "the SITL wrote no summary"
    judge(out)
    out.wall_s = time.monotonic() - t0
    return out


def judge(out: FlightOutcome) -> None:
    """Set ``verdict`` and ``passed`` from what the SITL and the service said (see the module's docstring)."""
    if out.error:
        out.verdict = "fail"
    elif out.max_up_m < FLOWN_HEIGHT_M:
        out.verdict = "not_flown"
    elif out.landed and out.disarmed and out.breach_m <= BREACH_MARGIN_M:
        out.verdict = "pass"
    else:
        out.verdict = "fail"
    out.passed = out.verdict == "pass"


def campaign_seeds(n: int, seed: int) -> list[int]:
    """The flights' seeds of campaign ``seed`` (a flight's faults come from its own seed alone)."""
    return [seed * 1000 + i for i in range(n)]


def _outcome(r: TaskResult) -> FlightOutcome:
    if r.error:  # the task raised or its workers died: an outcome to count, not a campaign to stop
        out = FlightOutcome(r.item, asdict(draw_faults(r.item)), error=r.error)
        judge(out)
    else:
        out = r.value
    out.attempts = r.attempts
    return out


def iter_campaign(
    n: int,
    seed: int,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    speedup: float = 3.0,
    lockstep: bool = True,
    progress: Callable[[Progress], None] | None = None,
    flight: Callable[..., FlightOutcome] = fly_one,
    gains: str = "scheduled",
) -> Iterator[FlightOutcome]:
    """The campaign's flights as Dask tasks, each outcome as it finishes (in completion order). ``flight(seed,
    speedup, lockstep[, gains])`` flies one (a function a worker can import; ``gains`` passed when not the
    default, ``scheduled``)."""

    def args(s: int) -> tuple[Any, ...]:
        return (s, speedup, lockstep) if gains == "scheduled" else (s, speedup, lockstep, gains)

    with connect(scheduler, workers) as client:
        for r in run_tasks(client, flight, campaign_seeds(n, seed), args, name="flight",
                           progress=progress, failed=lambda r: bool(r.error) or not r.value.passed):  # fmt: skip
            yield _outcome(r)


def run_campaign(n: int, seed: int, **kwargs: Any) -> list[FlightOutcome]:
    """All outcomes, sorted by seed (``iter_campaign``'s keyword arguments)."""
    return sorted(iter_campaign(n, seed, **kwargs), key=lambda r: r.seed)


TABLE_HEAD = (
    "| seed | loss | latency ms | outage s | gust m/s | sensors | dropout | pilot | service failsafes | "
    "autopilot failsafes | max excursion m | max height m | landed | disarmed | verdict |"
)
TABLE_RULE = "|" + "---|" * (TABLE_HEAD.count("|") - 1)


def table_row(r: FlightOutcome) -> str:
    f = r.faults
    outage = f"{f['outage'][1]:.1f}" if f["outage"] else "-"
    dropout = f"{f['dropout'][1]:.1f}" if f["dropout"] else "-"
    pilot = "switch" if f["pilot_switch_s"] is not None else "-"
    why = r.error or (r.reason if r.verdict != "pass" else "")
    return (
        f"| {r.seed} | {f['loss']:.2f} | {f['latency_s'] * 1e3:.0f} | {outage} | {f['gust_m_s']:.1f} | "
        f"{f['sensors']} | {dropout} | {pilot} | {', '.join(r.failsafes) or '-'} | "
        f"{len(r.autopilot_failsafes)} | {r.max_excursion_m:.2f} | {r.max_up_m:.2f} | {r.landed} | {r.disarmed} | "
        f"{r.verdict}{': ' + why if why else ''} |"
    )


def table(rows: list[FlightOutcome]) -> str:
    return "\n".join([TABLE_HEAD, TABLE_RULE, *(table_row(r) for r in sorted(rows, key=lambda r: r.seed))])


def summary(rows: list[FlightOutcome]) -> dict[str, Any]:
    return {
        "flights": len(rows),
        "passed": sum(r.verdict == "pass" for r in rows),
        "failed": sum(r.verdict == "fail" for r in rows),
        "not_flown": sum(r.verdict == "not_flown" for r in rows),
        "not_landed_and_disarmed": sum(not (r.landed and r.disarmed) for r in rows),
        "geofence_breaches_over_1m": sum(r.breach_m > BREACH_MARGIN_M for r in rows),
        "errors": sum(bool(r.error) for r in rows),
        "mission_completed": sum(r.mission_ok for r in rows),
        "ended_by_failsafe": sum(bool(r.failsafes) or bool(r.autopilot_failsafes) for r in rows),
        "max_excursion_m": round(max((r.max_excursion_m for r in rows), default=0.0), 3),
        "max_height_m": round(max((r.max_up_m for r in rows), default=0.0), 3),
        "gain_sets": {k: sum(r.gain_set == k for r in rows) for k in sorted({r.gain_set for r in rows if r.gain_set})},
        "gain_switches": sum(r.gain_switches for r in rows),
    }
