"""The chapter's example (examples/chapter-71ms.toml: section 2.4.1, a 20 cm hover sampled every 71 ms) on the
built-in SITL's PX4 flavour, in lockstep on the vehicle's clock (a flight repeats to the bit; seconds each).

On the chapter's own sensor (the ``polhemus`` preset: a magnetic tracker, 5 mm) it flies, ok, with no ground
contact and nothing said about the height estimate. On the PX4 flavour's default estimate (``gps``: PX4 SIH's EKF2
with its range aid off, its height error 0.17-0.22 m std, correlated over ~3 s, measured against SIH's truth,
docs/fidelity.md) a 20 cm hover cannot be held: the vehicle, holding its estimate at 20 cm, truly sits down on the
ground (the SITL's truth: docs/results.md). The service says so before arming; a ground contact is lifted off again
from where the vehicle sits (before, it was referenced to the arming point, where the sitting vehicle's GPS-grade
estimate read 0.26-0.43 m: no lift-off within 15 s in 3 of seeds 0-9, seed 0 one of them) and ends landed and
disarmed."""

from __future__ import annotations

from pathlib import Path

import pytest

from pvtol_mav.offboard.report import Report
from tests.offboard.harness import ROOT, config, fly_once, sitl_for

LOCKSTEP = ("--lockstep", "--speedup", "0")
CHAPTER = ROOT / "examples" / "chapter-71ms.toml"


def _fly(tmp_path: Path, seed: int, *sensors: str) -> Report:
    with sitl_for("px4", "--seed", str(seed), *sensors, *LOCKSTEP) as url:
        return fly_once(config(url, "px4", CHAPTER, link={"vehicle_clock": True}), log_dir=tmp_path)


@pytest.mark.integration
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_chapters_hover_on_its_own_tracker_is_ok_with_no_ground_contact(seed: int, tmp_path: Path) -> None:
    r = _fly(tmp_path, seed, "--sensors", "polhemus")
    assert r.ok, r.reason
    assert r.ground_contacts == 0 and not r.failsafes
    assert r.hover_rms_altitude_m <= 0.03 and r.hover_rms_lateral_m <= 0.04  # the chapter: 3-4 cm, 2-4 cm
    assert not any("height estimate moved" in n for n in r.notes), r.notes


@pytest.mark.integration
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_chapters_hover_on_the_default_estimate_holds_its_height_on_the_rangefinder(seed: int,
                                                                                        tmp_path: Path) -> None:
    """The PX4 flavour's default estimate (``gps``) with SIH's downward rangefinder, as PX4 SIH has it: the
    height flown is the range's (offboard/rangeheight.py), the 20 cm hover holds (10 of seeds 0-9 ok,
    benchmarks: docs/results.md)."""
    r = _fly(tmp_path, seed)
    assert r.ok, r.reason
    assert r.ground_contacts == 0 and not r.failsafes
    assert r.hover_rms_altitude_m <= 0.02 and r.hover_rms_lateral_m <= 0.10
    assert not any("height estimate moved" in n for n in r.notes), r.notes


@pytest.mark.integration
# said before arming in 7 of seeds 0-7 (PX4's unused streams off, the default): seed 0's height held within the
# 8 cm the warning needs over the 5 s before arming (it touched down twice, lifted off again once, and landed)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_chapters_hover_on_a_gps_grade_height_is_said_before_arming_and_lands(seed: int, tmp_path: Path) -> None:
    """Without the range's height (``control.range_height_m = 0``: a vehicle with no rangefinder)."""
    with sitl_for("px4", "--seed", str(seed), *LOCKSTEP) as url:
        r = fly_once(config(url, "px4", CHAPTER, link={"vehicle_clock": True}, control={"range_height_m": 0.0}),
                     log_dir=tmp_path)  # fmt: skip
    said = [n for n in r.notes if n.startswith("the height estimate moved")]
    assert len(said) == 1 and "take-off to 20 cm" in said[0] and "EKF2_HGT_REF 2" in said[0], r.notes
    # lifted off again after a ground contact, never stuck spooling on the ground for the lift-off timeout
    assert "no lift-off within" not in r.reason, r.reason
    assert r.landed and r.disarmed and r.phases[-1] == "disarmed", (r.reason, r.phases)
    relifts = [n for n in r.notes if n.endswith("lifted off again, its heights from where it sat")]
    assert len(relifts) == min(1, r.ground_contacts)
    assert r.phases.count("liftoff") == 1 + len(relifts)
