"""Derivative estimators for sampled position measurements.

The chapter differentiates by backward differences, ``q'_t = (q_t - q_{t-T}) / T`` (section 2.4), which amplifies
measurement noise by ``sqrt(2) / T``. Two estimators that do better under noise are offered beside it:

``"backward"``
    the chapter's backward difference; the position is passed through unchanged.
``"filtered"``
    the backward difference through a first-order low-pass of time constant ``tau`` (default ``T/2``; the
    "dirty derivative" ``s / (tau s + 1)`` discretised by backward Euler); the position is passed through unchanged.
``"alpha-beta"``
    a steady-state alpha-beta (constant-velocity Kalman) filter; it smooths the position as well. Its gains come
    from the tracking index ``lambda = accel_std T^2 / noise_std`` (Kalata), or are given as ``alpha, beta``.

Each estimator is a small stateful object, pure (no clock: the sampling period is a parameter), working on floats
or on arrays of any shape (one filter per element). :func:`make_estimator` builds one by name.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import numpy.typing as npt

from pvtol_mav.errors import ParameterError

__all__ = [
    "ESTIMATORS",
    "AlphaBeta",
    "BackwardDifference",
    "DerivativeEstimator",
    "FilteredDerivative",
    "alpha_beta_gains",
    "make_estimator",
]

Array = npt.NDArray[np.float64]


class DerivativeEstimator(Protocol):
    """Turns samples ``q_k`` taken every ``period`` into ``(q_hat_k, q_dot_hat_k)``."""

    period: float

    def reset(self) -> None:
        """Forget the past; the next sample starts the estimate afresh (rate 0)."""
        ...

    def update(self, q: npt.ArrayLike, dt: float | None = None) -> tuple[Array, Array]:
        """Take one sample (``dt`` since the last, default ``period``); return position and rate estimates."""
        ...


def _period(period: float) -> float:
    v = float(period)
    if not (math.isfinite(v) and v > 0.0):
        raise ParameterError(f"period must be a finite number > 0, got {period!r}")
    return v


class BackwardDifference:
    """``q'_k = (q_k - q_{k-1}) / T`` (section 2.4); the first sample gives rate 0."""

    def __init__(self, period: float) -> None:
        self.period = _period(period)
        self._prev: Array | None = None

    def reset(self) -> None:
        self._prev = None

    def update(self, q: npt.ArrayLike, dt: float | None = None) -> tuple[Array, Array]:
        qa = np.array(q, dtype=np.float64, copy=True)
        h = self.period if dt is None else dt
        rate = np.zeros_like(qa) if self._prev is None else (qa - self._prev) / h
        self._prev = qa
        return qa, rate


class FilteredDerivative:
    """Backward difference through a first-order low-pass: ``v_k = (tau v_{k-1} + q_k - q_{k-1}) / (tau + T)``.

    ``tau`` [same time unit as ``period``] >= 0; ``tau = 0`` is the backward difference. The default
    ``tau = period / 2`` keeps the added lag small enough that the nested saturations do not enter a limit cycle at
    the chapter's T = 0.22 (normalised), while halving the noise of the rate estimate.
    """

    def __init__(self, period: float, tau: float | None = None) -> None:
        self.period = _period(period)
        t = 0.5 * self.period if tau is None else float(tau)
        if not (math.isfinite(t) and t >= 0.0):
            raise ParameterError(f"tau must be a finite number >= 0, got {tau!r}")
        self.tau = t
        self._prev: Array | None = None
        self._rate: Array | None = None

    def reset(self) -> None:
        self._prev = None
        self._rate = None

    def seed(self, q: npt.ArrayLike, rate: npt.ArrayLike) -> None:
        """Take over from another estimate without a jump: the next ``update(q)`` a period on gives ``rate``."""
        r = np.array(rate, dtype=np.float64, copy=True)
        self._prev = np.array(q, dtype=np.float64, copy=True) - r * self.period
        self._rate = r

    def update(self, q: npt.ArrayLike, dt: float | None = None) -> tuple[Array, Array]:
        qa = np.array(q, dtype=np.float64, copy=True)
        h = self.period if dt is None else dt
        if self._prev is None or self._rate is None:
            rate = np.zeros_like(qa)
        else:
            rate = (self.tau * self._rate + (qa - self._prev)) / (self.tau + h)
        self._prev, self._rate = qa, rate
        return qa, rate


def alpha_beta_gains(tracking_index: float) -> tuple[float, float]:
    """Steady-state ``(alpha, beta)`` of the alpha-beta filter for a tracking index ``lambda`` > 0 (Kalata 1984).

    ``r = (4 + lambda - sqrt(8 lambda + lambda^2)) / 4``, ``alpha = 1 - r^2``, ``beta = 2 (2 - alpha) -
    4 sqrt(1 - alpha)``.
    """
    lam = float(tracking_index)
    if not (math.isfinite(lam) and lam > 0.0):
        raise ParameterError(f"tracking_index must be a finite number > 0, got {tracking_index!r}")
    r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - r * r
    beta = 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(1.0 - alpha)
    return alpha, beta


class AlphaBeta:
    """Alpha-beta filter: predict ``q + T v``, correct by ``alpha`` and ``beta / T`` times the residual.

    Give either ``alpha`` and ``beta`` (``0 < alpha <= 1``, ``0 < beta < 4 - 2 alpha``, the stability region) or
    the noise figures: ``noise_std`` of the measurement and ``accel_std`` of the unmodelled acceleration, in the
    units of ``q`` and of ``q`` per ``period``-unit squared; their tracking index sets the steady-state gains.
    """

    def __init__(
        self,
        period: float,
        alpha: float | None = None,
        beta: float | None = None,
        *,
        noise_std: float = 0.01,
        accel_std: float = 0.5,
    ) -> None:
        self.period = _period(period)
        if (alpha is None) != (beta is None):
            raise ParameterError("AlphaBeta needs both alpha and beta, or neither (then noise_std, accel_std)")
        if alpha is None or beta is None:
            if not (noise_std > 0.0 and accel_std > 0.0):
                raise ParameterError(
                    f"noise_std and accel_std must be > 0, got noise_std={noise_std!r}, accel_std={accel_std!r}"
                )
            alpha, beta = alpha_beta_gains(accel_std * self.period**2 / noise_std)
        if not (0.0 < alpha <= 1.0):
            raise ParameterError(f"alpha must satisfy 0 < alpha <= 1, got {alpha!r}")
        if not (0.0 < beta < 4.0 - 2.0 * alpha):
            raise ParameterError(f"beta must satisfy 0 < beta < 4 - 2 alpha = {4.0 - 2.0 * alpha:g}, got {beta!r}")
        self.alpha, self.beta = float(alpha), float(beta)
        self._q: Array | None = None
        self._v: Array | None = None

    def reset(self) -> None:
        self._q = None
        self._v = None

    def update(self, q: npt.ArrayLike, dt: float | None = None) -> tuple[Array, Array]:
        qa = np.array(q, dtype=np.float64, copy=True)
        h = self.period if dt is None else dt
        if self._q is None or self._v is None:
            self._q, self._v = qa, np.zeros_like(qa)
            return qa.copy(), self._v.copy()
        pred = self._q + h * self._v
        resid = qa - pred
        self._q = pred + self.alpha * resid
        self._v = self._v + (self.beta / h) * resid
        return self._q.copy(), self._v.copy()


#: Names accepted by :func:`make_estimator`.
ESTIMATORS = ("backward", "filtered", "alpha-beta")


def make_estimator(name: str, period: float, **params: float) -> DerivativeEstimator:
    """Build the estimator called ``name`` (one of :data:`ESTIMATORS`) for samples every ``period``.

    ``params`` go to its constructor: ``tau`` for ``"filtered"``; ``alpha``, ``beta`` or ``noise_std``,
    ``accel_std`` for ``"alpha-beta"``.
    """
    try:
        if name == "backward":
            if params:
                raise ParameterError(f"estimator 'backward' takes no parameters, got {sorted(params)}")
            return BackwardDifference(period)
        if name == "filtered":
            return FilteredDerivative(period, **params)
        if name == "alpha-beta":
            return AlphaBeta(period, **params)
    except TypeError as exc:
        raise ParameterError(f"bad parameters for estimator {name!r}: {exc}") from exc
    raise ParameterError(f"estimator must be one of {', '.join(ESTIMATORS)}; got {name!r}")
