"""Building and checking a gain schedule (control/schedule.py) on the built-in SITL, in lockstep with its
injected latency: each candidate set flown at a band's round trip, the best one that completes the mission kept
for the band; the shipped schedule against the fixed default gains at each latency (benchmarks/gain_schedule.py).

A flight: take-off to 1 m, an 8 s hover, a 1.5 m step, land (the campaign's mission), with ``--latency-ms`` each
way (the round trip twice that) and the sensors given. Its figures: hover RMS (lateral, altitude), the step's
settling time and final error, ``ok``, and the set the schedule flew.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

from pvtol_mav.control.schedule import GainSchedule, GainSet

MISSION = {"hover_s": 8.0, "step_m": 1.5, "trajectory_s": 8.0}


@dataclass
class Flown:
    latency_ms: float
    seed: int
    ok: bool
    hover_rms_lateral_cm: float
    hover_rms_altitude_cm: float
    step_settling_s: float
    final_error_lateral_cm: float
    gain_set: str
    rtt_measured_ms: float
    reason: str = ""


def fly(overrides: dict[str, dict[str, Any]], latency_ms: float, seed: int, sensors: str = "mocap",
        extra: Sequence[str] = ()) -> Flown:  # fmt: skip
    """One lockstep flight of the built-in SITL with ``latency_ms`` each way."""
    from pvtol_mav.batch.sitl_flight import fly_in_sitl

    ov = {**overrides, "mission": {**MISSION, **overrides.get("mission", {})}}
    f = fly_in_sitl(ov, seed=seed, sitl_args=["--sensors", sensors, "--latency-ms", f"{latency_ms:g}", *extra])
    r = f.report
    if r is None:
        return Flown(latency_ms, seed, False, math.nan, math.nan, math.nan, math.nan, "", math.nan, f.error)
    return Flown(latency_ms, seed, bool(r.ok), 100 * r.hover_rms_lateral_m, 100 * r.hover_rms_altitude_m,
                 r.step_settling_time_s, 100 * abs(r.final_error_lateral_m), r.gain_set or "fixed",
                 r.link.get("rtt_vehicle_ms_median", math.nan), r.reason)  # fmt: skip


def fixed(s: GainSet) -> dict[str, dict[str, Any]]:
    """The configuration that flies ``s`` as fixed gains."""
    return {"control": {"gain_schedule": "off"}, "vehicle": {"length_scale_m": s.length_m},
            "gains": {**asdict(s.gains), "tuned": not s.certified()}}  # fmt: skip


def score(rows: Sequence[Flown]) -> float:
    """Lower is better: the median hover RMS (lateral plus altitude) [cm], infinite when a flight was not ok."""
    if not rows or not all(r.ok for r in rows):
        return math.inf
    return statistics.median(r.hover_rms_lateral_cm + r.hover_rms_altitude_cm for r in rows)


def build_schedule(candidates: Sequence[GainSet], edges_ms: Sequence[float], seeds: Sequence[int] = (1,),
                   sensors: str = "mocap") -> GainSchedule:  # fmt: skip
    """For each band ``[edges[i], edges[i+1])`` (the first from 0) the candidate that flies best at the band's
    upper round trip (the last band: its edge plus a quarter), verified there: ``verified_rtt_ms``."""
    edges = [0.0, *edges_ms]
    sets = []
    for i, lo in enumerate(edges):
        top = edges[i + 1] if i + 1 < len(edges) else 1.25 * lo
        best, best_score = None, math.inf
        for c in candidates:
            sc = score([fly(fixed(c), top / 2.0, s, sensors) for s in seeds])
            if sc < best_score:
                best, best_score = c, sc
        if best is None:
            raise RuntimeError(f"no candidate flies the band from {lo:g} ms at {top:g} ms of round trip")
        sets.append(replace(best, name=f"band-{i}", from_rtt_ms=lo, verified_rtt_ms=top))
    return GainSchedule(tuple(sets))


def verify(schedule: GainSchedule, seeds: Sequence[int] = (1,), sensors: str = "mocap") -> list[tuple[str, Flown]]:
    """Each set flown as fixed gains at its ``verified_rtt_ms`` (the round trip it claims)."""
    out = []
    for s in schedule.sets:
        if math.isfinite(s.verified_rtt_ms):
            out += [(s.name, fly(fixed(s), s.verified_rtt_ms / 2.0, seed, sensors)) for seed in seeds]
    return out


def compare(latencies_ms: Sequence[float], seeds: Sequence[int] = (1, 2), sensors: str = "mocap",
            extra: Sequence[str] = ()) -> list[tuple[str, Flown]]:  # fmt: skip
    """The fixed default gains and the shipped schedule at each latency (each way)."""
    rows = []
    for lat in latencies_ms:
        for mode in ("off", "on"):
            for seed in seeds:
                rows.append((mode, fly({"control": {"gain_schedule": mode}}, lat, seed, sensors, extra)))
    return rows
