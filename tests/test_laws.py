"""The laws are the chapter's: (2.63) term by term, bounds for every finite input, NaN kept, the linearisation's
poles, and the reference forms reducing to the regulation forms."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pvtol_mav.control import (
    FeedForward,
    Gains,
    altitude_law,
    altitude_law_tracking,
    pvtol_control,
    roll_feedforward,
    roll_law,
    roll_law_tracking,
    saturate,
)
from pvtol_mav.model import pvtol_rhs

finite = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(min_value=-1e12, max_value=1e12, allow_nan=False)
gain_sets = st.builds(
    Gains,
    a=st.floats(1e-3, 1e3),
    b=st.floats(1e-3, 1e3),
    c=st.floats(1e-3, 1e3),
    d=st.floats(1e-3, 1e3),
    p=st.floats(1e-3, 1.57),
    a1=st.floats(1e-3, 1e3),
    a2=st.floats(1e-3, 1e3),
)


def u2_by_the_chapter(x: float, xd: float, phi: float, phid: float, g: Gains) -> float:
    """(2.63) assembled from its definitions, in the order the chapter builds it."""
    z2 = phi + phid  # (2.20)
    z4 = z2 + phi - xd  # (2.32)
    z5 = z4 + phi - 2 * xd - x  # (2.41)
    z3 = z4 + saturate(g.d, z5)  # (2.31)
    z1 = z2 + saturate(g.c, z3)  # (2.19)
    return -saturate(g.a, phid + saturate(g.b, z1))  # (2.13)


@given(moderate, moderate, moderate, moderate, gain_sets)
def test_roll_law_is_2_63_term_by_term(x: float, xd: float, phi: float, phid: float, g: Gains) -> None:
    expected = u2_by_the_chapter(x, xd, phi, phid, g)
    assert roll_law(x, xd, phi, phid, g) == pytest.approx(expected, rel=1e-12, abs=1e-12 * g.a)


@given(finite, finite, finite, finite, gain_sets)
def test_u2_bounded_by_a_for_every_finite_input(x: float, xd: float, phi: float, phid: float, g: Gains) -> None:
    u2 = roll_law(x, xd, phi, phid, g)
    assert math.isfinite(u2)
    assert abs(u2) <= g.a
    arr = roll_law(np.array([x]), np.array([xd]), np.array([phi]), np.array([phid]), g)
    assert np.isfinite(arr).all() and np.all(np.abs(arr) <= g.a)


@given(moderate, moderate, finite, moderate, gain_sets)
def test_u1_finite(y: float, yd: float, phi: float, y_ref: float, g: Gains) -> None:
    u1 = altitude_law(y, yd, phi, g, y_ref)
    assert math.isfinite(u1)
    # and it is (2.8) with (2.10): the thrust's vertical component is r1 + 1 while |phi| <= p
    r1 = -g.a1 * yd - g.a2 * (y - y_ref)
    assert u1 * math.cos(saturate(g.p, phi)) == pytest.approx(r1 + 1.0, rel=1e-9, abs=1e-9)


def test_nan_in_gives_nan_out(certified: Gains) -> None:
    nan = math.nan
    for args in [(nan, 0.0, 0.0, 0.0), (0.0, nan, 0.0, 0.0), (0.0, 0.0, nan, 0.0), (0.0, 0.0, 0.0, nan)]:
        assert math.isnan(roll_law(*args, certified))
        assert np.isnan(roll_law(*(np.array([v]) for v in args), certified)).all()
    assert math.isnan(altitude_law(nan, 0.0, 0.0, certified))
    assert math.isnan(altitude_law(0.0, 0.0, nan, certified))
    assert np.isnan(altitude_law(np.array([0.0, nan]), 0.0, 0.0, certified))[1]


def test_overflowing_inputs_still_bounded(certified: Gains) -> None:
    # inf - inf inside the law: the rescaled evaluation gives the saturated value, not NaN
    u2 = roll_law(1e308, 0.0, 1e308, -1e308, certified)
    assert math.isfinite(u2) and abs(u2) <= certified.a
    arr = roll_law(np.array([1e308, 1.0]), 0.0, np.array([1e308, 0.0]), np.array([-1e308, 0.0]), certified)
    assert arr[0] == u2 and arr[1] == roll_law(1.0, 0.0, 0.0, 0.0, certified)


def test_array_and_float_paths_agree(certified: Gains) -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(scale=2.0, size=(4, 200))
    arr = roll_law(*q, certified)
    assert arr.shape == (200,)
    np.testing.assert_allclose(arr, [roll_law(*map(float, col), certified) for col in q.T], rtol=0, atol=1e-15)
    y = altitude_law(q[0], q[1], q[2], certified, 0.5)
    np.testing.assert_allclose(y, [altitude_law(*map(float, col[:3]), certified, 0.5) for col in q.T], rtol=1e-15)


def _closed_loop(state: np.ndarray, g: Gains, y_ref: float) -> np.ndarray:
    x, xd, y, yd, phi, phid = state
    u1 = altitude_law(y, yd, phi, g, y_ref)
    u2 = roll_law(x, xd, phi, phid, g)
    return pvtol_rhs(0.0, state, u1, u2)


def _jacobian(g: Gains, y_ref: float) -> np.ndarray:
    eq = np.array([0.0, 0.0, y_ref, 0.0, 0.0, 0.0])
    h = 1e-6
    cols = []
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        cols.append((_closed_loop(eq + e, g, y_ref) - _closed_loop(eq - e, g, y_ref)) / (2 * h))
    return np.array(cols).T


def test_linearisation_quadruple_pole_at_minus_one_and_altitude_roots(certified: Gains) -> None:
    """Inside all saturations with eps = 0: u2 = -(6 phi + 4 phi' - 4 x' - x), lateral poles (s + 1)^4."""
    # distinct altitude roots (-1, -2), so that they are not defective like the lateral ones
    g = dataclasses.replace(certified, a1=3.0, a2=2.0)
    A = _jacobian(g, y_ref=0.7)
    lat = np.ix_([0, 1, 4, 5], [0, 1, 4, 5])
    alt = np.ix_([2, 3], [2, 3])
    # the altitude block decouples at the equilibrium
    np.testing.assert_allclose(A[np.ix_([0, 1, 4, 5], [2, 3])], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.poly(A[lat]), [1, 4, 6, 4, 1], rtol=0, atol=1e-6)
    A_lat = A[lat]
    # a quadruple eigenvalue is a single Jordan block: (A + I)^4 = 0 but (A + I)^3 != 0
    N = A_lat + np.eye(4)
    assert np.abs(np.linalg.matrix_power(N, 4)).max() < 1e-6
    assert np.abs(np.linalg.matrix_power(N, 3)).max() > 0.5
    # a perturbation e of a defective matrix moves its quadruple eigenvalue by ~ e^(1/4): the 1e-10 of the
    # finite differences becomes ~3e-3 in each eigenvalue, while their mean (trace / 4) stays exact
    assert np.trace(A_lat) / 4 == pytest.approx(-1.0, abs=1e-6)
    np.testing.assert_allclose(np.linalg.eigvals(A_lat), -1.0, atol=1e-2)
    # the altitude loop: s^2 + a1 s + a2
    np.testing.assert_allclose(np.poly(A[alt]), [1, g.a1, g.a2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A[alt])), np.sort_complex(np.roots([1, g.a1, g.a2])), atol=1e-6
    )


def test_linear_form_inside_saturations(certified: Gains) -> None:
    rng = np.random.default_rng(5)
    q = rng.uniform(-1e-3, 1e-3, size=(4, 50))
    x, xd, phi, phid = q
    np.testing.assert_allclose(roll_law(x, xd, phi, phid, certified), -(6 * phi + 4 * phid - 4 * xd - x), atol=1e-15)


def test_tracking_forms_reduce_to_regulation(certified: Gains) -> None:
    rng = np.random.default_rng(7)
    x, xd, y, yd, phi, phid = rng.normal(size=(6, 100))
    np.testing.assert_allclose(
        roll_law_tracking(x, xd, phi, phid, certified, x_ref=0.4), roll_law(x - 0.4, xd, phi, phid, certified)
    )
    np.testing.assert_allclose(
        altitude_law_tracking(y, yd, phi, certified, y_ref=1.2), altitude_law(y, yd, phi, certified, 1.2)
    )
    ff = FeedForward(0.4, 0.0, 0.0, 0.0, 0.0, 1.2, 0.0, 0.0)
    u1, u2 = pvtol_control(np.stack([x, xd, y, yd, phi, phid], axis=-1), certified, ff)
    np.testing.assert_allclose(u2, roll_law(x - 0.4, xd, phi, phid, certified))
    np.testing.assert_allclose(u1, altitude_law(y, yd, phi, certified, 1.2))
    assert roll_law_tracking(0.1, 0.0, 0.0, 0.0, certified, 0.1, 0.0, 0.0, 0.0, 0.25) == 0.25


def test_feedforward_roll_and_its_derivatives() -> None:
    """phi_r = atan2(-x_r'', 1 + y_r''); its derivatives checked by finite differences on a smooth reference."""
    t = np.linspace(0.0, 6.0, 6001)
    w = 1.3
    x2, x3, x4 = -0.3 * w**2 * np.sin(w * t), -0.3 * w**3 * np.cos(w * t), 0.3 * w**4 * np.sin(w * t)
    y2, y3, y4 = -0.2 * np.cos(t), 0.2 * np.sin(t), 0.2 * np.cos(t)
    phi, phid, phidd = roll_feedforward(x2, x3, x4, y2, y3, y4)
    np.testing.assert_allclose(phi, np.arctan2(-x2, 1 + y2), atol=1e-15)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(phi, h)[5:-5], phid[5:-5], atol=1e-5)
    np.testing.assert_allclose(np.gradient(phid, h)[5:-5], phidd[5:-5], atol=1e-5)


def test_scalar_controller_equals_the_array_one(certified: Gains) -> None:
    from pvtol_mav.control import pvtol_control
    from pvtol_mav.control.laws import roll_feedforward_scalar
    from pvtol_mav.control.pvtol import pvtol_control_scalar

    rng = np.random.default_rng(9)
    for _ in range(50):
        s = tuple(float(v) for v in rng.normal(size=6))
        ff = FeedForward(*(float(v) for v in rng.normal(scale=0.3, size=8)))
        for eps in (0.0, 0.2):
            u1, u2 = pvtol_control(np.array(s), certified, ff, eps)
            v1, v2 = pvtol_control_scalar(s, certified, ff, eps)  # type: ignore[arg-type]
            assert v1 == pytest.approx(float(u1), rel=1e-12, abs=1e-12)
            assert v2 == pytest.approx(float(u2), rel=1e-12, abs=1e-12)
        d = rng.normal(size=6).tolist()
        np.testing.assert_allclose(roll_feedforward_scalar(*d), [float(v) for v in roll_feedforward(*d)], rtol=1e-12)
