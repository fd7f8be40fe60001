"""The spool-up's lift-off on ArduCopter (offboard/liftoff.py, controller.py, loop.py; docs/guide/flight.md,
"Lift-off"): the hover thrust bounded by what lifted the vehicle, no lift-off on an estimate that only creeps, and
no roll trim learnt from a take-off's transient."""

from __future__ import annotations

import pytest

from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.offboard.controller import LIFT_LAG_S, Controller
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.liftoff import LEAP_CLIMB_M_S, Liftoff
from pvtol_mav.offboard.spec import FlightSpec

HOVER = 0.39  # ArduCopter's MOT_THST_HOVER on its SITL (which hovers at ~0.36)


def _st(t_s: float, up_m: float = 0.0, v_up_m_s: float = 0.0, lat_m: float = 0.0) -> PlaneState:
    return PlaneState(t_s, lat_m, 0.0, up_m, v_up_m_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _controller() -> Controller:
    return Controller(FlightSpec(), HOVER, level_thrust=True, thrust_linear=True)


def test_a_lift_off_bounds_the_hover_thrust_from_above_by_the_ramp_then() -> None:
    """The ramp lifted the vehicle at 0.95 of the model's hover: the hover is at most 0.95 less the excess a
    lag-free vehicle needs to climb the lift-off height (0.0835 for 4 cm at 0.15/s); lifted at 1.3 (a late
    lift-off), the bound is above the model's hover and says nothing."""
    c = _controller()
    tk = FlightSpec().takeoff
    t_095 = (0.95 - tk.spool_u1_start) / tk.spool_u1_rate
    c.lifted_off(t_095)
    excess = (6.0 * tk.liftoff_height_m * tk.spool_u1_rate**2 / 9.80665) ** (1 / 3)
    assert c.trim.thrust_scale == pytest.approx(0.95 - excess, abs=1e-9)
    late = _controller()
    late.lifted_off((1.3 - tk.spool_u1_start) / tk.spool_u1_rate)
    assert late.trim.thrust_scale == 1.0


def test_where_the_estimate_first_climbed_bounds_the_hover_and_holds_it_through_the_takeoff() -> None:
    """ArduCopter's SITL holds the vehicle on the ground until it would rise at 1.2 m/s: the ramp goes on to 1.1 of
    the model's hover before it leaves, a bound of no use. Its estimate climbs (its IMU) once the thrust exceeds
    the weight: the ramp's value a lag before that bounds the hover (0.36 of 0.39 measured, the bound 0.363), and
    the take-off's learning stays under it."""
    c = _controller()
    c.arducopter_spool = True
    tk = FlightSpec().takeoff
    dt = 0.071
    seen_t = 1.0
    for k in range(40):
        t = k * dt
        c.spool(_st(t, 0.0, 0.0 if t < seen_t else 0.05), t, dt)
    c.lifted_off(40 * dt)
    first = next(k * dt for k in range(40) if k * dt >= seen_t)
    want = tk.spool_u1_start + tk.spool_u1_rate * (first - LIFT_LAG_S)
    assert c.trim.thrust_scale == pytest.approx(want, abs=1e-9)
    # in the take-off the reference runs 10 cm ahead (a vehicle still held): the hover is not learnt above it
    c.for_phase(integrate=False, learn_hover=True, takeoff=True)
    ff = FeedForward(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(30):
        c.tick(_st(10.0 + k * dt, 0.05), ff, 0.0, 0.15, dt)
    assert c.trim.thrust_scale == pytest.approx(want, abs=1e-9)
    c.for_phase(integrate=True, learn_hover=True)  # the hover: learnt freely
    for k in range(30):
        c.tick(_st(20.0 + k * dt, 0.05), ff, 0.0, 0.15, dt)
    assert c.trim.thrust_scale > want + 0.01
    # a climb before the ramp is under way (no thrust yet: ArduCopter holds it at zero) is noise, not lift
    early = _controller()
    early.arducopter_spool = True
    early.spool(_st(0.0, 0.0, 0.2), 0.1, dt)
    early.spool(_st(2.0, 0.0, 0.0), 2.0, dt)
    early.lifted_off(2.0)  # the ramp's own bound at 1.1: above the model's hover
    assert early.trim.thrust_scale == 1.0


def test_an_estimate_that_creeps_up_on_a_held_vehicle_is_no_lift_off_its_leap_is() -> None:
    """ArduCopter's SITL: its EKF3 creeps up 12 cm at 0.03-0.12 m/s while the ground holds the vehicle, then the
    leap reads 0.37-0.50 m/s on the first sample."""
    lo = Liftoff(0.04, min_climb_m_s=LEAP_CLIMB_M_S)
    assert not lo.update(1.0, 0.08, v_up_m_s=0.06)
    assert not lo.update(1.5, 0.12, v_up_m_s=0.12)
    assert lo.update(1.6, 0.146, v_up_m_s=0.50) and lo.lifted_at_s == 1.6
    assert not Liftoff(0.04, min_climb_m_s=LEAP_CLIMB_M_S).update(0.0, 0.02, v_up_m_s=0.5)  # not 4 cm up
    assert Liftoff(0.04).update(0.0, 0.05, v_up_m_s=0.0)  # elsewhere: the height alone


def test_the_roll_trim_learns_from_the_hover_on_not_from_the_takeoffs_transient() -> None:
    """GUID_OPTIONS 0 on ArduCopter's SITL: the vehicle rolls as it leaps off and drifts 5 cm aside in the take-off;
    a roll trim learnt from that wound up to -0.35 deg and unwound through the hover (steady offset 0.87 cm)."""
    c = _controller()
    c.lifted_off(3.0)
    ff = FeedForward(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    dt = 0.02
    c.for_phase(integrate=False, learn_hover=True, takeoff=True)
    for k in range(100):
        c.tick(_st(k * dt, 0.5, 0.0, -0.05), ff, 0.0, 0.5, dt)
    assert c.trim.roll_rad == 0.0
    c.for_phase(integrate=True, learn_hover=True)
    for k in range(100):
        c.tick(_st(2.0 + k * dt, 0.5, 0.0, -0.05), ff, 0.0, 0.5, dt)
    assert c.trim.roll_rad == pytest.approx(-0.05 / (6 * 1.0 * 4.0) * 2.0, rel=0.05)


def test_arducopter_is_asked_on_the_ground_for_the_attitude_it_sits_at() -> None:
    """ArduCopter's GUIDED runs its rate integrators on the ground once spooled up (its own take-off resets them
    while landed, takeoff.cpp): a level setpoint against its estimate's +0.11 deg of roll wound them up and the
    vehicle rolled -0.57 deg as it leapt off (-0.11 deg asked for the attitude it sits at)."""
    c = _controller()
    c.arducopter_spool = True
    st = PlaneState(1.0, 0.0, 0.0, 0.0, 0.0, 0.0019, 0.0, 0.0, 0.0, 0.0017, 0.3)
    sp = c.spool(st, 1.0, 0.071)
    assert (sp.roll_rad, sp.pitch_rad) == (0.0019, 0.0017)
    other = _controller().spool(st, 1.0, 0.071)  # elsewhere: level (the roll trim, none yet), the along-track hold
    assert other.roll_rad == 0.0 and abs(other.pitch_rad) < 1e-3
