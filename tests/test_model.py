"""The model (2.1), the Olfati-Saber coordinates (2.5)-(2.7) and the SI <-> normalised scaling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_mav.errors import ParameterError
from pvtol_mav.model import Scaling, from_bar, pvtol_rhs, to_bar, u1_to_bar


def test_rhs_is_2_1() -> None:
    s = np.array([0.3, -0.2, 1.0, 0.1, 0.4, -0.5])
    u1, u2, eps = 1.3, -0.7, 0.2
    d = pvtol_rhs(0.0, s, u1, u2, eps)
    np.testing.assert_allclose(
        d,
        [
            -0.2,
            -math.sin(0.4) * u1 + eps * math.cos(0.4) * u2,
            0.1,
            math.cos(0.4) * u1 + eps * math.sin(0.4) * u2 - 1.0,
            -0.5,
            u2,
        ],
        rtol=1e-15,
    )


def test_rhs_batched_broadcasts() -> None:
    s = np.random.default_rng(0).normal(size=(7, 6))
    u1, u2 = np.linspace(0.5, 1.5, 7), np.linspace(-1, 1, 7)
    batched = pvtol_rhs(0.0, s, u1, u2, 0.1)
    for i in range(7):
        np.testing.assert_allclose(batched[i], pvtol_rhs(0.0, s[i], u1[i], u2[i], 0.1), rtol=1e-15)


def test_hover_is_an_equilibrium() -> None:
    np.testing.assert_allclose(pvtol_rhs(0.0, [1.0, 0, 2.0, 0, 0, 0], 1.0, 0.0, 0.3), 0.0, atol=1e-15)


def test_bar_round_trip() -> None:
    s = np.random.default_rng(1).normal(size=(50, 6))
    for eps in (0.0, 0.1, 0.3):
        np.testing.assert_allclose(from_bar(to_bar(s, eps), eps), s, atol=1e-14)


@pytest.mark.parametrize("eps", [0.1, 0.3])
def test_barred_coordinates_obey_2_7(eps: float) -> None:
    """Along a trajectory of (2.1) with eps, x_bar'' = -sin(phi) u1_bar and y_bar'' = cos(phi) u1_bar - 1."""

    def u(t: float) -> tuple[float, float]:
        return 1.0 + 0.3 * math.sin(1.7 * t), 0.8 * math.cos(2.3 * t)

    def f(t: float, s: np.ndarray) -> np.ndarray:
        u1, u2 = u(t)
        return pvtol_rhs(t, s, u1, u2, eps)

    t = np.linspace(0.0, 3.0, 3001)
    sol = solve_ivp(f, (0, 3), [0.1, 0.2, 0.0, -0.1, 0.3, 0.5], t_eval=t, rtol=1e-11, atol=1e-12)
    states = sol.y.T
    bar = to_bar(states, eps)
    # the barred velocities are the derivatives of the barred positions (2.5)-(2.6)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(bar[:, 0], h)[2:-2], bar[2:-2, 1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(bar[:, 2], h)[2:-2], bar[2:-2, 3], atol=1e-5)
    u1 = np.array([u(tt)[0] for tt in t])
    u1b = u1_to_bar(u1, states[:, 5], eps)
    phi = states[:, 4]
    np.testing.assert_allclose(np.gradient(bar[:, 1], h)[2:-2], (-np.sin(phi) * u1b)[2:-2], atol=1e-5)
    np.testing.assert_allclose(np.gradient(bar[:, 3], h)[2:-2], (np.cos(phi) * u1b - 1.0)[2:-2], atol=1e-5)


def test_scaling() -> None:
    sc = Scaling(1.0)
    assert sc.time_s == pytest.approx(math.sqrt(1.0 / 9.80665), rel=1e-15)
    # the chapter's 71 ms is 0.222 normalised time units with L0 = 1 m
    assert float(sc.time_to_norm(0.071)) == pytest.approx(0.2223, abs=1e-4)
    si = np.array([2.0, 0.5, 1.0, -0.3, 0.1, 0.4])
    n = sc.state_to_norm(si)
    np.testing.assert_allclose(sc.state_from_norm(n), si, rtol=1e-15)
    np.testing.assert_allclose(n[[0, 2]], si[[0, 2]] / 1.0)
    np.testing.assert_allclose(n[1], 0.5 * sc.time_s / 1.0)
    np.testing.assert_allclose(n[5], 0.4 * sc.time_s)
    # hover thrust is u1 = 1; u2 scales with T0^2
    assert float(sc.u1_from_thrust(1.5 * 9.80665, 1.5)) == pytest.approx(1.0, rel=1e-15)
    assert float(sc.roll_accel_from_u2(sc.u2_from_roll_accel(3.0))) == pytest.approx(3.0, rel=1e-15)
    assert Scaling(4.0).time_s == pytest.approx(2 * sc.time_s, rel=1e-15)


@pytest.mark.parametrize("field", ["length_m", "gravity_m_s2"])
def test_scaling_rejects_bad_values(field: str) -> None:
    with pytest.raises(ParameterError, match=f"Scaling.{field}"):
        Scaling(**{field: 0.0})
