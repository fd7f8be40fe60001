"""The mission against the real autopilots' SITLs, each from a cold boot (no manual wait): ArduCopter with both
meanings of ``thrust`` (GUID_OPTIONS 0: a climb rate; 8: a thrust) and PX4 v1.15 with SIH.

Run when the environment names the binaries (see README, "Flying the real SITLs"):
``PVTOL_ARDUCOPTER=…/build/sitl/bin/arducopter`` (and ``PVTOL_ARDUCOPTER_DEFAULTS=…/copter.parm`` if it is not
in the source tree beside it), ``PVTOL_PX4_BUILD=…/build/px4_sitl_default``. Skipped otherwise (CI has neither).
They run in real time (ArduCopter's EKF uses GPS ~41 s after boot, PX4's ~36 s): about 90 s each.

The bounds are the issue's goals where the service meets them on these SITLs, and the measured figure with a
margin where it does not yet (said so at each); the autopilots' own controllers' figures on the same mission
come from ``python -m benchmarks.native_vs_law``.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from benchmarks import real_sitl
from pvtol_mav.config import load_config
from pvtol_mav.offboard.report import Report
from pvtol_mav.runner import fly

pytestmark = pytest.mark.real_sitl
ROOT = Path(__file__).resolve().parents[2]
needs_arducopter = pytest.mark.skipif(real_sitl.arducopter_binary() is None,
                                      reason="PVTOL_ARDUCOPTER does not name an arducopter SITL binary")  # fmt: skip
needs_px4 = pytest.mark.skipif(real_sitl.px4_build() is None,
                               reason="PVTOL_PX4_BUILD does not name a PX4 build/px4_sitl_default")  # fmt: skip


def _fly(sitl: real_sitl.RealSitl, tmp: Path, config: Path | None = None, **sections: dict[str, object]) -> Report:
    cfg = load_config(config, sitl.overrides(**sections))
    return asyncio.run(asyncio.wait_for(fly(cfg, log_dir=tmp, report_path=tmp / "report.json"), 400.0))


@needs_arducopter
@pytest.mark.parametrize("guid_options", [0, 8])
def test_arducopter_flies_the_mission_from_power_on(tmp_path: Path, guid_options: int) -> None:
    with real_sitl.arducopter(1.0, instance=2, params={"GUID_OPTIONS": guid_options},
                              log=tmp_path / "sitl.log") as sitl:  # fmt: skip
        r = _fly(sitl, tmp_path)
    assert r.ok, r.reason
    assert not r.failsafes and r.ground_contacts == 0
    # the goals; measured (GUID_OPTIONS 0 / 8, 3 cold boots each): take-off overshoot 4.3-4.4 / 4.5-4.6 cm
    # (its own: 4.6-5.3 cm; before the re-plan, the linear thrust and the ground's climb taken back: 8-9 cm)
    assert r.takeoff_overshoot_m <= 0.05
    assert r.hover_rms_lateral_m <= 0.016  # ArduCopter's own, 1.6 cm on this machine; 0.85 / 1.5 cm measured
    assert abs(r.steady_lateral_offset_m) <= 0.01  # 0.33 / 0.95 cm measured (the pure law: ~3.5 cm)
    assert r.hover_rms_altitude_m <= 0.01  # 0.25 / 0.46 cm measured (its own: 0.6 cm)
    assert r.step_settling_time_s <= 5.0  # 4.96 / 4.85 s measured (its own: 4.5-4.8 s)


@needs_arducopter
def test_arducopter_chapter_example_hovers_at_20_cm(tmp_path: Path) -> None:
    with real_sitl.arducopter(1.0, instance=2, params={"GUID_OPTIONS": 8}, log=tmp_path / "sitl.log") as sitl:
        r = _fly(sitl, tmp_path, ROOT / "examples" / "chapter-71ms.toml")
    assert r.ok, r.reason  # it stayed up: a vehicle on the ground during hover is not ok
    assert r.ground_contacts == 0
    assert r.hover_rms_lateral_m <= 0.02 and r.hover_rms_altitude_m <= 0.02  # 0.5 and 0.5 cm measured


@needs_px4
def test_px4_sih_flies_the_mission_from_power_on(tmp_path: Path) -> None:
    with real_sitl.px4_sih(1.0, log=tmp_path / "sitl.log") as sitl:
        # velocities from the positions: SIH's GPS-grade estimate drifts against its own velocity during the
        # step (with the autopilot's velocity the step ended 0.9 m short, and the report said so: not ok)
        r = _fly(sitl, tmp_path, control={"estimator": "filtered"})
    assert r.ok, r.reason
    assert not [f for f in r.failsafes if f.kind in ("geofence", "estimate_reset")]  # the GPS-fusion jump
    assert r.estimate_resets >= 1  # ... was seen, on the ground, before the verdict "ready"
    assert r.takeoff_overshoot_m <= 0.10  # goal: 10 cm (PX4's own: 0.3-0.65 m)
    assert r.hover_rms_altitude_m <= 0.10  # PX4's own: 0.25-0.4 m on the same GPS-grade estimate
    assert r.hover_rms_lateral_m <= 0.40  # PX4's own: 0.4-0.8 m
