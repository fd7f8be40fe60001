"""The Olfati-Saber change of coordinates (2.5)-(2.7), which removes epsilon from the PVTOL model.

``x_bar = x - eps sin(phi)`` (2.5), ``y_bar = y + eps (cos(phi) - 1)`` (2.6); in ``(x_bar, y_bar, phi)`` the model
is (2.7): ``x_bar'' = -sin(phi) u1_bar``, ``y_bar'' = cos(phi) u1_bar - 1``, ``phi'' = u2`` with
``u1_bar = u1 - eps phi'^2``. A law designed for ``eps = 0`` stabilises the ``eps != 0`` plant when it is fed the
barred state and its ``u1_bar`` is turned back into ``u1`` with :func:`u1_from_bar`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pvtol_mav.model.dynamics import IPHI, IPHID, IX, IXD, IY, IYD

__all__ = ["from_bar", "to_bar", "u1_from_bar", "u1_to_bar"]

Array = npt.NDArray[np.float64]


def to_bar(state: npt.ArrayLike, eps: float) -> Array:
    """Plant state ``(x, x', y, y', phi, phi')`` -> ``(x_bar, x_bar', y_bar, y_bar', phi, phi')`` by (2.5)-(2.6)."""
    s = np.array(state, dtype=np.float64, copy=True)
    if eps == 0.0:
        return s
    phi, phid = s[..., IPHI], s[..., IPHID]
    sp, cp = np.sin(phi), np.cos(phi)
    s[..., IX] -= eps * sp
    s[..., IXD] -= eps * cp * phid
    s[..., IY] += eps * (cp - 1.0)
    s[..., IYD] -= eps * sp * phid
    return s


def from_bar(state_bar: npt.ArrayLike, eps: float) -> Array:
    """Inverse of :func:`to_bar`: barred state -> plant state."""
    s = np.array(state_bar, dtype=np.float64, copy=True)
    if eps == 0.0:
        return s
    phi, phid = s[..., IPHI], s[..., IPHID]
    sp, cp = np.sin(phi), np.cos(phi)
    s[..., IX] += eps * sp
    s[..., IXD] += eps * cp * phid
    s[..., IY] -= eps * (cp - 1.0)
    s[..., IYD] += eps * sp * phid
    return s


def u1_to_bar(u1: npt.ArrayLike, phi_dot: npt.ArrayLike, eps: float) -> Array:
    """``u1_bar = u1 - eps phi'^2`` of (2.7)."""
    pd = np.asarray(phi_dot, dtype=np.float64)
    return np.asarray(u1, dtype=np.float64) - eps * pd * pd


def u1_from_bar(u1_bar: npt.ArrayLike, phi_dot: npt.ArrayLike, eps: float) -> Array:
    """``u1 = u1_bar + eps phi'^2``: the thrust to apply for a law computed in the barred coordinates."""
    pd = np.asarray(phi_dot, dtype=np.float64)
    return np.asarray(u1_bar, dtype=np.float64) + eps * pd * pd
