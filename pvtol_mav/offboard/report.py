"""The flight report: what happened and how well, from the control ticks and the events."""

from __future__ import annotations

import bisect
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

FAR_FRACTION = 0.2  # more than this share of hover/trajectory time far from the reference: not flown
CLOSING_WINDOW_S = 1.0  # far from the reference counts only when not nearer it than this long before ...
CLOSING_M = 0.1  # ... by this much
END_FRACTION = 0.1  # a trajectory's end further from its target than this share of its size ...
END_MIN_M = 0.2  # ... or than this [m], the larger: not flown


@dataclass
class Record:
    """One law tick, for the report: mission time [s], phase, position and reference [m], roll [rad]."""

    wall_s: float
    t_s: float
    phase: str
    lat_m: float
    up_m: float
    ref_lat_m: float
    ref_up_m: float
    roll_rad: float
    roll_sp_rad: float


@dataclass(frozen=True)
class Window:
    name: str
    start_s: float
    end_s: float


@dataclass
class Failsafe:
    kind: str
    t_s: float  # vehicle time [s]
    detail: str = ""


@dataclass
class Report:
    ok: bool = False
    reason: str = ""
    autopilot: str = ""
    phases: list[str] = field(default_factory=list)
    phase_times_s: dict[str, float] = field(default_factory=dict)
    hover_rms_lateral_m: float = math.nan
    hover_rms_altitude_m: float = math.nan
    final_error_lateral_m: float = math.nan
    final_error_altitude_m: float = math.nan
    step_settling_time_s: float = math.nan
    takeoff_overshoot_m: float = math.nan
    steady_lateral_offset_m: float = math.nan  # mean lateral error over the hover window
    liftoff_delay_s: float = math.nan  # from arming to lift-off [vehicle s]
    takeoff_replans: int = 0  # the take-off re-planned from the vehicle's state (it ran ahead: a leap)
    ready_after_s: float = math.nan  # from connection to the autopilot's verdict "ready" [vehicle s]
    arming_refusals: list[str] = field(default_factory=list)
    estimate_resets: int = 0
    ground_contacts: int = 0
    inner_loop: dict[str, float] = field(default_factory=dict)
    trim: dict[str, float] = field(default_factory=dict)
    max_roll_deg: float = math.nan
    max_tilt_setpoint_deg: float = math.nan
    setpoint_rate_hz: float = math.nan
    setpoint_jitter_p99_ms: float = math.nan  # wall clock: p99 of |interval - median interval|
    # the share of hover and trajectory far from the reference and not closing on it (altitude or lateral, the
    # larger; over FAR_FRACTION: not flown, not ok)
    off_reference_share: float = math.nan
    # where the law's derivatives came from: the configured estimator, or (estimator "auto") the autopilot's
    # velocities until they drifted from its positions (consistency.py); that drift's largest 2 s value [m]
    estimator: str = ""
    velocity_drift_m: float = math.nan
    # the link flown with (linkstats.py): TIMESYNC round trip [ms], telemetry interval [ms], loss, jitter [ms]
    link: dict[str, float] = field(default_factory=dict)
    # the gain schedule (schedule.py): the set flown at the end ("" without a schedule) and each change
    gain_set: str = ""
    gain_switches: list[dict[str, float | str]] = field(default_factory=list)
    landed: bool = False
    disarmed: bool = False
    failsafes: list[Failsafe] = field(default_factory=list)
    rejected_samples: int = 0
    notes: list[str] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> str:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v

        return json.dumps(clean(asdict(self)), indent=2)


def rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan


def summarize(r: Report, recs: Sequence[Record], phases: Sequence[Window], takeoff_alt_m: float) -> None:
    """The mission figures from the law's ticks (mission time from lift-off), and what keeps ``ok`` honest: a
    vehicle far from the reference (on the ground, say) for more than a fifth of hover and trajectory."""
    if not recs:
        return
    by = {p.name: p for p in phases}
    hv = by["hover"]
    win = [x for x in recs if hv.start_s + 2.0 <= x.t_s < hv.end_s]
    r.hover_rms_lateral_m = rms([x.lat_m - x.ref_lat_m for x in win])
    r.hover_rms_altitude_m = rms([x.up_m - x.ref_up_m for x in win])
    if win:
        r.steady_lateral_offset_m = sum(x.lat_m - x.ref_lat_m for x in win) / len(win)
    early = [x.up_m for x in recs if x.t_s < hv.end_s and x.phase in ("takeoff", "hover")]
    if early:
        r.takeoff_overshoot_m = max(0.0, max(early) - takeoff_alt_m)
    last = by.get("trajectory", hv)
    tail = [x for x in recs if last.end_s - 1.0 <= x.t_s < last.end_s]
    if tail:
        r.final_error_lateral_m = sum(abs(x.lat_m - x.ref_lat_m) for x in tail) / len(tail)
        r.final_error_altitude_m = sum(abs(x.up_m - x.ref_up_m) for x in tail) / len(tail)
    if "trajectory" in by:
        tr = by["trajectory"]
        seg = [x for x in recs if tr.start_s <= x.t_s < tr.end_s]
        outside = [x.t_s for x in seg if abs(x.lat_m - x.ref_lat_m) >= 0.05]
        r.step_settling_time_s = (outside[-1] - tr.start_s) if outside else 0.0
    r.max_roll_deg = math.degrees(max(abs(x.roll_rad) for x in recs))
    r.max_tilt_setpoint_deg = math.degrees(max(abs(x.roll_sp_rad) for x in recs))
    span = recs[-1].t_s - recs[0].t_s
    r.setpoint_rate_hz = (len(recs) - 1) / span if span > 0 else math.nan
    walls = sorted(b.wall_s - a.wall_s for a, b in itertools.pairwise(recs))
    if len(walls) > 10:
        med = walls[len(walls) // 2]
        dev = sorted(abs(w - med) for w in walls)
        r.setpoint_jitter_p99_ms = dev[int(0.99 * (len(dev) - 1))] * 1e3


def off_reference_shares(recs: Sequence[Record], takeoff_alt_m: float) -> tuple[float, float]:
    """The shares of hover and trajectory time (altitude, lateral) that the vehicle was far from the reference
    and not closing on it: the altitude more than ``altitude_tolerance_m`` off, the lateral position more than
    1 m; closing is being nearer the reference now than ``CLOSING_WINDOW_S`` before by at least ``CLOSING_M``.
    So a vehicle on its way to a step's new reference (a 4 m step is over 1 m off for over a quarter of the
    mission) is flying it, one that stays on the ground or hangs off the reference is not."""
    seg = [x for x in recs if x.phase in ("hover", "trajectory", "target")]
    if not seg:
        return 0.0, 0.0
    tol_up = altitude_tolerance_m(takeoff_alt_m)
    times = [x.t_s for x in seg]
    far_up = far_lat = 0
    for x in seg:
        before = seg[max(0, bisect.bisect_right(times, x.t_s - CLOSING_WINDOW_S) - 1)]
        far_up += _off_not_closing(x.up_m, before.up_m, x.ref_up_m, tol_up)
        far_lat += _off_not_closing(x.lat_m, before.lat_m, x.ref_lat_m, 1.0)
    return far_up / len(seg), far_lat / len(seg)


def _off_not_closing(now: float, before: float, ref: float, tol: float) -> bool:
    """More than ``tol`` off ``ref`` now, and not ``CLOSING_M`` nearer it than ``before`` was."""
    return abs(now - ref) > tol and abs(before - ref) - abs(now - ref) < CLOSING_M


def altitude_tolerance_m(takeoff_alt_m: float) -> float:
    """How far off the altitude reference counts as far: half the take-off height, at least 10 cm."""
    return max(0.1, 0.5 * takeoff_alt_m)


def far_from_reference(shares: tuple[float, float], takeoff_alt_m: float) -> str:
    """Why hover and trajectory were not flown (empty if they were): far from the reference and not closing on it
    (``shares``, from ``off_reference_shares``) for over ``FAR_FRACTION`` of the time."""
    far_up, far_lat = shares
    if far_up > FAR_FRACTION:
        return (f"altitude more than {altitude_tolerance_m(takeoff_alt_m):.2f} m off the reference, not closing on "
                f"it, for {100 * far_up:.0f} % of hover/trajectory")  # fmt: skip
    if far_lat > FAR_FRACTION:
        return (f"lateral position more than 1 m off the reference, not closing on it, for {100 * far_lat:.0f} % "
                f"of hover/trajectory")  # fmt: skip
    return ""


def end_short_of_target(r: Report, recs: Sequence[Record], takeoff_alt_m: float) -> str:
    """Why the mission's end was not reached (empty if it was): the last second's mean error (``summarize``'s
    final errors) laterally more than ``END_FRACTION`` of the trajectory's size or ``END_MIN_M``, the larger, or in
    altitude more than ``altitude_tolerance_m``. A step flown less than halfway is not flown, however little of
    the time it was far from the reference."""
    first = next((i for i, x in enumerate(recs) if x.phase in ("trajectory", "target")), None)
    seg = recs[first:] if first is not None else []
    start = recs[max(0, (first or 0) - 1)].ref_lat_m if seg else 0.0  # the reference before it (a step's start)
    size = max((abs(x.ref_lat_m - start) for x in seg if x.phase in ("trajectory", "target")), default=0.0)
    tol = max(END_MIN_M, END_FRACTION * size)
    if r.final_error_lateral_m > tol:
        return (f"the mission ended {r.final_error_lateral_m:.2f} m from its lateral target (more than "
                f"{tol:.2f} m: {100 * END_FRACTION:.0f} % of the trajectory's {size:.2f} m, at least "
                f"{END_MIN_M:.2f} m)")  # fmt: skip
    tol_up = altitude_tolerance_m(takeoff_alt_m)
    if r.final_error_altitude_m > tol_up:
        return f"the mission ended {r.final_error_altitude_m:.2f} m from its altitude target (more than {tol_up:.2f} m)"
    return ""
