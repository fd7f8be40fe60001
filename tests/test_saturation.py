"""saturate(eta, s) is sigma_eta of (2.9): bounds, identity inside, NaN kept, bad levels refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pvtol_mav.control import saturate

finite = st.floats(allow_nan=False, allow_infinity=False)
levels = st.floats(min_value=1e-12, max_value=1e12, allow_nan=False)


@given(levels, finite)
def test_bounded_and_identity_inside(eta: float, s: float) -> None:
    out = saturate(eta, s)
    assert isinstance(out, float)
    assert -eta <= out <= eta
    if -eta <= s <= eta:
        assert out == s
    else:
        assert out == math.copysign(eta, s)


@given(levels, st.lists(finite, min_size=1, max_size=20))
def test_array_matches_scalar(eta: float, values: list[float]) -> None:
    arr = saturate(eta, np.array(values))
    assert isinstance(arr, np.ndarray)
    np.testing.assert_array_equal(arr, [saturate(eta, v) for v in values])


def test_broadcasting_shape() -> None:
    out = saturate(0.5, np.linspace(-2, 2, 12).reshape(3, 4))
    assert out.shape == (3, 4)
    assert np.max(np.abs(out)) == 0.5


def test_nan_in_nan_out_and_infinities_saturate() -> None:
    assert math.isnan(saturate(1.0, float("nan")))
    out = saturate(1.0, np.array([np.nan, np.inf, -np.inf, 0.3]))
    assert math.isnan(out[0])
    np.testing.assert_array_equal(out[1:], [1.0, -1.0, 0.3])


@pytest.mark.parametrize("eta", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_level_raises(eta: float) -> None:
    with pytest.raises(ValueError, match="eta must be a finite number > 0"):
        saturate(eta, 0.0)
