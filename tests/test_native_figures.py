"""The native flights' figures are the service's report's: its names, its definitions (``summarize``)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from benchmarks.native_flights import FIGURES, Frame, Sample, Timeline, figures
from pvtol_mav.offboard.report import Report

HEADING = 0.7
FRAME = Frame(3.0, -2.0, -0.1, HEADING)


def _sample(t: float, lateral: float, up: float) -> Sample:
    return Sample(t, FRAME.n0 - math.sin(HEADING) * lateral, FRAME.e0 + math.cos(HEADING) * lateral, FRAME.d0 - up)


def _flight(settle_s: float) -> list[Sample]:
    """Take-off 2-5 s to 1.1 m (then 1.02 m), a 3 cm lateral offset in the hover, the 2 m step at 17 s reached at
    ``17 + settle_s``, held to 29 s; 50 Hz."""
    out = []
    for k in range(1550):
        t = k * 0.02
        up = 1.1 if 4.0 <= t < 6.0 else 1.02 if t >= 6.0 else t / 4.0
        lateral = 0.03 if t < 17.0 else 2.0 if t >= 17.0 + settle_s else 1.0
        out.append(_sample(t, lateral, up))
    return out


def test_the_figures_carry_the_reports_names() -> None:
    names = {f.name for f in dataclasses.fields(Report)}
    assert set(FIGURES) <= names and "step_settling_time_s" in FIGURES


def test_the_figures_follow_the_reports_definitions() -> None:
    tl = Timeline(armed=1.0, takeoff=2.0, hover_start=4.0, step=17.0, step_end=29.0)
    out = figures(_flight(1.5), FRAME, tl)
    assert out["hover_rms_lateral_m"] == pytest.approx(0.03)
    assert out["steady_lateral_offset_m"] == pytest.approx(0.03)
    assert out["hover_rms_altitude_m"] == pytest.approx(0.02, abs=1e-9)  # the hover window starts 2 s in
    assert out["takeoff_overshoot_m"] == pytest.approx(0.1)
    assert out["step_settling_time_s"] == pytest.approx(1.48)  # the last sample 5 cm or more off
    assert out["step_settled"] is True
    assert out["final_error_lateral_m"] == pytest.approx(0.0, abs=1e-9)


def test_a_flight_cut_short_has_no_step_figures() -> None:
    tl = Timeline(armed=1.0, takeoff=2.0, hover_start=4.0, step=17.0)
    out = figures(_flight(1.5), FRAME, tl)
    assert out["hover_rms_lateral_m"] == pytest.approx(0.03)
    assert out["step_settling_time_s"] is None and out["final_error_lateral_m"] is None and out["step_settled"] is None
    assert all(v is None for v in figures(_flight(1.5), None, tl).values())
