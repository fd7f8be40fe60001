"""Derivative estimators: the chapter's backward difference, a filtered derivative, an alpha-beta filter."""

from __future__ import annotations

import numpy as np
import pytest

from pvtol_mav.control import ESTIMATORS, AlphaBeta, BackwardDifference, FilteredDerivative, make_estimator
from pvtol_mav.control.estimators import alpha_beta_gains


def test_backward_difference_is_the_chapters_formula() -> None:
    est = BackwardDifference(0.071)
    q = np.array([0.0, 0.1, 0.15, 0.4])
    rates = [float(est.update(v)[1]) for v in q]
    np.testing.assert_allclose(rates, [0.0, *(np.diff(q) / 0.071)], rtol=1e-14)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_every_estimator_tracks_a_ramp(name: str) -> None:
    est = make_estimator(name, 0.2)
    for k in range(200):
        q_hat, v_hat = est.update(np.array([0.5 * 0.2 * k, -1.0]))
    np.testing.assert_allclose(v_hat, [0.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(q_hat, [0.5 * 0.2 * 199, -1.0], atol=1e-9)


def test_filtered_and_alpha_beta_reduce_rate_noise() -> None:
    """Open loop, a constant position under noise: RMS rate error of each estimator against the backward one."""
    rng = np.random.default_rng(0)
    noise = rng.normal(scale=0.01, size=(2000, 1))
    errs = {}
    for name in ESTIMATORS:
        est = make_estimator(name, 0.22)
        rates = np.array([est.update(n)[1] for n in noise])[100:]
        errs[name] = float(np.sqrt(np.mean(rates**2)))
    assert errs["backward"] == pytest.approx(np.sqrt(2) * 0.01 / 0.22, rel=0.1)
    assert errs["filtered"] < 0.7 * errs["backward"]
    # its default gains (tracking index 2.4 at T = 0.22) favour lag over smoothing
    assert errs["alpha-beta"] < 0.85 * errs["backward"]


def test_reset_forgets() -> None:
    est = FilteredDerivative(0.1)
    est.update(0.0)
    est.update(1.0)
    est.reset()
    assert float(est.update(5.0)[1]) == 0.0


def test_alpha_beta_gains_in_stability_region() -> None:
    for lam in (1e-3, 0.1, 1.0, 10.0, 100.0):
        a, b = alpha_beta_gains(lam)
        assert 0 < a <= 1 and 0 < b < 4 - 2 * a


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: make_estimator("kalman", 0.1), "estimator must be one of backward, filtered, alpha-beta"),
        (lambda: make_estimator("backward", 0.1, tau=1.0), "takes no parameters"),
        (lambda: make_estimator("filtered", 0.1, alpha=1.0), "bad parameters for estimator 'filtered'"),
        (lambda: BackwardDifference(0.0), "period must be a finite number > 0"),
        (lambda: FilteredDerivative(0.1, tau=-1.0), "tau must be"),
        (lambda: AlphaBeta(0.1, alpha=0.5), "both alpha and beta"),
        (lambda: AlphaBeta(0.1, alpha=0.5, beta=3.5), "beta must satisfy"),
        (lambda: AlphaBeta(0.1, noise_std=0.0), "noise_std and accel_std must be > 0"),
    ],
)
def test_bad_parameters(call: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()  # type: ignore[operator]
