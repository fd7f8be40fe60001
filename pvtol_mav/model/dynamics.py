"""The PVTOL dynamics (2.1), with the coupling coefficient epsilon.

State order everywhere in the package: ``(x, x_dot, y, y_dot, phi, phi_dot)`` along the last axis, in the
chapter's normalised units (gravity = 1; see :mod:`pvtol_mav.model.units`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["IPHI", "IPHID", "IX", "IXD", "IY", "IYD", "STATE_NAMES", "pvtol_rhs"]

Array = npt.NDArray[np.float64]

IX, IXD, IY, IYD, IPHI, IPHID = range(6)
STATE_NAMES = ("x", "x_dot", "y", "y_dot", "phi", "phi_dot")


def pvtol_rhs(t: float, state: npt.ArrayLike, u1: npt.ArrayLike, u2: npt.ArrayLike, eps: float = 0.0) -> Array:
    """Right-hand side of (2.1) (of (2.2)-(2.4) when ``eps = 0``).

    ``x'' = -sin(phi) u1 + eps cos(phi) u2``, ``y'' = cos(phi) u1 + eps sin(phi) u2 - 1``, ``phi'' = u2``.

    Parameters
    ----------
    t
        Time [normalised]; the model is time invariant, ``t`` is there for the usual ``f(t, x, u)`` signature.
    state
        Shape ``(..., 6)``: ``(x, x_dot, y, y_dot, phi, phi_dot)``.
    u1, u2
        Thrust [normalised, 1 = weight] and roll acceleration [rad / normalised time^2], broadcast against
        ``state[..., 0]``.
    eps
        Coupling between rolling moment and lateral acceleration (dimensionless, normalised).

    Returns
    -------
    numpy.ndarray
        The state derivative, same shape as ``state``.
    """
    s = np.asarray(state, dtype=np.float64)
    phi = s[..., IPHI]
    sp, cp = np.sin(phi), np.cos(phi)
    u1a = np.asarray(u1, dtype=np.float64)
    u2a = np.asarray(u2, dtype=np.float64)
    batch = s.shape[:-1]
    if (u1a.shape == batch or u1a.ndim == 0) and (u2a.shape == batch or u2a.ndim == 0):
        out = np.empty_like(s)
    else:
        out = np.empty(np.broadcast_shapes(s.shape, (*u1a.shape, 1), (*u2a.shape, 1)), dtype=np.float64)
    out[..., IX] = s[..., IXD]
    out[..., IY] = s[..., IYD]
    out[..., IPHI] = s[..., IPHID]
    if eps == 0.0:
        out[..., IXD] = -sp * u1a
        out[..., IYD] = cp * u1a - 1.0
    else:
        out[..., IXD] = -sp * u1a + eps * cp * u2a
        out[..., IYD] = cp * u1a + eps * sp * u2a - 1.0
    out[..., IPHID] = u2a
    return out
