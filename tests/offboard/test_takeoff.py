"""The take-off after lift-off (offboard/takeoff.py): re-planned from the vehicle when it leaps, and, in
ArduPilot's climb-rate meaning, the climb asked for on the ground taken back.

The flights use the built-in SITL's quad with ArduPilot SITL's ground (``--ground-release 1.2``): the vehicle
sits while its upward speed builds and then leaves the ground at 1.2 m/s, as ArduCopter's SITL does."""

from __future__ import annotations

from pathlib import Path

import pytest

from pvtol_mav.logs import read_log
from pvtol_mav.model.units import Scaling
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.liftoff import LEAP_CLIMB_M_S
from pvtol_mav.offboard.mission import Mission
from pvtol_mav.offboard.spec import MissionSpec
from pvtol_mav.offboard.takeoff import MAX_REPLANS, ClimbWindup, TakeoffShaper
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for

LOCKSTEP = ("--lockstep", "--speedup", "0")
LEAP = ("--ground-release", "1.2")


def _state(t_s: float, up_m: float, v_up_m_s: float) -> PlaneState:
    return PlaneState(t_s, 0.0, 0.0, up_m, v_up_m_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_windup_counts_what_was_asked_and_not_climbed_and_takes_it_back() -> None:
    w = ClimbWindup(unwind_s=0.4)
    for _ in range(50):  # 1 s on the ground before the autopilot integrates: not counted
        w.spooling(0.3, 0.02, 0.0, integrating=False)
    for _ in range(100):  # 2 s of 0.3 m/s asked while it rose 5 cm
        w.spooling(0.3, 0.02, 0.0, integrating=True)
    assert w.lifted(0.05) == pytest.approx(0.55, abs=1e-9)
    taken = sum(w.take_back(0.02) * 0.02 for _ in range(200))  # 4 s = 10 time constants
    assert taken == pytest.approx(0.55, rel=1e-3)
    assert w.take_back(0.02) * 0.02 < 1e-4
    assert ClimbWindup(0.4).lifted(0.3) == 0.0  # nothing asked: nothing to take back


def test_shaper_replans_a_leap_low_and_a_few_times_only() -> None:
    m = Mission(MissionSpec(takeoff_alt_m=1.0, takeoff_ramp_s=4.0), Scaling(1.0))
    sh = TakeoffShaper(dv_m_s=0.25, decel_m_s2=3.0)
    ff, _, _ = m.at(0.8)
    assert not sh.reshape(m, 0.8, _state(10.0, 0.05, 0.2), ff)  # within 0.25 m/s of the ramp
    assert sh.reshape(m, 0.8, _state(10.0, 0.05, 1.2), ff)  # a leap: re-planned from the vehicle
    ff2, _, up = m.at(0.8)
    sc = Scaling(1.0)
    assert up == pytest.approx(0.05) and float(ff2.y_r_dot) * sc.length_m / sc.time_s == pytest.approx(1.2)
    peak = max(m.reference_si(0.8 + 0.01 * k)[1] for k in range(400))
    assert peak <= 1.0 + 1e-9  # the re-planned take-off never passes the take-off height
    assert not sh.reshape(m, 0.81, _state(10.01, 0.06, 3.0), ff)  # 10 ms later: too soon
    assert not sh.reshape(m, 1.5, _state(11.0, 0.6, 3.0), ff)  # above half the take-off height: never
    for k in range(10):
        sh.ahead(20.0 + k, 5.0, 0.0)
    assert sh.replans == MAX_REPLANS


@pytest.mark.integration
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_leap_off_the_ground_does_not_overshoot_the_takeoff(autopilot: str, tmp_path: Path) -> None:
    """PX4 flavour (a thrust): the leap at 1.2 m/s is re-planned, and the re-planned reference never passes the
    take-off height (it is not dragged up by the vehicle). ArduPilot's (GUID_OPTIONS 0: a climb rate): its own
    altitude loop (AC_PosControl's) takes the leap back, no re-plan."""
    # ArduPilot's: ArduCopter SITL's EKF3 estimate too (the ``ekf3`` preset: it climbs a little while the ground
    # holds the vehicle, so the service's take-off starts before the leap, as on ArduCopter's SITL: 4.2 cm there,
    # docs/fidelity.md); with a motion-capture estimate the leap comes all as a surprise
    sensors = ("--sensors", "ekf3") if autopilot == "ardupilot" else MOCAP
    with sitl_for(autopilot, *LEAP, *sensors, *LOCKSTEP) as url:
        r = fly_once(config(url, autopilot), log_dir=tmp_path)
    assert r.ok, r.reason
    log = read_log(tmp_path)
    takeoff = [i for i, ph in enumerate(log["phase"]) if ph == "takeoff"]
    assert max(log["v_up_m_s"][i] for i in takeoff) >= 0.9  # it did leap
    assert (1 <= r.takeoff_replans <= MAX_REPLANS) if autopilot == "px4" else r.takeoff_replans == 0
    assert max(log["ref_up_m"]) <= 1.0 + 1e-6
    assert r.takeoff_overshoot_m <= 0.05  # the goal of issue 9
    assert r.hover_rms_altitude_m <= 0.01


def test_a_leap_too_fast_to_replan_at_a_low_takeoff_is_braked_at_once_then_replanned() -> None:
    """A 20 cm take-off (the chapter's): a leap seen at 14 cm climbing 0.37 m/s (the estimate still catching up with
    the 1.2 m/s of ArduCopter SITL's leap) is braked at the full brake while its climb rate rises, then at what
    stops it at the take-off height, then re-planned from where the brake leaves it."""
    m = Mission(MissionSpec(takeoff_alt_m=0.2, takeoff_ramp_s=3.0, hover_s=20.0, trajectory="none"), Scaling(1.0))
    sh = TakeoffShaper(dv_m_s=0.25, decel_m_s2=3.0, brake_max_m_s2=8.0)
    ff, _, _ = m.at(2.3)
    assert not sh.reshape(m, 2.3, _state(50.10, 0.137, 0.366), ff) and sh.braking and sh.brake_m_s2 == 8.0
    assert not sh.reshape(m, 2.37, _state(50.17, 0.175, 0.74), ff) and sh.brake_m_s2 == 8.0  # still rising
    assert not sh.reshape(m, 2.44, _state(50.24, 0.15, 0.5), ff)  # falling: what stops it at 20 cm, with margin
    assert sh.brake_m_s2 == pytest.approx(min(8.0, 1.25 * 0.5**2 / (2 * 0.05)))
    assert sh.reshape(m, 2.51, _state(50.31, 0.17, 0.15), ff) and not sh.braking and sh.brake_m_s2 is None
    _, _, up = m.at(2.51)
    assert up == pytest.approx(0.17)
    assert sh.replans == 1
    climb = TakeoffShaper(dv_m_s=0.25, decel_m_s2=3.0, enabled=False)  # the autopilot flies its own altitude
    assert not climb.reshape(m, 2.3, _state(50.10, 0.137, 0.9), ff) and climb.brake_m_s2 is None
    # over a long round trip no brake (its thrust floor and its release both come late): above the low part of
    # the take-off the law flies it; below, re-planned
    slow = TakeoffShaper(dv_m_s=0.25, decel_m_s2=3.0, brake_max_m_s2=8.0, round_trip_s=0.4)
    assert not slow.reshape(m, 2.3, _state(50.10, 0.137, 0.366), ff) and not slow.braking
    assert slow.brake_m_s2 is None and slow.replans == 0
    assert slow.reshape(m, 2.3, _state(50.10, 0.08, 0.9), ff) and not slow.braking and slow.replans == 1


@pytest.mark.integration
def test_the_chapters_20_cm_takeoff_on_the_builtin_ardupilot_thrust_meaning(tmp_path: Path) -> None:
    """examples/chapter-71ms.toml (20 cm, T = 71 ms, backward differences) on the built-in ArduPilot flavour with
    its SITL's ground and EKF3 estimate (the defaults on its quad) and GUID_OPTIONS 8 (a thrust). Its lift-off waits
    for the leap (the estimate creeping up on the held vehicle is no lift-off): the first law sample climbs at
    0.25 m/s or more. Measured: 0.26 cm past the take-off height, hover 0.40 / 0.08 cm RMS (lateral / altitude);
    before the lift-off waited for the leap, 3.3 cm and 0.4 / 2.1 cm (the real SITL: 2.9-3.4 cm, 0.54 / 0.20 cm)."""
    with sitl_for("ardupilot", "--param", "GUID_OPTIONS=8", *LOCKSTEP) as url:
        r = fly_once(config(url, "ardupilot", Path(__file__).parents[2] / "examples" / "chapter-71ms.toml"),
                     log_dir=tmp_path)  # fmt: skip
    assert r.ok, r.reason
    log = read_log(tmp_path)
    assert log["v_up_m_s"][0] >= LEAP_CLIMB_M_S and log["phase"][0] == "takeoff"
    assert r.takeoff_overshoot_m <= 0.05  # issue 19's goal
    assert r.hover_rms_lateral_m <= 0.01 and r.hover_rms_altitude_m <= 0.01
