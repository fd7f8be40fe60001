"""A reference re-planned from a measured state: from where the vehicle is, at the speed it has, to rest at a
target, without passing it.

The take-off ramp is planned for a vehicle that leaves the ground gently. One that leaps (a land detector that
lets go of wound-up thrust; ArduPilot's SITL holds its vehicle on the ground until it would rise 1 mm in one
physics step, ~1.2 m/s) is far ahead of the ramp at once, and a law that tracks the ramp from there overshoots
it: the error starts at the leap's speed. :class:`FromState` starts at the vehicle's height and climb rate
instead, so that the law's error starts at zero, and :func:`approach_duration` picks the time over which it
decelerates so that it rises monotonically to the target when the deceleration bound allows it.

Pure: numbers in, numbers out, in whatever consistent units the caller uses (the mission's are the chapter's
normalised ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pvtol_mav.control.reference import Profile, horner
from pvtol_mav.errors import ParameterError

__all__ = ["FromState", "Spliced", "approach_duration", "peak_deceleration"]

Array = npt.NDArray[np.float64]

# the quintic Hermite basis on tau in [0, 1], highest power first: s (0 -> 1, at rest at both ends) and q (unit
# initial slope, zero value at both ends, zero slope at the end, zero curvature at both ends)
_S = np.array([6.0, -15.0, 10.0, 0.0, 0.0, 0.0])
_Q = np.array([-3.0, 8.0, -6.0, 0.0, 1.0, 0.0])
_SD = [_S]
_QD = [_Q]
for _ in range(4):
    _SD.append(np.polyder(_SD[-1]))
    _QD.append(np.polyder(_QD[-1]))
_SD_PY = [[float(c) for c in d] for d in _SD]  # the same, as Python floats for the scalar path
_QD_PY = [[float(c) for c in d] for d in _QD]
# q'(tau) = (1 - tau)^2 (1 + 2 tau - 15 tau^2) and s'(tau) = 30 tau^2 (1 - tau)^2: the path rises monotonically
# to the target iff (30 - 15 R) tau^2 + 2 R tau + R >= 0 on [0, 1] with R = v0 T / D, i.e. iff 0 < R <= 2.5
MONOTONE_RATIO = 2.5
APPROACH_RATIO = 2.25  # near the least deceleration (R = 2.5), with a margin for the estimate's lag


@dataclass(frozen=True, slots=True)
class FromState:
    """From ``value0`` moving at ``rate0`` at ``t0`` (no acceleration) to rest at ``value1`` at ``t1``, holding
    ``value1`` after and ``(value0, rate0)`` before: a quintic, so value, rate and acceleration are continuous."""

    t0: float
    t1: float
    value0: float
    rate0: float
    value1: float

    def __post_init__(self) -> None:
        for name in ("t0", "t1", "value0", "rate0", "value1"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"FromState.{name} must be finite, got {getattr(self, name)!r}")
        if not self.t1 > self.t0:
            raise ParameterError(f"FromState needs t1 > t0, got t0={self.t0!r}, t1={self.t1!r}")

    def derivatives(self, t: npt.ArrayLike) -> Array:
        ta = np.asarray(t, dtype=np.float64)
        dur = self.t1 - self.t0
        tau = np.clip((ta - self.t0) / dur, 0.0, 1.0)
        dist, slope = self.value1 - self.value0, self.rate0 * dur
        out = np.empty((5, *ta.shape))
        out[0] = self.value0 + dist * np.polyval(_SD[0], tau) + slope * np.polyval(_QD[0], tau)
        inside = ta < self.t1
        for k in range(1, 5):
            d = (dist * np.polyval(_SD[k], tau) + slope * np.polyval(_QD[k], tau)) / dur**k
            out[k] = np.where(inside, d, 0.0)
        return out

    def at(self, t: float) -> list[float]:
        dur = self.t1 - self.t0
        tau = min(1.0, max(0.0, (t - self.t0) / dur))
        dist, slope = self.value1 - self.value0, self.rate0 * dur
        out = [self.value0 + dist * horner(_SD_PY[0], tau) + slope * horner(_QD_PY[0], tau)]
        inside = t < self.t1
        for k in range(1, 5):
            out.append((dist * horner(_SD_PY[k], tau) + slope * horner(_QD_PY[k], tau)) / dur**k if inside else 0.0)
        return out


@dataclass(frozen=True, slots=True)
class Spliced:
    """``first`` before ``t_switch``, ``then`` from it on."""

    first: Profile
    then: Profile
    t_switch: float

    def derivatives(self, t: npt.ArrayLike) -> Array:
        ta = np.asarray(t, dtype=np.float64)
        if ta.ndim == 0:
            return (self.first if float(ta) < self.t_switch else self.then).derivatives(ta)
        return np.where(ta < self.t_switch, self.first.derivatives(ta), self.then.derivatives(ta))

    def at(self, t: float) -> list[float]:
        return (self.first if t < self.t_switch else self.then).at(t)


def peak_deceleration(distance: float, rate0: float, duration: float) -> float:
    """The largest deceleration (negative acceleration, as a positive number) of :class:`FromState` over
    ``duration`` from ``rate0`` towards a target ``distance`` ahead [units of distance / time^2]."""
    tau = np.linspace(0.0, 1.0, 129)
    acc = (distance * np.polyval(_SD[2], tau) + rate0 * duration * np.polyval(_QD[2], tau)) / duration**2
    return float(max(0.0, -acc.min()))


def approach_duration(distance: float, rate0: float, max_decel: float, nominal: float) -> float:
    """How long :class:`FromState` takes from ``rate0`` to rest ``distance`` ahead: ``nominal`` when the vehicle
    is slow for it; when fast, the time that rises monotonically with about the least deceleration
    (``R = v0 T / D = 2.25``); longer when even that needs more than ``max_decel`` (the path then passes the
    target and comes back: the least overshoot the bound allows)."""
    if not (max_decel > 0 and nominal > 0):
        raise ParameterError(f"max_decel and nominal must be > 0, got {max_decel!r}, {nominal!r}")
    dur = nominal
    if distance > 0 and rate0 > 0:
        dur = min(nominal, APPROACH_RATIO * distance / rate0)
    for _ in range(60):
        if peak_deceleration(distance, rate0, dur) <= max_decel:
            break
        dur *= 1.1
    return dur
