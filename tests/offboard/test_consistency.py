"""The check behind estimator "auto": the autopilot's velocities against the rate of its positions."""

from __future__ import annotations

import math

import pytest

from pvtol_mav.offboard.consistency import VelocityConsistency

DT = 0.02


def _fly(cc: VelocityConsistency, n: int, pos: object, vel: object, t0: float = 0.0) -> None:
    for i in range(n):
        t = t0 + i * DT
        cc.update(t, pos(t), vel(t), 1.0 + 0.3 * math.sin(t), 0.3 * math.cos(t))  # type: ignore[operator]


def test_a_consistent_estimate_stays_consistent_through_a_step() -> None:
    cc = VelocityConsistency()
    # a 2 m step flown in 2 s (a smooth S), with white noise of a few mm on the positions and 1 cm/s on the speeds
    noise = [0.003 * math.sin(7919 * i) for i in range(2000)]
    _fly(cc, 1500, lambda t: 2.0 / (1 + math.exp(-3 * (t - 10))) + noise[int(t / DT) % 2000],
         lambda t: 6.0 * math.exp(-3 * (t - 10)) / (1 + math.exp(-3 * (t - 10))) ** 2 + 0.01 * math.cos(31 * t))
    assert cc.consistent and cc.worst_m < 0.03


@pytest.mark.parametrize("bias_m_s", [0.15, -0.3])
def test_a_velocity_that_is_not_the_positions_rate_is_found_within_the_window(bias_m_s: float) -> None:
    cc = VelocityConsistency()
    _fly(cc, 500, lambda t: 0.0, lambda t: 0.0)  # 10 s of agreement
    assert cc.consistent
    # PX4 SIH, stock: the velocity +0.3-0.5 m/s while the position falls
    t_found = None
    for i in range(200):
        t = 10.0 + i * DT
        if not cc.update(t, 0.0, bias_m_s, 1.0, 0.0):
            t_found = t
            break
    assert cc.axis == "lateral" and t_found is not None
    # 0.2 m of drift at |bias| per second: found as soon as the window holds it, never before
    assert t_found - 10.0 == pytest.approx(0.2 / abs(bias_m_s), abs=2 * DT)
    assert not cc.update(t_found + DT, 0.0, 0.0, 1.0, 0.0)  # the verdict stays


def test_a_vertical_drift_and_a_restart_after_a_reset() -> None:
    cc = VelocityConsistency()
    for i in range(50):
        cc.update(i * DT, 0.0, 0.0, 1.0 + (0.5 if i >= 25 else 0.0), 0.0)  # a 0.5 m step of the height: a reset
    assert cc.axis == "vertical"
    fresh = VelocityConsistency()
    for i in range(50):
        if i == 25:
            fresh.restart()  # the flight restarts the window at an estimator reset
        fresh.update(i * DT, 0.0, 0.0, 1.0 + (0.5 if i >= 25 else 0.0), 0.0)
    assert fresh.consistent and fresh.worst_m < 1e-12
    assert fresh.update(2.0, math.nan, 0.0, 1.5, 0.0)  # a bad sample is skipped


def test_the_drift_is_over_the_window_only() -> None:
    cc = VelocityConsistency(window_s=2.0, limit_m=0.2)
    _fly(cc, 1000, lambda t: 0.0, lambda t: 0.09)  # 0.09 m/s for 20 s: 1.8 m in all, 0.18 m in any 2 s
    assert cc.consistent and cc.worst_m == pytest.approx(0.18, abs=0.01)


def test_the_controller_takes_over_from_the_autopilots_velocities_without_a_jump() -> None:
    from pvtol_mav.offboard.controller import Controller
    from pvtol_mav.offboard.frames import PlaneState
    from pvtol_mav.offboard.spec import FlightSpec

    c = Controller(FlightSpec(), hover=0.5, level_thrust=False)
    assert c.estimator is None  # "auto" starts on the autopilot's velocities
    st = PlaneState(10.0, 1.0, 0.4, 1.0, -0.1, 0.01, 0.02, 0.0, 0.0, 0.0, 0.0)
    before = c.chapter_state(st)
    c.use_position_rates(st)
    assert c.chapter_state(st) == pytest.approx(before)  # the same sample: the same state, rates included
    # then the velocities are the positions': standing still, the reported 0.4 and -0.1 m/s are ignored; the roll
    # and its rate stay the autopilot's (the gyro's 0.3 rad/s)
    for i in range(1, 200):
        x = c.chapter_state(PlaneState(10.0 + i * 0.02, 1.0, 0.4, 1.0, -0.1, 0.01, 0.3, 0.0, 0.0, 0.0, 0.0))
    assert abs(x[1]) < 1e-6 and abs(x[3]) < 1e-6
    assert x[4] == pytest.approx(0.01) and x[5] == pytest.approx(0.3 * c.scaling.time_s)
