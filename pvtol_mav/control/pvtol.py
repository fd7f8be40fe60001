"""The whole PVTOL controller: both laws on a state estimate, with the Olfati-Saber coordinates and a reference.

This is the one place where the laws meet the model: the simulator and the offboard service both call
:func:`pvtol_control`. The reference enters as a :class:`FeedForward`, computed once per reference sample by
:func:`feedforward` (the simulator computes it for a whole flight at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pvtol_mav.control.gains import Gains
from pvtol_mav.control.laws import altitude_law_tracking, roll_feedforward, roll_law_tracking
from pvtol_mav.control.reference import ReferenceSample
from pvtol_mav.model.coordinates import to_bar, u1_from_bar
from pvtol_mav.model.dynamics import IPHI, IPHID, IX, IXD, IY, IYD

__all__ = ["FeedForward", "feedforward", "pvtol_control", "pvtol_control_scalar"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FeedForward:
    """What the laws need of the reference [normalised]: lateral position and velocity, the roll that realises
    the reference and its two derivatives (:func:`roll_feedforward`), altitude and its two derivatives."""

    x_r: Array | float
    x_r_dot: Array | float
    phi_r: Array | float
    phi_r_dot: Array | float
    phi_r_ddot: Array | float
    y_r: Array | float
    y_r_dot: Array | float
    y_r_ddot: Array | float

    def at(self, j: int) -> FeedForward:
        """The ``j``-th sample of a feed-forward computed for many times (floats out)."""
        return FeedForward(*(float(np.asarray(v)[j]) for v in self._values()))

    def _values(self) -> tuple[Array | float, ...]:
        return (
            self.x_r, self.x_r_dot, self.phi_r, self.phi_r_dot, self.phi_r_ddot, self.y_r, self.y_r_dot, self.y_r_ddot,
        )  # fmt: skip


def feedforward(ref: ReferenceSample) -> FeedForward:
    """The feed-forward of a reference sample (rows 0..4 of ``ref.x`` and ``ref.y``)."""
    xr, yr = ref.x, ref.y
    phi_r, phi_r_dot, phi_r_ddot = roll_feedforward(xr[2], xr[3], xr[4], yr[2], yr[3], yr[4])
    return FeedForward(xr[0], xr[1], phi_r, phi_r_dot, phi_r_ddot, yr[0], yr[1], yr[2])


def pvtol_control(state: npt.ArrayLike, gains: Gains, ff: FeedForward, eps: float = 0.0) -> tuple[Array, Array]:
    """``(u1, u2)`` for a state estimate: (2.8)-(2.10) and (2.63) in reference form, in barred coordinates.

    Parameters
    ----------
    state
        Shape ``(..., 6)``: ``(x, x', y, y', phi, phi')`` of the plant [normalised].
    gains
        The laws' gains.
    ff
        The reference at the sampling time, :func:`feedforward`; ``FeedForward(0, 0, 0, 0, 0, y_d, 0, 0)`` is
        regulation to ``(0, y_d)`` with the laws exactly as the chapter writes them.
    eps
        The controller's value of epsilon in (2.1). The laws run on ``to_bar(state, eps)`` (2.5)-(2.6) and the
        thrust is ``u1 = u1_bar + eps phi'^2`` (2.7); ``eps = 0`` is the chapter's law on the raw state.

    Returns
    -------
    tuple of numpy.ndarray
        ``u1`` [normalised thrust] and ``u2`` [rad / normalised time^2], shape ``state.shape[:-1]``.
    """
    s = to_bar(state, eps)
    phi = s[..., IPHI]
    u1_bar = altitude_law_tracking(s[..., IY], s[..., IYD], phi, gains, ff.y_r, ff.y_r_dot, ff.y_r_ddot)
    u2 = roll_law_tracking(
        s[..., IX],
        s[..., IXD],
        phi,
        s[..., IPHID],
        gains,
        ff.x_r,
        ff.x_r_dot,
        ff.phi_r,
        ff.phi_r_dot,
        ff.phi_r_ddot,
    )
    u1 = u1_from_bar(u1_bar, s[..., IPHID], eps)
    return np.asarray(u1, dtype=np.float64), np.asarray(u2, dtype=np.float64)


def pvtol_control_scalar(
    state: tuple[float, float, float, float, float, float], gains: Gains, ff: FeedForward, eps: float = 0.0
) -> tuple[float, float]:
    """:func:`pvtol_control` for one state of Python floats (a control tick), with the same equations: the
    Olfati-Saber coordinates (2.5)-(2.6) written out with ``math`` and the laws' float paths."""
    x, xd, y, yd, phi, phid = state
    if eps != 0.0:
        sp, cp = math.sin(phi), math.cos(phi)
        x, xd = x - eps * sp, xd - eps * cp * phid
        y, yd = y + eps * (cp - 1.0), yd - eps * sp * phid
    u1_bar = altitude_law_tracking(y, yd, phi, gains, ff.y_r, ff.y_r_dot, ff.y_r_ddot)
    u2 = roll_law_tracking(x, xd, phi, phid, gains, ff.x_r, ff.x_r_dot, ff.phi_r, ff.phi_r_dot, ff.phi_r_ddot)
    return float(u1_bar) + eps * phid * phid, float(u2)
