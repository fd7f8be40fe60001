"""The service flies the mission against the built-in SITL over UDP/TCP on loopback, in lockstep: both autopilot
flavours and all three plants take off to 1 m, hover, make a 2 m lateral step, land and disarm."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import pytest

from pvtol_mav.logs import plot_flight, read_log
from tests.offboard.harness import MOCAP, ROOT, config, fly_once, sitl_for, tlog_kinds

pytestmark = pytest.mark.integration
LOCKSTEP = ("--lockstep", "--speedup", "0")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("plant", ["quad", "pvtol", "jsbsim"])
def test_mission_on_every_flavour_and_plant(autopilot: str, plant: str, tmp_path: Path) -> None:
    with sitl_for(autopilot, "--plant", plant, *MOCAP, *LOCKSTEP) as url:
        report = fly_once(config(url, autopilot), log_dir=tmp_path)
    assert report.ok, report.reason
    assert report.phases[-5:] == ["hover", "trajectory", "land", "touchdown", "disarmed"]
    assert report.landed and report.disarmed and report.failsafes == []
    # hover with default settings: RMS lateral and altitude error <= 2 cm over 10 s after settling
    assert report.hover_rms_lateral_m <= 0.02 and report.hover_rms_altitude_m <= 0.02
    # the 2 m step settles within 5 cm in <= 10 s, without exceeding the tilt limit
    assert report.step_settling_time_s <= 10.0 and report.final_error_lateral_m < 0.05
    assert report.max_roll_deg < 35.0
    assert report.setpoint_rate_hz == pytest.approx(50.0, rel=0.05)
    log = read_log(tmp_path)
    assert max(log["lat_m"]) == pytest.approx(2.0, abs=0.1)  # positive roll moved it to +lateral: signs agree
    assert all(math.isfinite(v) for v in log["sp_thrust"]) and max(log["sp_thrust"]) <= 1.0
    assert (tmp_path / "flight.tlog").stat().st_size > 10_000
    assert plot_flight(tmp_path).stat().st_size > 10_000
    if (autopilot, plant) == ("px4", "quad"):  # what pymavlink's own reader makes of the tlog: both directions
        kinds = tlog_kinds(tmp_path / "flight.tlog")
        assert kinds["LOCAL_POSITION_NED"] > 1000 and kinds["SET_ATTITUDE_TARGET"] > 1000 and kinds["HEARTBEAT"] > 10


def test_a_4m_step_is_flown(tmp_path: Path) -> None:
    """Twice the default step (the saturated law crosses it at 0.4 m/s: 16 s to settle): the vehicle is over 1 m off
    the new reference for over a quarter of hover and trajectory on its way there, which the report counts as flying
    it (it closes on the reference)."""
    with sitl_for("px4", *MOCAP, *LOCKSTEP) as url:
        report = fly_once(config(url, "px4", mission={"step_m": 4.0, "trajectory_s": 16.0}), log_dir=tmp_path)
    assert report.ok, report.reason
    assert report.final_error_lateral_m < 0.05 and report.step_settling_time_s <= 14.0
    log = read_log(tmp_path)
    assert max(log["lat_m"]) == pytest.approx(4.0, abs=0.15)
    far = [abs(x - r) > 1.0 for x, r, ph in zip(log["lat_m"], log["ref_lat_m"], log["phase"], strict=True)
           if ph in ("hover", "trajectory")]  # fmt: skip
    assert sum(far) / len(far) > 0.2  # what the report once took for a flight not flown
    assert report.off_reference_share < 0.05  # off and not closing: the second or so the step takes to get going


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_service_flies_from_the_real_boot_at_a_speedup(autopilot: str, tmp_path: Path) -> None:
    """The built-in SITL's default boot, the real SITLs' timeline (sitl.boot), at x5: ArduCopter arms in
    GUIDED_NOGPS at 22.6 s but has a position only from 41 s; PX4 dead-reckons and resets its local position when it
    fuses GPS at 33.3 s. The service waits for the autopilot's verdict and flies the mission from there."""
    speedup = 5.0
    # PX4's offboard-loss timeout (1 s) is 0.2 s of wall time at x5: a busy machine's stall (its suite's other
    # worker) once sent the vehicle to AUTO.LAND; this test is not about that timeout (tests/offboard/harness.py)
    patient = ("--param", "COM_OF_LOSS_T=5") if autopilot == "px4" else ()
    with sitl_for(autopilot, "--speedup", f"{speedup:g}", *MOCAP, *patient, real_boot=True) as url:
        report = fly_once(config(url, autopilot, link={"time_scale": speedup}), log_dir=tmp_path)
    assert report.ok, report.reason
    ready_s = {"ardupilot": 41.0, "px4": 34.3}[autopilot]  # the boot's end [vehicle s from the SITL's start]
    # from the service's connection, a second or two of wall time (x5) after the start, to the verdict (settled)
    assert ready_s - 15.0 <= report.ready_after_s <= ready_s + 10.0
    if autopilot == "px4":
        assert report.estimate_resets >= 1  # the GPS-fusion reset, seen on the ground before "ready"
    assert report.hover_rms_lateral_m <= 0.02 and report.hover_rms_altitude_m <= 0.02


def test_px4_refusals_carry_the_events_text(caplog: pytest.LogCaptureFixture) -> None:
    """The built-in PX4 flavour says why it refuses as PX4 v1.15 does, in events (sitl.px4_events) and no
    STATUSTEXT: a service that does not wait for the autopilot's verdict (readiness checks off) is refused until the
    boot's end (34.3 s) with "Arming denied: ...", read with the metadata bundled with the service."""
    speedup = 5.0
    caplog.set_level(logging.INFO)
    readiness = {"require_prearm": False, "require_estimator": False}
    with sitl_for("px4", "--speedup", f"{speedup:g}", *MOCAP, real_boot=True) as url:
        report = fly_once(config(url, "px4", link={"time_scale": speedup}, readiness=readiness))
    said = [r.getMessage() for r in caplog.records if r.getMessage().startswith("autopilot says: ")]
    assert "autopilot says: No valid global position estimate" in said  # the boot's arming-check report
    assert "autopilot says: Armed by external command" in said
    assert report.arming_refusals, report.reason
    assert all("Arming denied: Resolve system health failures first" in r for r in report.arming_refusals)
    assert len(report.arming_refusals) >= 3  # retried from ~4 s (3 s settled) to the boot's end at 34.3 s


def test_chapter_71ms_example_with_5mm_noise() -> None:
    """Section 2.4.1: T = 71 ms, backward differences, hover at 0.20 m, position noise 5 mm (the polhemus preset).
    The chapter reports 2-4 cm laterally and 3-4 cm in altitude on its hardware."""
    with sitl_for("px4", "--sensors", "polhemus", "--seed", "4", *LOCKSTEP) as url:
        report = fly_once(config(url, "px4", ROOT / "examples" / "chapter-71ms.toml"))
    assert report.ok, report.reason
    assert report.setpoint_rate_hz == pytest.approx(1 / 0.071, rel=0.05)
    assert report.hover_rms_lateral_m <= 0.02
    assert report.hover_rms_altitude_m <= 0.03


def test_mavsdk_backend_flies_the_same_mission(tmp_path: Path) -> None:
    """MAVSDK 4.x carries the link (mavlink_direct); setpoints are only those the control tick computed."""
    with sitl_for("px4", *MOCAP, *LOCKSTEP) as url:
        report = fly_once(config(url, "px4", link={"backend": "mavsdk"}), log_dir=tmp_path)
    assert report.ok, report.reason
    assert report.hover_rms_lateral_m <= 0.02 and report.hover_rms_altitude_m <= 0.02
    assert report.step_settling_time_s <= 10.0
    # the tlog (written by the backend's proxy, MAVSDK's own frames among them) as pymavlink's reader sees it
    kinds = tlog_kinds(tmp_path / "flight.tlog")
    assert kinds["LOCAL_POSITION_NED"] > 1000 and kinds["SET_ATTITUDE_TARGET"] > 1000 and kinds["HEARTBEAT"] > 10
