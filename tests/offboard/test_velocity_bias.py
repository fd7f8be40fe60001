"""The autopilot's lateral velocity less its slow disagreement with its positions' rate (velbias.py)."""

from __future__ import annotations

import math

import pytest

from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.offboard.controller import Controller
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.spec import ControlSpec, FlightSpec
from pvtol_mav.offboard.velbias import MAX_M_S, VelocityBias

DT = 0.02
G = 9.80665
TAU = ControlSpec().velocity_bias_s  # the default, 0.5 s


@pytest.mark.parametrize("tau_s", [TAU, 2.0])
def test_a_constant_bias_is_found_with_its_time_constant(tau_s: float) -> None:
    vb = VelocityBias(tau_s)
    noise = [0.002 * math.sin(7919 * i) for i in range(3000)]  # a few mm on the positions, 5 mm/s on the speeds
    for i in range(int(15 * tau_s / DT)):  # a still hover read at +2 cm/s (ArduCopter's EKF3)
        vb.update(noise[i], 0.02 + 0.005 * math.cos(31 * i * DT), DT)
        if i == int(2.5 * tau_s / DT):  # 2.5 time constants: most of it (critically damped: 71 %)
            assert 0.01 < vb.bias_m_s < 0.02
    assert vb.bias_m_s == pytest.approx(0.02, abs=0.001)


def test_a_steps_lag_is_no_bias_and_a_jump_is_no_drift() -> None:
    vb = VelocityBias(TAU)
    # a 2 m step in 2 s (a smooth S, 0.67 m/s at most) whose velocity lags its positions by 60 ms (ArduCopter's
    # EKF3 shows none): learnt only where slow, so the lag leaves at most 1.5 cm/s for a moment, and nothing after
    worst = 0.0
    for i in range(1000):
        t = i * DT
        p = 2.0 / (1 + math.exp(-3 * (t - 10)))
        tl = t - 0.06
        v = 6.0 * math.exp(-3 * (tl - 10)) / (1 + math.exp(-3 * (tl - 10))) ** 2
        worst = max(worst, abs(vb.update(p, v, DT)))
    assert worst < 0.015 and abs(vb.bias_m_s) < 0.001
    vb = VelocityBias(2.0)
    for _ in range(500):
        vb.update(0.0, 0.01, DT)
    b = vb.bias_m_s
    vb.update(1.0, 0.01, DT)  # an estimator reset's 1 m jump: re-anchored, the bias kept
    assert vb.bias_m_s == b
    vb.reanchor()
    vb.update(5.0, 0.01, DT)
    assert vb.bias_m_s == b and 0.005 < b < 0.01


def test_bounds_and_off() -> None:
    vb = VelocityBias(1.0)
    for _ in range(3000):
        vb.update(0.0, 0.12, DT)  # slow, but beyond what this may take out: the consistency check's business
    assert vb.bias_m_s == pytest.approx(MAX_M_S)
    off = VelocityBias(0.0)
    for _ in range(100):
        off.update(0.0, 0.05, DT)
    assert off.bias_m_s == 0.0
    assert math.isfinite(vb.update(math.nan, 0.0, DT))
    with pytest.raises(ValueError, match="velocity_bias_s"):
        ControlSpec(velocity_bias_s=0.1)


def _hover(bias_s: float, v_bias_m_s: float, seconds: float = 30.0) -> float:
    """A still hover at the origin of a plane whose roll follows its setpoint (first order, 0.1 s), flown by the
    law with the velocity read ``v_bias_m_s`` high (no roll trim): the mean lateral offset of the last 5 s [m]."""
    c = Controller(FlightSpec(control=ControlSpec(velocity_bias_s=bias_s)), hover=0.5, level_thrust=True)
    L0 = c.scaling.length_m
    ff = FeedForward(0.0, 0.0, 0.0, 0.0, 0.0, 1.0 / L0, 0.0, 0.0)
    lat = v = roll = 0.0
    tail = []
    n = int(seconds / DT)
    for i in range(n):
        st = PlaneState(i * DT, lat, v + v_bias_m_s, 1.0, 0.0, roll, 0.0, 0.0, 0.0, 0.0, 0.0)
        sp = c.tick(st, ff, 0.0, 1.0, DT).setpoint
        roll += (sp.roll_rad - roll) * DT / 0.1
        v += G * math.tan(roll) * DT
        lat += v * DT
        if i >= n - int(5.0 / DT):
            tail.append(lat)
    return sum(tail) / len(tail)


def test_the_hover_holds_the_reference_through_a_velocity_bias() -> None:
    T0 = math.sqrt(1.0 / G)
    # without: the law balances the 2 cm/s against a position error of 4 v_b T0 (the linearised law's x' weight)
    without = _hover(0.0, 0.02)
    assert abs(without) == pytest.approx(4 * 0.02 * T0, rel=0.25)  # 2.5 cm
    for v_b in (0.02, -0.03):
        assert abs(_hover(TAU, v_b)) < 0.0005
    assert abs(_hover(2.0, 0.02)) < 0.001
    assert abs(_hover(TAU, 0.0)) < 1e-6  # no bias: nothing changes
