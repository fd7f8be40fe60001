"""The saturation function sigma_eta of (2.9)."""

from __future__ import annotations

import math
from typing import overload

import numpy as np
import numpy.typing as npt

from pvtol_mav.errors import ParameterError

ArrayLike = float | npt.NDArray[np.float64]


def check_level(name: str, eta: float) -> float:
    """Return ``eta`` as a float if it is a valid saturation level (finite and > 0), else raise."""
    value = float(eta)
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(f"{name} must be a finite number > 0, got {eta!r}")
    return value


@overload
def saturate(eta: float, s: float) -> float: ...
@overload
def saturate(eta: float, s: npt.ArrayLike) -> npt.NDArray[np.float64]: ...


def saturate(eta: float, s: npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Saturation sigma_eta(s) of (2.9): ``eta`` above ``eta``, ``-eta`` below ``-eta``, ``s`` in between.

    Parameters
    ----------
    eta
        Saturation level, finite and > 0 (same unit as ``s``).
    s
        A float or anything numpy turns into an array; broadcast elementwise.

    Returns
    -------
    float or numpy.ndarray
        A float for a float (or int) argument, an array otherwise. NaN in gives NaN out: a missing value is never
        replaced by a bounded one. ``+inf`` and ``-inf`` saturate to ``eta`` and ``-eta``.

    Raises
    ------
    ParameterError
        (a ``ValueError``) if ``eta`` is not a finite number > 0.
    """
    level = check_level("eta", eta)
    if isinstance(s, (float, int)):
        value = float(s)
        # Both comparisons are false for NaN, which is then returned unchanged.
        return level if value > level else (-level if value < -level else value)
    arr = np.asarray(s, dtype=np.float64)
    # np.maximum/np.minimum propagate NaN (np.fmax/np.fmin would not).
    return np.minimum(np.maximum(arr, -level), level)
