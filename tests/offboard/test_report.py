"""The report's check that hover and trajectory were flown: far from the reference and not closing on it."""

from __future__ import annotations

import math

import pytest

from pvtol_mav.offboard.report import Record, Report, Window, end_short_of_target, off_reference_shares, summarize
from pvtol_mav.offboard.report import far_from_reference as _reason

DT = 0.02


def far_from_reference(recs: list[Record], takeoff_alt_m: float) -> str:
    return _reason(off_reference_shares(recs, takeoff_alt_m), takeoff_alt_m)


def _flight(lat: list[float], ref_lat: list[float], up: float = 1.0) -> list[Record]:
    return [
        Record(i * DT, i * DT, "trajectory", x, up, r, 1.0, 0.0, 0.0)
        for i, (x, r) in enumerate(zip(lat, ref_lat, strict=True))
    ]


def _step_flown(step_m: float, speed_m_s: float, n: int = 1200) -> list[Record]:
    """A step at 2 s flown at ``speed_m_s`` after a 0.3 s start: 24 s at 50 Hz."""
    lat, x = [], 0.0
    for i in range(n):
        if i * DT > 2.3:
            x = min(step_m, x + speed_m_s * DT)
        lat.append(x)
    return _flight(lat, [0.0 if i * DT < 2.0 else step_m for i in range(n)])


def test_a_large_step_flown_is_flown() -> None:
    recs = _step_flown(4.0, 0.5)  # over 1 m off for 6.3 s of 24 (26 %), closing all the while
    assert sum(abs(r.lat_m - r.ref_lat_m) > 1.0 for r in recs) / len(recs) > 0.25
    assert far_from_reference(recs, 1.0) == ""
    # off and not closing: from the step until it has moved 10 cm (0.3 s + 0.2 s at 0.5 m/s), 25 of 1200 ticks
    assert off_reference_shares(recs, 1.0) == (0.0, pytest.approx(25 / 1200, abs=2 / 1200))


def test_a_vehicle_that_does_not_follow_the_step_was_not_flown() -> None:
    recs = _step_flown(4.0, 0.0)  # hangs where it was
    assert "lateral position more than 1 m off the reference, not closing on it, for 92 %" in far_from_reference(
        recs, 1.0
    )
    # creeping back at 5 cm/s (under the 10 cm a second that counts as closing) is not flying the step either
    assert "lateral" in far_from_reference(_step_flown(4.0, 0.05), 1.0)


def test_a_vehicle_left_on_the_ground_was_not_flown() -> None:
    n = 600
    recs = [Record(i * DT, i * DT, "hover", 0.0, 0.001 * math.sin(i), 0.0, 1.0, 0.0, 0.0) for i in range(n)]
    assert far_from_reference(recs, 1.0).startswith("altitude more than 0.50 m off the reference, not closing")


def test_a_vehicle_far_off_and_swinging_is_far_most_of_the_time() -> None:
    # 3 m off the reference, +-0.5 m swings of 4 s: closing half the time, far all of it
    n = 1200
    lat = [3.0 + 0.5 * math.sin(2 * math.pi * i * DT / 4.0) for i in range(n)]
    assert "lateral" in far_from_reference(_flight(lat, [0.0] * n), 1.0)


def _end(step_m: float, reached_m: float) -> str:
    """A 2 m (``step_m``) step that ends at ``reached_m``: the report's verdict on the end."""
    recs = _step_flown(step_m, 0.5)
    for x in recs:
        x.lat_m = min(x.lat_m, reached_m)
        x.phase = "hover" if x.t_s < 2.0 else "trajectory"  # the trajectory's first tick has the step's reference
    r = Report()
    summarize(r, recs, [Window("hover", -10.0, 0.0), Window("trajectory", 0.0, recs[-1].t_s + DT)], 1.0)
    return end_short_of_target(r, recs, 1.0)


def test_a_step_flown_less_than_halfway_is_not_flown_whatever_the_time_share() -> None:
    # the vehicle reached 1.1 m of a 2 m step and sat there: far (over 1 m) only under a fifth of the time
    recs = _step_flown(2.0, 0.5)
    for x in recs:
        x.lat_m = min(x.lat_m, 1.1)
    assert far_from_reference(recs, 1.0) == ""
    assert _end(2.0, 1.1) == ("the mission ended 0.90 m from its lateral target (more than 0.20 m: 10 % of the "
                              "trajectory's 2.00 m, at least 0.20 m)")  # fmt: skip


@pytest.mark.parametrize(("step_m", "reached_m", "short"), [(2.0, 2.0, False), (2.0, 1.81, False), (2.0, 1.79, True),
                                                            (4.0, 3.61, False), (4.0, 3.59, True),
                                                            (0.5, 0.31, False), (0.5, 0.29, True)])  # fmt: skip
def test_the_end_counts_within_a_tenth_of_the_trajectory_or_20_cm(step_m: float, reached_m: float, short: bool) -> None:
    assert bool(_end(step_m, reached_m)) is short


def test_an_end_far_from_the_altitude_target_is_not_flown() -> None:
    recs = _step_flown(2.0, 0.5)
    r = Report()
    for x in recs[-60:]:
        x.up_m = 0.4  # sank 0.6 m in the last seconds
    summarize(r, recs, [Window("hover", -10.0, 0.0), Window("trajectory", 0.0, recs[-1].t_s + DT)], 1.0)
    assert end_short_of_target(r, recs, 1.0) == "the mission ended 0.60 m from its altitude target (more than 0.50 m)"
