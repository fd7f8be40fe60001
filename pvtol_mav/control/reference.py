"""Reference profiles for the lateral axis and the altitude, with the four derivatives the feed-forward needs.

A profile is anything with ``derivatives(t) -> array of shape (5,) + shape(t)``: value, velocity, acceleration,
jerk and snap at the times ``t`` (normalised units, like the laws), and ``at(t) -> list of 5 floats``, the same at
one time without numpy (the control tick's path: an array per call cost more than the law). The smooth ones are
rest-to-rest polynomials of degree 7 (velocity, acceleration and jerk zero at both ends), so that ``phi_r`` of
:func:`pvtol_mav.control.laws.roll_feedforward` is continuous.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from pvtol_mav.errors import ParameterError

__all__ = [
    "Constant",
    "Profile",
    "ReferenceSample",
    "Sinusoid",
    "Step",
    "Sum",
    "Trajectory",
    "Waypoints",
    "smooth_step",
    "waypoints",
]

Array = npt.NDArray[np.float64]


class Profile(Protocol):
    """A scalar reference signal of time."""

    def derivatives(self, t: npt.ArrayLike) -> Array:
        """``(value, d/dt, d2/dt2, d3/dt3, d4/dt4)`` stacked on a new first axis."""
        ...

    def at(self, t: float) -> list[float]:
        """``[value, d/dt, d2/dt2, d3/dt3, d4/dt4]`` at one time."""
        ...


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    return v


def _positive(name: str, value: float) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {value!r}")
    return v


@dataclass(frozen=True, slots=True)
class Constant:
    """A constant reference."""

    value: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _finite("Constant.value", self.value))

    def derivatives(self, t: npt.ArrayLike) -> Array:
        ta = np.asarray(t, dtype=np.float64)
        out = np.zeros((5, *ta.shape))
        out[0] = self.value
        return out

    def at(self, t: float) -> list[float]:
        return [self.value, 0.0, 0.0, 0.0, 0.0]


@dataclass(frozen=True, slots=True)
class Step:
    """A raw step from ``before`` to ``after`` at ``t_step``: derivatives zero, the saturations absorb it."""

    before: float
    after: float
    t_step: float

    def __post_init__(self) -> None:
        for name in ("before", "after", "t_step"):
            object.__setattr__(self, name, _finite(f"Step.{name}", getattr(self, name)))

    def derivatives(self, t: npt.ArrayLike) -> Array:
        ta = np.asarray(t, dtype=np.float64)
        out = np.zeros((5, *ta.shape))
        out[0] = np.where(ta < self.t_step, self.before, self.after)
        return out

    def at(self, t: float) -> list[float]:
        return [self.before if t < self.t_step else self.after, 0.0, 0.0, 0.0, 0.0]


# s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 and its derivatives in tau, as polynomial coefficients
# (highest power first, numpy.polyval order).
_SMOOTH = np.array([-20.0, 70.0, -84.0, 35.0, 0.0, 0.0, 0.0, 0.0])
_SMOOTH_D = [_SMOOTH]
for _ in range(4):
    _SMOOTH_D.append(np.polyder(_SMOOTH_D[-1]))
_SMOOTH_PY = [[float(c) for c in d] for d in _SMOOTH_D]  # the same, as Python floats for the scalar path


def horner(coeffs: list[float], x: float) -> float:
    acc = 0.0
    for c in coeffs:
        acc = acc * x + c
    return acc


@dataclass(frozen=True, slots=True)
class Waypoints:
    """Rest-to-rest moves through ``(times[i], values[i])``, holding the first value before and the last after.

    ``times`` strictly increasing. Take-off, hover and landing are ``Waypoints((0, 5, 15, 20), (0, 1, 1, 0))``.
    """

    times: tuple[float, ...]
    values: tuple[float, ...]
    _t: Array = field(init=False, repr=False, compare=False)
    _v: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = tuple(_finite("Waypoints.times", v) for v in self.times)
        v = tuple(_finite("Waypoints.values", x) for x in self.values)
        if len(t) != len(v) or len(t) < 1:
            raise ParameterError(f"Waypoints needs as many times as values (at least one), got {len(t)} and {len(v)}")
        if any(b <= a for a, b in itertools.pairwise(t)):
            raise ParameterError(f"Waypoints.times must be strictly increasing, got {t}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "_t", np.array(t))
        object.__setattr__(self, "_v", np.array(v))

    def at(self, t: float) -> list[float]:
        times, values = self.times, self.values
        if len(times) == 1 or t <= times[0]:
            return [values[0], 0.0, 0.0, 0.0, 0.0]
        if t >= times[-1]:
            return [values[-1], 0.0, 0.0, 0.0, 0.0]
        i = bisect.bisect_right(times, t) - 1
        t0, t1, v0, v1 = times[i], times[i + 1], values[i], values[i + 1]
        dur = t1 - t0
        tau = (t - t0) / dur
        dv = v1 - v0
        d = _SMOOTH_PY
        if tau <= 0.0:  # exactly on a waypoint: at rest there, as the array path says
            return [v0, 0.0, 0.0, 0.0, 0.0]
        return [v0 + dv * horner(d[0], tau)] + [dv * horner(d[k], tau) / dur**k for k in range(1, 5)]

    def derivatives(self, t: npt.ArrayLike) -> Array:
        if isinstance(t, (float, int)):
            return np.array(self.at(float(t)))
        ta = np.asarray(t, dtype=np.float64)
        if len(self._t) == 1:
            return Constant(self.values[0]).derivatives(ta)
        seg = np.clip(np.searchsorted(self._t, ta, side="right") - 1, 0, len(self._t) - 2)
        t0, t1 = self._t[seg], self._t[seg + 1]
        v0, v1 = self._v[seg], self._v[seg + 1]
        duration = t1 - t0
        tau = np.clip((ta - t0) / duration, 0.0, 1.0)
        inside = (ta > t0) & (ta < t1)
        out = np.empty((5, *ta.shape))
        out[0] = v0 + (v1 - v0) * np.polyval(_SMOOTH_D[0], tau)
        for k in range(1, 5):
            out[k] = np.where(inside, (v1 - v0) * np.polyval(_SMOOTH_D[k], tau) / duration**k, 0.0)
        return out


def _envelope_scalar(t: float, t_on: float, t_off: float, fade: float) -> list[float]:
    """The fade envelope and its derivatives 0..4 at ``t``: 0 before ``t_on``, up to 1 by the rest-to-rest
    polynomial over ``fade``, 1, down to 0 over the ``fade`` before ``t_off``, 0 after."""
    if t < t_on or t >= t_off:
        return [0.0] * 5
    if fade > 0.0 and t < t_on + fade:
        tau, sign = (t - t_on) / fade, 1.0
    elif fade > 0.0 and t > t_off - fade:
        tau, sign = (t_off - t) / fade, -1.0
    else:
        return [1.0, 0.0, 0.0, 0.0, 0.0]
    return [horner(_SMOOTH_PY[0], tau)] + [sign**k * horner(_SMOOTH_PY[k], tau) / fade**k for k in range(1, 5)]


def _envelope(ta: Array, t_on: float, t_off: float, fade: float) -> Array:
    """:func:`_envelope_scalar` over an array of times."""
    out = np.zeros((5, *ta.shape))
    on = (ta >= t_on) & (ta < t_off)
    out[0] = np.where(on, 1.0, 0.0)
    if fade <= 0.0:
        return out
    for rising, tau, sign in (
        (on & (ta < t_on + fade), (ta - t_on) / fade, 1.0),
        (on & (ta > t_off - fade) & ~(ta < t_on + fade), (t_off - ta) / fade, -1.0),
    ):
        tau_c = np.clip(tau, 0.0, 1.0)
        for k in range(5):
            out[k] = np.where(rising, sign**k * np.polyval(_SMOOTH_D[k], tau_c) / fade**k, out[k])
    return out


@dataclass(frozen=True, slots=True)
class Sinusoid:
    """``offset + amplitude e(t) sin(2 pi (t - t_start) / period)``; ``offset`` before ``t_start`` and from
    ``t_stop`` on (default: never stops).

    ``e`` is a fade envelope: it rises from 0 to 1 over ``fade`` after ``t_start`` and falls back to 0 over the
    ``fade`` before ``t_stop``, by the rest-to-rest polynomial of :class:`Waypoints`, so that with ``fade > 0``
    velocity, acceleration and jerk are continuous (the feed-forward's ``phi_r`` too). With ``fade = 0`` the
    sinusoid starts (and stops) with a velocity jump of ``2 pi amplitude / period``; the feedback absorbs it.
    """

    amplitude: float
    period: float
    t_start: float = 0.0
    offset: float = 0.0
    t_stop: float = math.inf
    fade: float = 0.0

    def __post_init__(self) -> None:
        for name in ("amplitude", "t_start", "offset"):
            object.__setattr__(self, name, _finite(f"Sinusoid.{name}", getattr(self, name)))
        object.__setattr__(self, "period", _positive("Sinusoid.period", self.period))
        t_stop = float(self.t_stop)
        if math.isnan(t_stop) or t_stop <= self.t_start:
            raise ParameterError(f"Sinusoid.t_stop must be > t_start ({self.t_start!r}), got {self.t_stop!r}")
        object.__setattr__(self, "t_stop", t_stop)
        fade = _finite("Sinusoid.fade", self.fade)
        if fade < 0.0 or 2.0 * fade > t_stop - self.t_start:
            raise ParameterError(f"Sinusoid.fade must be in [0, (t_stop - t_start) / 2], got {self.fade!r}")
        object.__setattr__(self, "fade", fade)

    def derivatives(self, t: npt.ArrayLike) -> Array:
        if isinstance(t, (float, int)):
            return np.array(self.at(float(t)))
        w, a = 2.0 * math.pi / self.period, self.amplitude
        ta = np.asarray(t, dtype=np.float64)
        arg = w * (ta - self.t_start)
        sn, cs = np.sin(arg), np.cos(arg)
        waves = (a * sn, a * w * cs, -a * w**2 * sn, -a * w**3 * cs, a * w**4 * sn)
        env = _envelope(ta, self.t_start, self.t_stop, self.fade)
        out = np.empty((5, *ta.shape))
        for k in range(5):  # Leibniz: (e s)^(k) = sum_j C(k, j) e^(j) s^(k - j)
            out[k] = sum(math.comb(k, j) * env[j] * waves[k - j] for j in range(k + 1))
        out[0] += self.offset
        return out

    def at(self, t: float) -> list[float]:
        w, a = 2.0 * math.pi / self.period, self.amplitude
        e = _envelope_scalar(t, self.t_start, self.t_stop, self.fade)
        if e[0] == 0.0 and not any(e[1:]):
            return [self.offset, 0.0, 0.0, 0.0, 0.0]
        sn, cs = math.sin(w * (t - self.t_start)), math.cos(w * (t - self.t_start))
        wave = [a * sn, a * w * cs, -a * w**2 * sn, -a * w**3 * cs, a * w**4 * sn]
        out = [sum(math.comb(k, j) * e[j] * wave[k - j] for j in range(k + 1)) for k in range(5)]
        out[0] += self.offset
        return out


@dataclass(frozen=True, slots=True)
class Sum:
    """The sum of several profiles (e.g. a sinusoid on top of waypoints)."""

    parts: tuple[Profile, ...]

    def derivatives(self, t: npt.ArrayLike) -> Array:
        ta = np.asarray(t, dtype=np.float64)
        out = np.zeros((5, *ta.shape))
        for part in self.parts:
            out += part.derivatives(ta)
        return out

    def at(self, t: float) -> list[float]:
        out = [0.0] * 5
        for part in self.parts:
            out = [o + p for o, p in zip(out, part.at(t), strict=True)]
        return out


@dataclass(frozen=True, slots=True)
class ReferenceSample:
    """The reference at some times: rows of ``x`` and ``y`` are value and derivatives 1..4 (normalised)."""

    x: Array
    y: Array


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A lateral profile and an altitude profile."""

    lateral: Profile
    altitude: Profile

    @classmethod
    def hover(cls, x: float = 0.0, y: float = 0.0) -> Trajectory:
        """Regulation to the point ``(x, y)``."""
        return cls(Constant(x), Constant(y))

    def sample(self, t: npt.ArrayLike) -> ReferenceSample:
        """Evaluate both profiles at ``t``."""
        return ReferenceSample(self.lateral.derivatives(t), self.altitude.derivatives(t))

    def at(self, t: float) -> tuple[list[float], list[float]]:
        """Both profiles at one time: (lateral, altitude), each value and derivatives 1..4."""
        return self.lateral.at(t), self.altitude.at(t)


def waypoints(points: Sequence[tuple[float, float]]) -> Waypoints:
    """:class:`Waypoints` from ``(time, value)`` pairs."""
    return Waypoints(tuple(p[0] for p in points), tuple(p[1] for p in points))


def smooth_step(start: float, end: float, t_start: float, duration: float) -> Waypoints:
    """Rest-to-rest move from ``start`` to ``end`` over ``[t_start, t_start + duration]`` (``duration > 0``)."""
    dur = _positive("duration", duration)
    return Waypoints((t_start, t_start + dur), (start, end))
