"""The chapter's control laws: altitude (2.8)-(2.10) and roll/lateral (2.63), regulation and reference forms.

All functions are pure and accept floats or numpy arrays (broadcast elementwise). Units are the chapter's
normalised ones (gravity = 1, see :mod:`pvtol_mav.model.units`).

Reference (tracking) form
-------------------------
The regulation laws bring ``(x, y, phi)`` to ``(0, y_d, 0)``. To follow a horizontal trajectory ``x_r(t)`` and an
altitude profile ``y_r(t)`` the laws are applied to error coordinates, with the reference's derivatives as
feed-forward:

* altitude: ``u1 = (1 + y_r'' + r1) / cos(sigma_p(phi))`` with ``r1 = -a1 (y' - y_r') - a2 (y - y_r)``; while
  ``|phi| <= p`` the altitude error obeys ``e'' + a1 e' + a2 e = 0`` exactly, as (2.12) does for regulation;
* roll/lateral: the roll that realises the reference is ``phi_r = atan2(-x_r'', 1 + y_r'')`` (from (2.2)-(2.3)
  with ``u1 cos(phi) = 1 + y_r''``), and ``u2 = phi_r'' + u2_(2.63)(x - x_r, x' - x_r', phi - phi_r,
  phi' - phi_r')``. To first order in the errors the error dynamics are the chain of four integrators that (2.63)
  stabilises; the neglected term is ``(tan phi - tan phi_r)`` against ``(phi - phi_r)``, of the same kind as (2.30).

What the reference form assumes: the reference is four times differentiable in ``x`` and ``y`` (the smooth
profiles of :mod:`pvtol_mav.control.reference` are; a raw step is also accepted, its derivatives are then zero and
the saturations absorb it); ``|phi_r|`` stays well inside ``c`` and ``1 + y_r'' > 0`` (no commanded free fall), so
that the feed-forward does not use up the saturation levels; ``|u2| <= a + |phi_r''|``.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
import numpy.typing as npt

from pvtol_mav.control.gains import Gains

__all__ = [
    "altitude_law",
    "altitude_law_tracking",
    "roll_feedforward",
    "roll_feedforward_scalar",
    "roll_law",
    "roll_law_tracking",
]

Array = npt.NDArray[np.float64]

# Rescaling used when the law's intermediate sums overflow (inputs near the float range, inf - inf = NaN): the
# law is positively homogeneous of degree one in (state, saturation levels), so u2(k q; k levels) = k u2(q; levels).
_SCALE = 2.0**-600


_SCALARS = (float, int)


def _is_scalar(*args: object) -> bool:
    for v in args:
        if type(v) is not float and not isinstance(v, _SCALARS):
            return False
    return True


def _f(v: npt.ArrayLike) -> float:
    """A float from a value already known to be a Python float or int."""
    return v if type(v) is float else float(v)  # type: ignore[arg-type]


def _roll_py(x: float, xd: float, ph: float, phd: float, a: float, b: float, c: float, d: float) -> float:
    """(2.63) on Python floats. Both comparisons are false for NaN, which propagates unchanged."""
    s = 3.0 * ph + phd - 3.0 * xd - x
    s = d if s > d else (-d if s < -d else s)
    s = 2.0 * ph + phd - xd + s
    s = c if s > c else (-c if s < -c else s)
    s = ph + phd + s
    s = b if s > b else (-b if s < -b else s)
    s = phd + s
    s = a if s > a else (-a if s < -a else s)
    return -s


def _sat(level: float, s: Array) -> Array:
    return np.minimum(np.maximum(s, -level), level)


def _roll_np(x: Array, xd: Array, ph: Array, phd: Array, a: float, b: float, c: float, d: float) -> Array:
    """(2.63) on arrays (NaN propagates through np.minimum/np.maximum)."""
    s = _sat(d, 3.0 * ph + phd - 3.0 * xd - x)
    s = _sat(c, 2.0 * ph + phd - xd + s)
    s = _sat(b, ph + phd + s)
    return -_sat(a, phd + s)


@overload
def roll_law(x: float, x_dot: float, phi: float, phi_dot: float, gains: Gains) -> float: ...
@overload
def roll_law(
    x: npt.ArrayLike, x_dot: npt.ArrayLike, phi: npt.ArrayLike, phi_dot: npt.ArrayLike, gains: Gains
) -> Array: ...


def roll_law(
    x: npt.ArrayLike, x_dot: npt.ArrayLike, phi: npt.ArrayLike, phi_dot: npt.ArrayLike, gains: Gains
) -> float | Array:
    """Roll input ``u2`` of (2.63), built from (2.13), (2.19), (2.20), (2.31), (2.32) and (2.41).

    ``u2 = -sigma_a(phi' + sigma_b(phi + phi' + sigma_c(2 phi + phi' - x' + sigma_d(3 phi + phi' - 3 x' - x))))``

    Parameters
    ----------
    x, x_dot
        Lateral position and velocity [normalised].
    phi, phi_dot
        Roll angle [rad] and rate [rad per normalised time unit].
    gains
        Saturation levels ``a, b, c, d``.

    Returns
    -------
    float or numpy.ndarray
        ``u2`` [rad per normalised time unit squared], ``|u2| <= a`` for every finite input. NaN in any input gives
        NaN (never a bounded value made from missing data); an infinite input saturates like a huge finite one,
        and ``inf - inf`` inside the law gives NaN.
    """
    a, b, c, d = gains.a, gains.b, gains.c, gains.d
    if _is_scalar(x, x_dot, phi, phi_dot):
        xf, xdf, pf, pdf = _f(x), _f(x_dot), _f(phi), _f(phi_dot)
        u2 = _roll_py(xf, xdf, pf, pdf, a, b, c, d)
        if u2 != u2 and math.isfinite(xf) and math.isfinite(xdf) and math.isfinite(pf) and math.isfinite(pdf):
            k = _SCALE
            u2 = _roll_py(xf * k, xdf * k, pf * k, pdf * k, a * k, b * k, c * k, d * k) / k
        return u2
    xa, xda, pa, pda = (np.asarray(v, dtype=np.float64) for v in (x, x_dot, phi, phi_dot))
    with np.errstate(over="ignore", invalid="ignore"):
        out = _roll_np(xa, xda, pa, pda, a, b, c, d)
        bad = np.isnan(out)
        if bad.any():
            finite = np.isfinite(xa) & np.isfinite(xda) & np.isfinite(pa) & np.isfinite(pda)
            redo = bad & finite
            if redo.any():
                k = _SCALE
                scaled = _roll_np(xa * k, xda * k, pa * k, pda * k, a * k, b * k, c * k, d * k) / k
                out = np.where(redo, scaled, out)
    return out


@overload
def altitude_law(y: float, y_dot: float, phi: float, gains: Gains, y_ref: float = 0.0) -> float: ...
@overload
def altitude_law(
    y: npt.ArrayLike, y_dot: npt.ArrayLike, phi: npt.ArrayLike, gains: Gains, y_ref: npt.ArrayLike = 0.0
) -> Array: ...


def altitude_law(
    y: npt.ArrayLike, y_dot: npt.ArrayLike, phi: npt.ArrayLike, gains: Gains, y_ref: npt.ArrayLike = 0.0
) -> float | Array:
    """Collective input ``u1`` of (2.8) with ``r1`` of (2.10): ``u1 = (r1 + 1) / cos(sigma_p(phi))``.

    Parameters
    ----------
    y, y_dot
        Altitude and vertical velocity [normalised], up positive.
    phi
        Roll angle [rad].
    gains
        ``p``, ``a1``, ``a2``.
    y_ref
        Desired altitude ``y_d`` [normalised].

    Returns
    -------
    float or numpy.ndarray
        ``u1`` [normalised thrust, 1 = hover when level]. Finite for finite inputs whose exact value is within
        the float range (``cos(sigma_p(phi)) >= cos(p) > 0``); NaN in gives NaN out. It is the chapter's law: not
        clipped at zero (a physical vehicle's thrust limits are the offboard layer's business).
    """
    p, a1, a2 = gains.p, gains.a1, gains.a2
    if _is_scalar(y, y_dot, phi, y_ref):
        pf = _f(phi)
        r1 = -a1 * _f(y_dot) - a2 * (_f(y) - _f(y_ref))
        ps = p if pf > p else (-p if pf < -p else pf)
        return (r1 + 1.0) / math.cos(ps)
    ya, yda, pa, yra = (np.asarray(v, dtype=np.float64) for v in (y, y_dot, phi, y_ref))
    r1a = -a1 * yda - a2 * (ya - yra)
    return (r1a + 1.0) / np.cos(_sat(p, pa))


def altitude_law_tracking(
    y: npt.ArrayLike,
    y_dot: npt.ArrayLike,
    phi: npt.ArrayLike,
    gains: Gains,
    y_ref: npt.ArrayLike,
    y_ref_dot: npt.ArrayLike = 0.0,
    y_ref_ddot: npt.ArrayLike = 0.0,
) -> float | Array:
    """Reference form of (2.8)-(2.10): ``u1 = (1 + y_r'' + r1) / cos(sigma_p(phi))``, ``r1`` on the errors.

    With ``y_ref_dot = y_ref_ddot = 0`` this is :func:`altitude_law`. Units as there; the reference derivatives
    are per normalised time unit.
    """
    p, a1, a2 = gains.p, gains.a1, gains.a2
    if _is_scalar(y, y_dot, phi, y_ref, y_ref_dot, y_ref_ddot):
        pf = _f(phi)
        r1 = -a1 * (_f(y_dot) - _f(y_ref_dot)) - a2 * (_f(y) - _f(y_ref))
        ps = p if pf > p else (-p if pf < -p else pf)
        return (1.0 + _f(y_ref_ddot) + r1) / math.cos(ps)
    ya, yda, pa, yr, yrd, yrdd = (
        np.asarray(v, dtype=np.float64) for v in (y, y_dot, phi, y_ref, y_ref_dot, y_ref_ddot)
    )
    r1a = -a1 * (yda - yrd) - a2 * (ya - yr)
    return (1.0 + yrdd + r1a) / np.cos(_sat(p, pa))


def roll_feedforward(
    x_ref_ddot: npt.ArrayLike,
    x_ref_d3: npt.ArrayLike = 0.0,
    x_ref_d4: npt.ArrayLike = 0.0,
    y_ref_ddot: npt.ArrayLike = 0.0,
    y_ref_d3: npt.ArrayLike = 0.0,
    y_ref_d4: npt.ArrayLike = 0.0,
) -> tuple[Array, Array, Array]:
    """Roll of the reference and its two derivatives: ``phi_r = atan2(-x_r'', 1 + y_r'')``.

    From (2.2)-(2.3): a vehicle that follows ``(x_r, y_r)`` exactly has ``tan(phi) = -x_r'' / (1 + y_r'')``.
    With ``N = -x_r''`` and ``D = 1 + y_r''``: ``phi_r' = (N' D - N D') / (N^2 + D^2)`` and
    ``phi_r'' = [(N'' D - N D'')(N^2 + D^2) - 2 (N' D - N D')(N N' + D D')] / (N^2 + D^2)^2``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(phi_r [rad], phi_r' [rad/time], phi_r'' [rad/time^2])`` in normalised time.
    """
    n0, n1, n2 = (-np.asarray(v, dtype=np.float64) for v in (x_ref_ddot, x_ref_d3, x_ref_d4))
    d0 = 1.0 + np.asarray(y_ref_ddot, dtype=np.float64)
    d1, d2 = (np.asarray(v, dtype=np.float64) for v in (y_ref_d3, y_ref_d4))
    q = n0 * n0 + d0 * d0
    w = n1 * d0 - n0 * d1
    phi_r = np.arctan2(n0, d0)
    phi_r_dot = w / q
    phi_r_ddot = ((n2 * d0 - n0 * d2) * q - 2.0 * w * (n0 * n1 + d0 * d1)) / (q * q)
    return phi_r, phi_r_dot, phi_r_ddot


def roll_feedforward_scalar(
    x_ref_ddot: float,
    x_ref_d3: float = 0.0,
    x_ref_d4: float = 0.0,
    y_ref_ddot: float = 0.0,
    y_ref_d3: float = 0.0,
    y_ref_d4: float = 0.0,
) -> tuple[float, float, float]:
    """:func:`roll_feedforward` on Python floats (the same formulas, without numpy's per-call cost)."""
    n0, n1, n2 = -x_ref_ddot, -x_ref_d3, -x_ref_d4
    d0, d1, d2 = 1.0 + y_ref_ddot, y_ref_d3, y_ref_d4
    q = n0 * n0 + d0 * d0
    w = n1 * d0 - n0 * d1
    return math.atan2(n0, d0), w / q, ((n2 * d0 - n0 * d2) * q - 2.0 * w * (n0 * n1 + d0 * d1)) / (q * q)


def roll_law_tracking(
    x: npt.ArrayLike,
    x_dot: npt.ArrayLike,
    phi: npt.ArrayLike,
    phi_dot: npt.ArrayLike,
    gains: Gains,
    x_ref: npt.ArrayLike,
    x_ref_dot: npt.ArrayLike = 0.0,
    phi_ref: npt.ArrayLike = 0.0,
    phi_ref_dot: npt.ArrayLike = 0.0,
    phi_ref_ddot: npt.ArrayLike = 0.0,
) -> float | Array:
    """Reference form of (2.63): ``u2 = phi_r'' + u2_(2.63)(x - x_r, x' - x_r', phi - phi_r, phi' - phi_r')``.

    ``phi_ref`` and its derivatives come from :func:`roll_feedforward`; with all of them zero and
    ``x_ref_dot = 0`` this is :func:`roll_law` on ``x - x_ref``. ``|u2| <= a + |phi_r''|``.
    """
    if _is_scalar(x, x_dot, phi, phi_dot, x_ref, x_ref_dot, phi_ref, phi_ref_dot, phi_ref_ddot):
        fb = roll_law(
            _f(x) - _f(x_ref),
            _f(x_dot) - _f(x_ref_dot),
            _f(phi) - _f(phi_ref),
            _f(phi_dot) - _f(phi_ref_dot),
            gains,
        )
        return _f(phi_ref_ddot) + fb
    xa, xda, pa, pda, xr, xrd, pr, prd, prdd = (
        np.asarray(v, dtype=np.float64)
        for v in (x, x_dot, phi, phi_dot, x_ref, x_ref_dot, phi_ref, phi_ref_dot, phi_ref_ddot)
    )
    return prdd + roll_law(xa - xr, xda - xrd, pa - pr, pda - prd, gains)
