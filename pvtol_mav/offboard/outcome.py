"""The flight's report at its end: the figures of what was flown (report.summarize), the trims and the link as they
ended, and the verdict — a flight is OK when it took off, hovered, landed and disarmed with no failsafe, no ground
contact in flight, and the references followed."""

from __future__ import annotations

import math
from collections.abc import Mapping

from pvtol_mav.link.samples import VehicleStatus
from pvtol_mav.offboard.liftoff import LANDED_ON_GROUND
from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.loop import ControlLoop
from pvtol_mav.offboard.report import (
    Report,
    Window,
    altitude_tolerance_m,
    end_short_of_target,
    far_from_reference,
    off_reference_shares,
    summarize,
)
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import Phase

# what the fault campaign flies the gains through (campaign.py: latency <= 100 ms each way, loss <= 30 %)
LINK_RTT_SHOWN_MS = 200.0
LINK_LOSS_SHOWN = 0.3
EXPECTED = (Phase.TAKEOFF, Phase.HOVER, Phase.LAND, Phase.TOUCHDOWN, Phase.DISARMED)


def complete(r: Report, spec: FlightSpec, loop: ControlLoop, status: VehicleStatus, linkstats: LinkStats,
             counters: Mapping[str, int]) -> Report:  # fmt: skip
    """Fill in ``r`` (what the flight has recorded so far) and give its verdict."""
    c = loop.controller
    if c is not None:
        if c.estimate_hover:
            r.notes.append(f"hover thrust estimated in flight: {c.hover_estimate:.3f}")
        r.trim = {"enabled": float(spec.trim.enabled), "roll_deg": math.degrees(c.trim.roll_rad),
                  "thrust_scale": c.trim.thrust_scale, "climb_m_s": c.trim.climb_m_s}  # fmt: skip
    rng = loop.vehicle.range
    if rng is not None and rng.engaged:
        r.notes.append(f"height held on the downward rangefinder below {rng.max_m:g} m (control.range_height_m): "
                       f"{rng.used} ranges used while armed, {rng.refused} not")  # fmt: skip
    if loop.consistency is not None:
        r.velocity_drift_m = loop.consistency.worst_m
    r.link = linkstats.summary()
    if loop.schedule is not None and loop.schedule.pending_note():
        r.notes.append(loop.schedule.pending_note())
    _link_note(r)
    est = spec.control.estimator
    r.estimator = r.estimator or ("the autopilot's velocities" if est in ("auto", "autopilot") else est)
    r.landed = status.landed_state == LANDED_ON_GROUND
    r.disarmed = not status.armed
    r.counters = dict(counters)
    alt = spec.mission.takeoff_alt_m
    far = ""
    if loop.plan is not None:
        phases = [Window(p.name, p.start_s, p.end_s) for p in loop.plan.mission.phases]
        summarize(r, loop.records, phases, alt)
        shares = off_reference_shares(loop.records, alt)
        far = far_from_reference(shares, alt) or end_short_of_target(r, loop.records, alt)
        r.off_reference_share = max(shares)
    if loop.refuted is not None:
        off = loop.refuted_drop_m
        r.notes.append(f"touchdown seen on the estimate at t={loop.refuted[0]:.2f}s, {off:.2f} m above the "
                       "ground (the vehicle fell as the thrust went down; the autopilot's LAND flew the rest)")
        if off > altitude_tolerance_m(alt):
            far = far or (f"the height estimate said 'on the ground' {off:.2f} m above it: the flight's altitudes "
                          "are the estimate's, not the vehicle's")  # fmt: skip
    failed = loop.liftoff_failed
    r.ok = all(p in r.phases for p in EXPECTED) and r.landed and r.disarmed and not r.failsafes \
        and not r.ground_contacts and not far and not failed  # fmt: skip
    if not r.ok and not r.reason:
        missing = [p for p in EXPECTED if p not in r.phases]
        r.reason = "; ".join(
            ([f"failsafe {r.failsafes[0].kind}"] if r.failsafes else [])
            + ([failed] if failed else [])
            + ([f"on the ground {r.ground_contacts} time(s) in flight"] if r.ground_contacts else [])
            + ([far] if far else [])
            + ([f"phases not reached: {', '.join(missing)}"] if missing else [])
            + ([] if r.landed else ["not landed"])
            + ([] if r.disarmed else ["not disarmed"])
        )
    return r


def _link_note(r: Report) -> None:
    # the transport's round trip on either clock (a lockstep simulator's latency shows on the vehicle's only, to
    # within a telemetry interval)
    vehicle = r.link.get("rtt_vehicle_ms_median", 0.0) - r.link.get("telemetry_interval_ms", 0.0)
    rtt = max(r.link.get("rtt_ms_p95", 0.0), vehicle)
    loss = r.link.get("telemetry_loss", 0.0)
    if rtt > LINK_RTT_SHOWN_MS or loss > LINK_LOSS_SHOWN:
        r.notes.append(f"the link: round trip {rtt:.0f} ms, telemetry loss "
                       f"{100 * r.link.get('telemetry_loss', math.nan):.0f} %: beyond the fault campaign's range "
                       f"(round trip {LINK_RTT_SHOWN_MS:.0f} ms, loss {100 * LINK_LOSS_SHOWN:.0f} %), where the "
                       "gains are not shown to hold")  # fmt: skip
