"""A touchdown the estimate saw is confirmed by the thrust's settle before the vehicle is left at minimum thrust:
on PX4 SIH's stock estimate (its range aid's height sinks against the truth) the 'touchdown' came 1-2 m up; the
service then hands the landing to the autopilot's LAND and says how far off the estimate was."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pvtol_mav.offboard.controller import SETTLE_S, Controller
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.spec import FlightSpec
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for

LOCKSTEP = ("--lockstep", "--speedup", "0")


def test_the_settle_ramps_the_collective_to_the_minimum_level() -> None:
    c = Controller(FlightSpec(), hover=0.5, level_thrust=False)
    st = PlaneState(0.0, 0.0, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.3)
    lo = FlightSpec().vehicle.limits.thrust_min
    seen = [c.settle(st, t, 0.45) for t in (0.0, 0.5 * SETTLE_S, SETTLE_S, 2 * SETTLE_S)]
    assert [s.collective for s in seen] == pytest.approx([0.45, 0.5 * (0.45 + lo), lo, lo])
    assert all(s.roll_rad == 0.0 and s.pitch_rad == 0.0 and s.thrust == s.collective for s in seen)
    assert all(math.isclose(s.yaw_rad, 0.3) for s in seen)  # level at the heading held


@pytest.mark.integration
def test_a_touchdown_the_estimate_invents_is_refuted_and_the_autopilot_lands(tmp_path: Path) -> None:
    """The estimate's height as it comes (``control.range_height_m = 0``: a vehicle with no rangefinder)."""
    with sitl_for("px4", "--sensors", "px4-stock", *LOCKSTEP) as url:
        r = fly_once(config(url, "px4", control={"range_height_m": 0.0}), log_dir=tmp_path)
    assert any(n.startswith("PX4's conditional range aid is on (EKF2_RNG_CTRL 1)") for n in r.notes)
    assert any("the autopilot's LAND flew the rest" in n for n in r.notes), r.notes
    assert not r.ok and "said 'on the ground'" in r.reason and "m above it" in r.reason, r.reason
    assert r.landed and r.disarmed and r.phases[-2:] == ["touchdown", "disarmed"]


@pytest.mark.integration
def test_on_the_rangefinder_the_stock_estimates_sinking_height_lands_nothing_early(tmp_path: Path) -> None:
    """The same stock estimate with SIH's rangefinder (the default): the height is the range's, the touchdown a
    real one, and what was said before arming says where the service's range height ends."""
    with sitl_for("px4", "--sensors", "px4-stock", *LOCKSTEP) as url:
        r = fly_once(config(url, "px4"), log_dir=tmp_path)
    assert r.ok, r.reason
    said = [n for n in r.notes if n.startswith("PX4's conditional range aid is on (EKF2_RNG_CTRL 1)")]
    assert len(said) == 1 and "below 5 m the service holds its height on the rangefinder" in said[0], r.notes
    assert not any("touchdown seen on the estimate" in n for n in r.notes)
    assert any(n.startswith("height held on the downward rangefinder below 5 m") for n in r.notes), r.notes
    assert r.hover_rms_altitude_m <= 0.02 and r.ground_contacts == 0


@pytest.mark.integration
def test_a_real_touchdown_settles_and_disarms(tmp_path: Path) -> None:
    with sitl_for("px4", *MOCAP, *LOCKSTEP) as url:
        r = fly_once(config(url, "px4"), log_dir=tmp_path)
    assert r.ok, r.reason
    assert not any("touchdown seen on the estimate" in n for n in r.notes)
    assert not any("range aid" in n for n in r.notes)  # the built-in PX4 flavour on mocap: EKF2_RNG_CTRL 0
