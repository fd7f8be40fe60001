"""The mission against the real autopilots' SITLs, each from a cold boot (no manual wait): ArduCopter with both
meanings of ``thrust`` (GUID_OPTIONS 0: a climb rate; 8: a thrust) and PX4 v1.15 with SIH.

Run when the environment names the binaries (see docs/tutorials/real-sitl.md):
``PVTOL_ARDUCOPTER=…/build/sitl/bin/arducopter`` (and ``PVTOL_ARDUCOPTER_DEFAULTS=…/copter.parm`` if it is not
in the source tree beside it), ``PVTOL_PX4_BUILD=…/build/px4_sitl_default``. Skipped otherwise (CI has neither).
They run in real time (ArduCopter's EKF uses GPS ~41 s after boot, PX4's ~36 s): about 90 s each.

The bounds are the issue's goals where the service meets them on these SITLs, and the measured figure with a
margin where it does not yet (said so at each); the autopilots' own controllers' figures on the same mission
come from ``python -m benchmarks.native_vs_law``.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import real_sitl
from pvtol_mav.config import load_config
from pvtol_mav.logs import read_log
from pvtol_mav.offboard.report import Report
from pvtol_mav.runner import fly
from tests.real_sitl.sticks_pilot import Flown, GroundStation

# one worker flies them all, one after the other (the suite runs on two pytest-xdist workers): two real SITLs at
# once would share ports and the machine's two cores
pytestmark = [pytest.mark.real_sitl, pytest.mark.xdist_group("real_sitl")]
ROOT = Path(__file__).resolve().parents[2]
TUNE_TRIALS = 20  # the tuning's budget in the tuned-gains test: the smallest that measured better than the example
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
    # the goals; measured (GUID_OPTIONS 0 / 8, 3 cold boots each): take-off overshoot 4.3-4.4 / 0.16-0.19 cm
    # (its own: 4.6-5.3 cm; GUID_OPTIONS 8 before its lift-off waited for the leap: 4.5-4.7 cm)
    assert r.takeoff_overshoot_m <= 0.05
    assert r.hover_rms_lateral_m <= 0.016  # ArduCopter's own, 1.6 cm on this machine; 0.75-0.90 / 0.95-1.09 cm
    # the goal, 0.7 cm: 0.04-0.09 / 0.16-0.18 cm measured; before the roll trim learnt from the hover on and the
    # ground was asked for the attitude it sits at, 0.85-0.87 cm for GUID_OPTIONS 0 (the trim wound up by the
    # take-off's lateral transient) and 0.11-0.12 for 8 (the pure law: ~3.5 cm)
    assert abs(r.steady_lateral_offset_m) <= 0.007
    assert r.hover_rms_altitude_m <= 0.01  # 0.24-0.25 / 0.13-0.14 cm measured (its own: 0.6 cm)
    assert r.step_settling_time_s <= 5.0  # 4.90-4.96 / 4.92-4.97 s measured (its own: 4.5-4.8 s)


@needs_arducopter
def test_arducopter_chapter_example_hovers_at_20_cm(tmp_path: Path) -> None:
    with real_sitl.arducopter(1.0, instance=2, params={"GUID_OPTIONS": 8}, log=tmp_path / "sitl.log") as sitl:
        r = _fly(sitl, tmp_path, ROOT / "examples" / "chapter-71ms.toml")
    assert r.ok, r.reason  # it stayed up: a vehicle on the ground during hover is not ok
    assert r.ground_contacts == 0
    # issue 19's goals: measured over 3 cold boots, hover 0.54-0.55 / 0.20-0.21 cm RMS (lateral / altitude), the
    # take-off 2.9-3.4 cm past the 20 cm (before the lift-off waited for its SITL's leap: 6.6-7.3 cm)
    assert r.hover_rms_lateral_m <= 0.01 and r.hover_rms_altitude_m <= 0.01
    assert r.takeoff_overshoot_m <= 0.05


@needs_arducopter
def test_arducopter_gains_tuned_from_its_own_flight_hover_at_least_as_well(tmp_path: Path) -> None:
    """Issue 19's "gains from the user's own flight" on the real autopilot: the chapter's example flown, ``tune
    --from-log`` on its tlog at the chapter's 71 ms with a small budget, the tuned configuration flown from another
    cold boot; it hovers no worse than the example (docs/guide/tuning.md has the measured figures). Two flights and
    a 50 s tuning: ~4 min."""
    first, tune, second = tmp_path / "example", tmp_path / "tune", tmp_path / "tuned"
    first.mkdir()
    second.mkdir()
    with real_sitl.arducopter(1.0, instance=2, params={"GUID_OPTIONS": 8}, log=tmp_path / "sitl1.log") as sitl:
        example = _fly(sitl, first, ROOT / "examples" / "chapter-71ms.toml")
    assert example.ok, example.reason
    p = subprocess.run([sys.executable, "-m", "pvtol_mav", "tune", "--from-log", str(first / "flight.tlog"),
                        "--period-ms", "71", "--trials", str(TUNE_TRIALS), "--verify", "1", "--workers", "1",
                        "--quiet", "--out", str(tune / "tuned.toml")],
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    ident = json.loads((tune / "report.json").read_text())["identified"]
    # ArduCopter's roll answer to the service's setpoints (its ATC_INPUT_TC 0.15 s shapes them): theta 35-40 ms,
    # tau 103-138 ms, R^2 0.98-0.99 measured; the fit over the roll on the ground after touchdown gave 0 and 302 ms
    assert 0.015 <= ident["delay_s"] <= 0.07 and 0.06 <= ident["tau_s"] <= 0.20 and ident["fit_r2"] > 0.9, ident
    assert 0.30 <= ident["hover_thrust"] <= 0.45, ident  # the thrust sent hovering: 0.367 measured
    with real_sitl.arducopter(1.0, instance=2, params={"GUID_OPTIONS": 8}, log=tmp_path / "sitl2.log") as sitl:
        tuned = _fly(sitl, second, tune / "tuned.toml")
    assert tuned.ok, tuned.reason
    assert tuned.ground_contacts == 0
    # measured (cold boots): the example 0.43-0.45 cm lateral, 1.1-1.2 cm altitude; tuned 0.28-0.30 and 0.4-0.6 cm
    rms = [(r.hover_rms_lateral_m, r.hover_rms_altitude_m) for r in (tuned, example)]
    assert rms[0][0] <= rms[1][0] and rms[0][1] <= rms[1][1], f"tuned, example (lateral, altitude): {rms}"


@needs_px4
def test_px4_sih_flies_the_mission_from_power_on(tmp_path: Path) -> None:
    with real_sitl.px4_sih(1.0, log=tmp_path / "sitl.log", params=real_sitl.PX4_SIH_RANGE_AID_OFF) as sitl:
        # no configuration; PX4's range aid off, as the service asks before arming (the stock set-up: below).
        # SIH's GPS-grade velocities drift against its positions (0.5 m/s during the step, which then ended 0.8 m
        # short on them), and estimator "auto" takes the positions' rate once they do
        r = _fly(sitl, tmp_path)
    assert r.ok, r.reason
    assert not any("range aid" in n for n in r.notes), r.notes
    # without the range aid the estimate's height is still GPS-grade (within 0.3-0.6 m of SIH's truth): the
    # landing's touchdown was seen on the estimate with the vehicle still up, and the thrust's settle then saw it
    # fall and handed it to PX4's LAND, in 4 of 5 boots (2026-12-21: 3 of 3 with its unused streams off, 1 of 2 kept)
    assert r.landed and r.disarmed and r.phases[-1] == "disarmed", (r.reason, r.phases)
    assert r.final_error_lateral_m <= 0.20  # the report's own rule; the goal, 10 cm, is a median (native_vs_law)
    assert not [f for f in r.failsafes if f.kind in ("geofence", "estimate_reset")]  # the GPS-fusion jump
    assert r.estimate_resets >= 1  # ... was seen, on the ground, before the verdict "ready"
    assert r.takeoff_overshoot_m <= 0.20  # one boot, GPS-grade (4-14 cm seen); the 10 cm goal is a median
    assert r.hover_rms_altitude_m <= 0.10  # PX4's own: 0.25-0.4 m on the same GPS-grade estimate
    assert r.hover_rms_lateral_m <= 0.40  # PX4's own: 0.4-0.8 m


@needs_px4
def test_px4_sih_stock_range_aid_is_said_before_arming_and_its_touchdown_is_checked(tmp_path: Path) -> None:
    """PX4's stock parameters: its conditional range aid's height sinks against SIH's truth (0.02-0.10 m/s while on),
    so the touchdown the estimate sees comes metres up (3.28 m once): said before arming, caught by the thrust's
    settle, landed by PX4's LAND, and the report says how far off the estimate was — never a vehicle dropped."""
    with real_sitl.px4_sih(1.0, log=tmp_path / "sitl.log") as sitl:  # stock parameters
        r = _fly(sitl, tmp_path)
    assert any(n.startswith("PX4's conditional range aid is on (EKF2_RNG_CTRL 1)") for n in r.notes), r.notes
    assert r.landed and r.disarmed
    assert not [f for f in r.failsafes if f.kind in ("geofence", "estimate_reset")]
    # the estimate's figures are not the vehicle's: ok or not, the report says why (a touchdown seen metres up, the
    # step's end short of its target on the sinking estimate); the flight's landing is never a drop
    assert r.ok or r.reason
    refuted = [n for n in r.notes if n.startswith("touchdown seen on the estimate")]
    assert not refuted or "the autopilot's LAND flew the rest" in refuted[0]


# ---- the pilot's sticks as the autopilot reads them (issue 18) --------------------------------------------------
MAX_PITCH_DEG = 15.0  # the service's full stick (pilot.max_pitch_deg, the default)


def _sticks_flight(sitl: real_sitl.RealSitl, tmp: Path, gs: GroundStation,
                   **sections: dict[str, object]) -> tuple[Report, dict[str, list[float]], Flown]:  # fmt: skip
    """The service in ``sticks`` mode hovering until the ground station takes the vehicle into the autopilot's own
    stick mode (the service then yields: mode_change); the ground station's stick in both."""
    r = _fly(sitl, tmp, pilot={"mode": "sticks"}, mission={"hover_s": 60.0, "trajectory": "none"}, **sections)
    flown = gs.wait(150.0)
    assert not flown.error, flown.error
    assert flown.service is not None and flown.own is not None, flown.log
    return r, read_log(tmp), flown


def _service_sp_deg(log: dict[str, list[float]], flown: Flown) -> float:
    """The service's mean pitch setpoint [deg] over the last half second of the stick."""
    w = flown.service
    assert w is not None
    sp = [p for t, p in zip(log["t_s"], log["sp_pitch_rad"], strict=True) if w.t1_s - 0.5 <= t <= w.t1_s]
    assert sp, "no setpoint while the stick was forward"
    return math.degrees(sum(sp) / len(sp))


@needs_arducopter
def test_arducopter_stick_pitches_the_service_as_its_own_alt_hold(tmp_path: Path) -> None:
    """A ground station's pitch stick at 1400 us (RC_CHANNELS_OVERRIDE channel 2, stock parameters): the service
    pitches nose down and goes forward, as ArduCopter's own ALT_HOLD does with the same stick right after; each by
    the same share of its full stick (the service's max_pitch_deg 15, ArduCopter's ANGLE_MAX 30 deg):
    (1480 - 1400) / 480 = 1/6 (norm_input_dz with RC2 1000-1500-2000 us and a dead zone of 20), to 0.02 of full
    stick. Measured: the service's setpoint -2.50 deg (the vehicle -2.51 deg, +0.46 m/s forward in the 1.5 s),
    ALT_HOLD -5.02 deg (+0.92 m/s)."""
    instance = 3
    with real_sitl.arducopter(1.0, instance=instance, log=tmp_path / "sitl.log") as sitl, \
            GroundStation(f"tcp:127.0.0.1:{5762 + 10 * instance}", "ardupilot", 1400, 1500, 1500) as gs:  # fmt: skip
        r, log, flown = _sticks_flight(sitl, tmp_path, gs)
    assert [f.kind for f in r.failsafes] == ["mode_change"], r.failsafes  # the ground station took it, nothing else
    assert any("pitch from RC channel 2" in n and "a low pulse is forward" in n for n in r.notes), r.notes
    assert flown.service is not None and flown.own is not None
    service_sp = _service_sp_deg(log, flown)
    service, own = flown.mean_pitch_deg(flown.service), flown.mean_pitch_deg(flown.own)
    print(f"ArduCopter, stick 1400 us: service setpoint {service_sp:.2f} deg, vehicle {service:.2f} deg, forward "
          f"+{flown.speed_gain(flown.service):.2f} m/s; ALT_HOLD {own:.2f} deg, "
          f"+{flown.speed_gain(flown.own):.2f} m/s")  # fmt: skip
    assert own < -1.0 and flown.speed_gain(flown.own) > 0.2  # ALT_HOLD: nose down, forward
    assert service_sp < -1.0 and service < -1.0 and flown.speed_gain(flown.service) > 0.1  # the service: the same
    assert service_sp / MAX_PITCH_DEG == pytest.approx(own / 30.0, abs=0.02)
    assert service_sp / MAX_PITCH_DEG == pytest.approx(-1 / 6, abs=0.005)


@needs_px4
def test_px4_stick_pitches_the_service_as_its_own_altctl(tmp_path: Path) -> None:
    """PX4 SIH's SITL takes a ground station's sticks as a joystick (COM_RC_IN_MODE 1; no RC map: an
    RC_CHANNELS_OVERRIDE moves nothing), and streams what it flies as MANUAL_CONTROL, which the service reads:
    MANUAL_CONTROL x = +200 (a fifth of full stick forward) pitches the service nose down, forward, as PX4's own
    ALTCTL does right after. Magnitudes: the service 0.2 x max_pitch_deg; ALTCTL tilts to atan(0.2 tan 35 deg)
    = 7.97 deg (StickTiltXY: the stick scales an acceleration, MPC_MAN_TILT_MAX 35), i.e. 0.228 of its 35 deg: the
    shares agree to 0.04 of full stick (PX4's STABILIZED, linear in the stick, would be 0.2). Measured: the
    service's setpoint -3.00 deg (the vehicle -2.97 deg, +0.41 m/s forward in the 1.5 s), ALTCTL -7.94 deg
    (+1.08 m/s)."""
    with real_sitl.px4_sih(1.0, log=tmp_path / "sitl.log") as sitl, \
            GroundStation("udpin:0.0.0.0:14550", "px4", 200, 0, 500) as gs:  # fmt: skip
        r, log, flown = _sticks_flight(sitl, tmp_path, gs)
    assert [f.kind for f in r.failsafes] == ["mode_change"], r.failsafes
    assert any("MANUAL_CONTROL" in n for n in r.notes), r.notes
    assert flown.service is not None and flown.own is not None
    service_sp = _service_sp_deg(log, flown)
    service, own = flown.mean_pitch_deg(flown.service), flown.mean_pitch_deg(flown.own)
    print(f"PX4 SIH, MANUAL_CONTROL x 200: service setpoint {service_sp:.2f} deg, vehicle {service:.2f} deg, "
          f"forward +{flown.speed_gain(flown.service):.2f} m/s; ALTCTL {own:.2f} deg, "
          f"+{flown.speed_gain(flown.own):.2f} m/s")  # fmt: skip
    assert own < -1.0 and flown.speed_gain(flown.own) > 0.2
    assert service_sp < -1.0 and service < -1.0 and flown.speed_gain(flown.service) > 0.1
    assert service_sp / MAX_PITCH_DEG == pytest.approx(-0.2, abs=0.005)
    assert own == pytest.approx(-math.degrees(math.atan(0.2 * math.tan(math.radians(35.0)))), abs=1.5)
    assert service_sp / MAX_PITCH_DEG == pytest.approx(own / 35.0, abs=0.04)
