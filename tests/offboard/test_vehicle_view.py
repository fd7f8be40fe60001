"""The vehicle view's pure parts: the autopilot's readiness verdict as PX4 and ArduPilot really report it,
estimator-reset detection, lift-off and ground contact, the trims, and the take-off re-timing."""

from __future__ import annotations

import math

import pytest

from pvtol_mav.link.dialects import ArduPilotDialect, Px4Dialect
from pvtol_mav.link.samples import PositionSample
from pvtol_mav.model.units import Scaling
from pvtol_mav.offboard.liftoff import GroundContact, GroundWander, Liftoff
from pvtol_mav.offboard.mission import Mission
from pvtol_mav.offboard.readiness import PREARM_CHECK, Readiness
from pvtol_mav.offboard.resets import ResetDetector
from pvtol_mav.offboard.spec import MissionSpec, TrimSpec
from pvtol_mav.offboard.trim import Trim

ESTIMATOR_MESSAGE = {"ardupilot": ArduPilotDialect.estimator_message, "px4": Px4Dialect.estimator_message}


def _ready(ap: str, flags: int, present: int, enabled: int, health: int, settle: float = 0.0) -> Readiness:
    r = Readiness(ESTIMATOR_MESSAGE[ap], settle)
    r.position()
    r.estimator(flags)
    r.sys_status(present, enabled, health)
    return r


def test_arducopter_steady_state_flags_are_ready_without_the_agl_bit() -> None:
    # ArduCopter's EKF3 without a rangefinder reports 0x33f for ever (no POS_VERT_AGL 0x40), pre-arm bit set
    r = _ready("ardupilot", 0x33F, PREARM_CHECK, PREARM_CHECK, PREARM_CHECK)
    assert r.update(0.0).ready


@pytest.mark.parametrize(("flags", "why"), [(0x400, "uninitialised|missing"), (0xA7, "missing 0x8")])
def test_arducopter_aligning_flags_are_not_ready(flags: int, why: str) -> None:
    v = _ready("ardupilot", flags, PREARM_CHECK, PREARM_CHECK, PREARM_CHECK).update(0.0)
    assert not v.ready
    assert any(w in v.reason for w in why.split("|"))


def test_arducopter_prearm_failing_is_not_ready_and_no_arming_checks_is() -> None:
    assert "pre-arm" in _ready("ardupilot", 0x33F, PREARM_CHECK, PREARM_CHECK, 0).update(0.0).reason
    # ARMING_CHECK = 0: the bit is present but not enabled, and never healthy: nothing to wait for
    assert _ready("ardupilot", 0x33F, PREARM_CHECK, 0, 0).update(0.0).ready


def test_px4_dead_reckoning_is_not_ready_and_gps_fusion_is() -> None:
    # PX4 SIH before GPS fusion: 0xe4 (no attitude bit, constant-position mode), LOCAL_POSITION_NED streaming
    v = _ready("px4", 0xE4, 0, 0, PREARM_CHECK).update(0.0)
    assert not v.ready and "missing" in v.reason
    assert "constant-position" in _ready("px4", 0x3FF, 0, 0, PREARM_CHECK).update(0.0).reason
    assert _ready("px4", 0x37F, 0, 0, PREARM_CHECK).update(0.0).ready
    assert not _ready("px4", 0x37F, 0, 0, 0).update(0.0).ready  # PX4 sets only the health bit


def test_verdict_must_hold_for_the_settling_time_and_a_reset_restarts_it() -> None:
    r = _ready("px4", 0x37F, 0, 0, PREARM_CHECK, settle=3.0)
    assert not r.update(10.0).ready
    assert not r.update(12.9).ready
    assert r.update(13.0).ready and r.ready_at_s == 13.0
    r.restart()
    assert not r.update(13.1).ready
    r.sys_status(0, 0, 0)  # PX4's pre-arm bit flickers after GPS fusion: the wait starts again
    assert not r.update(20.0).ready
    r.sys_status(0, 0, PREARM_CHECK)
    assert not r.update(21.0).ready and r.update(24.0).ready


def test_no_messages_yet_says_which_is_missing() -> None:
    r = Readiness(ESTIMATOR_MESSAGE["ardupilot"], 0.0)
    assert "LOCAL_POSITION_NED" in r.update(0.0).reason
    r.position()
    assert "EKF_STATUS_REPORT" in r.update(0.0).reason
    r.estimator(0x33F)
    assert "SYS_STATUS" in r.update(0.0).reason


def _pos(t: float, n: float, e: float, d: float, vn: float = 0.0, ve: float = 0.0, vd: float = 0.0) -> PositionSample:
    return PositionSample(t, n, e, d, vn, ve, vd)


def test_reset_is_a_jump_the_velocity_does_not_explain() -> None:
    det = ResetDetector(0.3)
    assert det.update(_pos(0.0, 0.0, 0.0, 0.0, ve=3.0)) is None
    # 3 m/s east for 20 ms: 6 cm, explained
    assert det.update(_pos(0.02, 0.0, 0.06, 0.0, ve=3.0)) is None
    # PX4's GPS fusion start: -17.6, -46.2 -> -0.6, 0.7 in one 32 ms sample
    det2 = ResetDetector(0.3)
    det2.update(_pos(32.78, -17.57, -46.15, 0.23))
    ev = det2.update(_pos(32.812, -0.63, 0.70, 0.23))
    assert ev is not None
    assert ev.size_m == pytest.approx(math.hypot(16.94, 46.85), abs=0.01)
    assert det2.count == 1


def test_long_gap_allows_for_acceleration() -> None:
    det = ResetDetector(0.3)
    det.update(_pos(0.0, 0.0, 0.0, 0.0))
    # 0.5 s without samples (a lossy link), a hard brake: 1 m unexplained by the mean velocity, under 2 g
    assert det.update(_pos(0.5, 0.0, 1.0, 0.0)) is None


def test_liftoff_and_ground_contact() -> None:
    lo = Liftoff(0.04, ground_up_m=0.01)
    assert not lo.update(1.0, 0.04)
    assert lo.update(1.2, 0.05) and lo.lifted_at_s == 1.2
    assert lo.update(1.3, 0.0)  # latched
    gc = GroundContact(hold_s=1.0)
    assert not gc.update(0.0, 0.01, 0.2, 2)
    assert not gc.update(0.9, 0.01, 0.2, 2)
    assert gc.update(1.0, 0.01, 0.2, 2)  # 20 cm reference, 1 cm up for 1 s
    gc.reset()
    assert not gc.update(2.0, 0.5, 1.0, 2)  # half-way: not on the ground
    # the autopilot says on the ground: at once (its land detector has held its verdict; PX4 disarms 2 s after it)
    assert gc.update(3.0, 0.5, 1.0, 1)
    assert not gc.update(4.0, 0.5, 0.05, 1)  # the reference on the ground itself (a take-off's start): no contact


def test_a_height_that_wanders_up_on_a_sitting_vehicle_is_no_liftoff_again_while_the_autopilot_says_on_ground() -> None:
    lo = Liftoff(0.04, gated=True)  # after a ground contact
    assert not lo.update(1.0, 0.30, landed_state=1)  # a GPS-grade height 30 cm up, the autopilot: on the ground
    assert lo.lifted_at_s is None
    assert lo.update(1.5, 0.05, landed_state=2) and lo.lifted_at_s == 1.5  # its land detector let go: lift-off
    assert Liftoff(0.04, gated=True).update(0.0, 0.05)  # no landed state reported (0): the estimate decides
    assert Liftoff(0.04).update(0.0, 0.05, landed_state=1)  # the first lift-off: the estimate's alone


def test_the_height_estimate_moving_on_the_ground_is_said_before_a_takeoff_it_cannot_hold() -> None:
    still, wander = GroundWander(), GroundWander()
    for i in range(71):  # 5 s at 71 ms
        t = i * 0.071
        still.add(t, 0.005 * (-1) ** i)  # a tracker's 5 mm of white noise: averaged away
        wander.add(t, 0.15 * math.sin(t / 1.5))  # a GPS-grade height: 15 cm of slow wander
    moved_still, span = still.moved_m() or (math.nan, 0.0)
    assert moved_still < 0.005 and span == pytest.approx(4.97, abs=0.01)
    assert still.verdict(0.2) is None
    moved, _ = wander.moved_m() or (math.nan, 0.0)
    assert 0.15 < moved < 0.3
    said = wander.verdict(0.2)
    assert said is not None and "take-off to 20 cm" in said and "EKF2_HGT_REF 2" in said, said
    assert wander.verdict(1.0) is None  # 1 m: 40 % of it not reached
    wander.clear()
    assert wander.moved_m() is None and wander.verdict(0.2) is None
    short = GroundWander()
    for i in range(10):  # 0.64 s: too short to judge
        short.add(i * 0.071, 0.3 * i)
    assert short.verdict(0.2) is None


def test_takeoff_ramp_time_at_height_inverts_the_reference() -> None:
    m = Mission(MissionSpec(takeoff_alt_m=1.0, takeoff_ramp_s=4.0), Scaling(1.0))
    for h in (0.04, 0.2, 0.5, 0.9):
        t = m.time_at_height(h)
        assert m.reference_si(t)[1] == pytest.approx(h, abs=1e-6)
    assert m.time_at_height(-0.1) == 0.0 and m.time_at_height(2.0) == 4.0


def _lateral_loop(trim: Trim | None, bias_rad: float, duration_s: float, length_m: float = 1.0) -> float:
    """The linearised lateral loop (2.63) inside its saturations, (s + 1)^4 in normalised time, with a roll
    that holds still at ``-bias`` (an attitude-estimate bias): the lateral offset at the end [m]."""
    T0 = Scaling(length_m).time_s
    x = xd = phi = phid = 0.0  # normalised; phi measured
    dt = 0.01
    for _ in range(int(duration_s / (dt * T0))):
        b = trim.roll_rad if trim is not None else 0.0
        ph = phi + b
        u2 = -(6 * ph + 4 * phid - 4 * xd - x)
        xdd = -(phi + bias_rad)  # the true roll is the measured one plus the bias
        x, xd, phi, phid = x + xd * dt, xd + xdd * dt, phi + phid * dt, phid + u2 * dt
        if trim is not None:
            trim.update(-x * length_m, 0.0, dt * T0, flown=True, learn_hover=False, v_lat_m_s=-xd * length_m / T0)
    return -x * length_m


def test_roll_trim_removes_the_steady_offset_of_a_roll_bias() -> None:
    bias = math.radians(0.3)
    pure = _lateral_loop(None, bias, 40.0)
    assert pure == pytest.approx(6 * bias * 1.0, rel=0.02)  # 3.1 cm: the chapter's law alone
    trim = Trim(TrimSpec(lateral_time_s=4.0), 1.0, estimate_hover=False)
    assert abs(_lateral_loop(trim, bias, 40.0)) < 1e-3  # below 1 mm after 10 time constants
    assert trim.roll_rad == pytest.approx(bias, rel=0.05)


def test_roll_trim_takes_out_a_bias_that_holds_the_vehicle_beyond_the_window() -> None:
    bias = math.radians(2.0)  # a GPS-grade attitude estimate's bias: the pure law settles 21 cm off
    assert _lateral_loop(None, bias, 40.0) == pytest.approx(6 * bias, rel=0.02)
    trim = Trim(TrimSpec(lateral_time_s=4.0, window_m=0.1), 1.0, estimate_hover=False)
    assert abs(_lateral_loop(trim, bias, 60.0)) < 1e-3  # stopped short, then taken out: below 1 mm
    assert trim.roll_rad == pytest.approx(bias, rel=0.05)


def test_beyond_the_window_the_roll_trim_integrates_at_the_edge_rate_only_when_still() -> None:
    spec = TrimSpec(lateral_time_s=4.0, window_m=0.1)
    rate = 0.1 / (6 * 1.0 * 4.0)  # [rad/s]: the error counted at the window's edge
    for v, share in ((0.0, 1.0), (0.075, 0.5), (0.15, 0.0), (2.0, 0.0), (math.nan, 0.0)):
        t = Trim(spec, 1.0, estimate_hover=False)
        t.update(-3.0, 0.0, 1.0, flown=True, learn_hover=False, v_lat_m_s=v)
        assert t.roll_rad == pytest.approx(-rate * share, abs=1e-12), v
    inside = Trim(spec, 1.0, estimate_hover=False)
    inside.update(0.05, 0.0, 1.0, flown=True, learn_hover=False, v_lat_m_s=2.0)  # inside: speed does not matter
    assert inside.roll_rad == pytest.approx(0.05 / 24.0)


def test_trims_stay_in_their_bounds_and_off_when_disabled() -> None:
    t = Trim(TrimSpec(max_roll_deg=2.0, window_m=0.5), 1.0, estimate_hover=True)
    for _ in range(10_000):
        t.update(0.4, 0.4, 0.02, flown=True, learn_hover=True)
    assert t.roll_rad == pytest.approx(math.radians(2.0))
    assert t.thrust_scale == pytest.approx(1.3)
    t.update(-5.0, -5.0, 0.02, flown=True, learn_hover=False, v_lat_m_s=1.0)  # outside the window, on its way
    assert t.roll_rad == pytest.approx(math.radians(2.0))  # the roll trim holds
    off = Trim(TrimSpec(enabled=False), 1.0, estimate_hover=True)
    off.update(0.05, 0.05, 1.0, flown=True, learn_hover=True)
    assert (off.roll_rad, off.thrust_scale, off.climb_m_s) == (0.0, 1.0, 0.0)


def test_roll_trim_learns_in_the_takeoff_and_the_climb_trim_does_not() -> None:
    t = Trim(TrimSpec(lateral_time_s=4.0, altitude_time_s=3.0), 1.0, estimate_hover=False)
    for _ in range(100):  # 2 s of take-off, 2 cm off laterally and 5 cm low
        t.update(0.02, 0.05, 0.02, flown=False, learn_hover=True, lateral=True)
    assert t.roll_rad == pytest.approx(0.02 / (6 * 1.0 * 4.0) * 2.0, rel=1e-9)
    assert t.climb_m_s == 0.0
    t.update(0.02, 0.05, 0.02, flown=False, learn_hover=True)  # lateral defaults to flown: held
    assert t.roll_rad == pytest.approx(0.02 / 24.0 * 2.0, rel=1e-9)
