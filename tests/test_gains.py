"""Gains: validation naming the field, the constraints (2.53)-(2.57) and phibar<1/7, the design rule."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pvtol_mav.control import Gains
from pvtol_mav.errors import InfeasibleGainsError

ALL = ["2.53", "2.54", "2.55", "2.56", "2.57", "phibar<1/7"]


def test_design_0_1_has_no_violations() -> None:
    g = Gains.design(0.1, 1e-3)
    assert g.violations(1e-3) == []
    assert g.certified(1e-3)
    # the smallest levels: d by (2.57), b by (2.54), a by (2.48)/(2.53)
    phibar = 0.1 + 2e-3
    assert g.d == pytest.approx(3 * phibar**2 + 1e-3, rel=1e-12)
    assert g.b == pytest.approx(2 * 0.1 + 1e-3, rel=1e-12)
    assert g.a == pytest.approx(4 * 0.1 + 3e-3, rel=1e-12)


def test_unit_gains_report_every_failing_equation() -> None:
    assert Gains(1, 1, 1, 1).violations(1e-3) == ALL


def test_each_constraint_can_fail_alone() -> None:
    g = Gains.design(0.1, 1e-3)
    fields = {k: getattr(g, k) for k in ("a", "b", "c", "d", "p", "a1", "a2")}
    assert Gains(**{**fields, "a": g.a * 0.99}).violations(1e-3) == ["2.53"]
    # a larger b needs a larger a too: (2.48) is part of the 2.53 check
    assert Gains(**{**fields, "b": g.b * 0.99}).violations(1e-3) == ["2.54"]
    assert Gains(**{**fields, "b": g.b * 1.1}).violations(1e-3) == ["2.53"]
    assert Gains(**{**fields, "d": g.d * 0.99}).violations(1e-3) == ["2.57"]
    assert Gains(**{**fields, "d": g.d * 1.5}).violations(1e-3) == ["2.56"]


@pytest.mark.parametrize(
    ("c", "delta", "equation"),
    [
        (0.2, 1e-3, "phibar<1/7"),
        (1.5, 1e-3, r"\(2.55\)"),
        (0.001, 1e-3, r"\(2.56\)"),
        (0.14, 1e-3, r"\(2.56\)"),
    ],
)
def test_infeasible_c_names_the_inequality(c: float, delta: float, equation: str) -> None:
    with pytest.raises(InfeasibleGainsError, match=equation):
        Gains.design(c, delta)


@given(
    st.floats(min_value=0.004, max_value=0.135, allow_nan=False),
    st.floats(min_value=1e-6, max_value=1e-3, allow_nan=False),
)
def test_design_is_certified_whenever_it_succeeds(c: float, delta: float) -> None:
    try:
        g = Gains.design(c, delta)
    except InfeasibleGainsError:
        phibar = c + 2 * delta
        assert c < 7 * phibar**2 + 3 * delta or phibar >= 1 / 7
        return
    assert g.violations(delta) == []


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("a", 0.0, "Gains.a must be a finite number > 0"),
        ("b", -1.0, "Gains.b must be a finite number > 0"),
        ("c", math.nan, "Gains.c must be a finite number > 0"),
        ("d", math.inf, "Gains.d must be a finite number > 0"),
        ("p", 1.6, r"Gains.p must satisfy 0 < p < pi/2"),
        ("p", 0.0, r"Gains.p must satisfy 0 < p < pi/2"),
        ("a1", 0.0, "Gains.a1 must be a finite number > 0"),
        ("a2", -2.0, "Gains.a2 must be a finite number > 0"),
    ],
)
def test_invalid_field_is_named(field: str, value: float, message: str) -> None:
    kwargs = {"a": 1.0, "b": 1.0, "c": 1.0, "d": 1.0, field: value}
    with pytest.raises(ValueError, match=message):
        Gains(**kwargs)


@pytest.mark.parametrize("delta", [0.0, -1e-3, math.nan])
def test_bad_delta(delta: float) -> None:
    with pytest.raises(ValueError, match="delta must be a finite number > 0"):
        Gains(1, 1, 1, 1).violations(delta)


def test_frozen() -> None:
    g = Gains.design(0.1, 1e-3)
    with pytest.raises(AttributeError):
        g.a = 3.0  # type: ignore[misc]
