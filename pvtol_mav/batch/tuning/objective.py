"""What a gain set is worth under a user's conditions, on the batched numerical simulation (pure: numbers in,
numbers out).

A candidate is the gains of (2.63) and (2.8)-(2.10) — ``a, b, c, d, a1, a2`` — and the length scale ``L0`` [m]
that turns them into physical units. It is flown, in one numpy batch per case, from ``n`` initial states near
hover with the user's sampling period, derivative estimator and position noise, at the low, middle and high end
of the latency range (a measurement delay of the round trip), and once through a lateral step. The scores, in
physical units: the hover RMS [m] (lateral and altitude, the worst over the latencies: robustness to the
latency range), the step's settling time into a 5 cm band [s], and the worst roll |φ| [rad] anywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvtol_mav.control import Gains
from pvtol_mav.control.reference import Constant, Trajectory
from pvtol_mav.model import Scaling
from pvtol_mav.sim import simulate

PHI_LIMIT_RAD = 0.6  # a candidate that banks beyond ~34 degrees is penalised
SETTLE_BAND_M = 0.05


class ConditionsError(ValueError):
    """A tuning condition out of range; the message names it."""


@dataclass(frozen=True)
class Conditions:
    """The user's set-up: control period [s], derivative estimator, position noise [m] (1 sigma), one-way link
    latency range [s], the plant's ε [m], the hover time and the lateral step [m] to score."""

    period_s: float = 0.071
    estimator: str = "backward"
    noise_m: float = 0.005
    latency_s: tuple[float, float] = (0.0, 0.0)
    eps_m: float = 0.0
    hover_s: float = 20.0
    step_m: float = 1.0
    # the built-in SITL of the verification flights, as a user's flight identified it (tune --from-log): its inner
    # loop's attitude gain [1/s] and its hover collective; None: the SITL's own
    inner_att_p: float | None = None
    hover_thrust: float | None = None
    # the altitude gains (a1, a2) held at these, not searched: the flight's altitude was the autopilot's own loop
    # (ArduCopter's climb-rate thrust, GUID_OPTIONS 0), which neither the simulation nor the SITL here flies
    altitude_gains: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not 0.004 <= self.period_s <= 0.5:
            raise ConditionsError(f"period_s must be in [0.004, 0.5], got {self.period_s!r}")
        if self.estimator not in ("backward", "filtered", "alpha-beta"):
            raise ConditionsError(f"estimator must be backward, filtered or alpha-beta, got {self.estimator!r}")
        lo, hi = self.latency_s
        if not 0.0 <= lo <= hi <= 1.0:
            raise ConditionsError(f"latency_s must be (lo, hi) with 0 <= lo <= hi <= 1, got {self.latency_s!r}")
        if not 0.0 <= self.noise_m <= 0.5 or not 0.0 <= self.eps_m <= 1.0:
            raise ConditionsError(f"noise_m must be in [0, 0.5] and eps_m in [0, 1], got {self.noise_m}, {self.eps_m}")
        if self.altitude_gains is not None and not all(math.isfinite(g) and g > 0.0 for g in self.altitude_gains):
            raise ConditionsError(f"altitude_gains must be two positive numbers, got {self.altitude_gains!r}")

    @property
    def latencies_s(self) -> tuple[float, ...]:
        lo, hi = self.latency_s
        return (lo,) if hi == lo else (lo, 0.5 * (lo + hi), hi)


@dataclass(frozen=True)
class Candidate:
    gains: Gains
    length_m: float


@dataclass(frozen=True)
class Scores:
    hover_rms_lateral_m: float
    hover_rms_altitude_m: float
    settling_s: float
    max_phi_rad: float

    @property
    def objective(self) -> float:
        """One number to minimise: hover RMS (lateral plus half the altitude's), a settling-time term, and a
        penalty for divergence or an excessive bank."""
        j = self.hover_rms_lateral_m + 0.5 * self.hover_rms_altitude_m + 0.002 * min(self.settling_s, 60.0)
        if not math.isfinite(j) or not self.max_phi_rad <= PHI_LIMIT_RAD:
            return 10.0 + (min(self.max_phi_rad, 10.0) if math.isfinite(self.max_phi_rad) else 10.0)
        return j


def evaluate(cand: Candidate, cond: Conditions, n: int = 256, seed: int = 0) -> Scores:
    """The scores of ``cand`` under ``cond`` (module docstring), ``n`` initial states per hover batch."""
    sc = Scaling(length_m=cand.length_m)
    T0, L0 = sc.time_s, sc.length_m
    period = cond.period_s / T0
    noise = (cond.noise_m / L0, cond.noise_m / L0, 0.0)
    rng = np.random.default_rng(seed)
    x0 = np.zeros((n, 6))
    x0[:, [0, 2]] = rng.normal(0.0, 0.05 / L0, size=(n, 2))  # within a few cm of the hover point
    dur = cond.hover_s / T0
    rms_lat, rms_alt, phi = 0.0, 0.0, 0.0
    with np.errstate(all="ignore"):
        for lat in cond.latencies_s:
            r = simulate(x0, cand.gains, duration=dur, dt=min(0.02, period / 4), period=period,
                         estimator=cond.estimator, noise_std=noise, delay=2.0 * lat / T0, eps=cond.eps_m / L0,
                         seed=seed + 1, record_every=5)  # fmt: skip
            half = r.t >= 0.5 * dur
            ex, ey = r.error_x[half], r.error_y[half]
            rms_lat = max(rms_lat, float(np.sqrt(np.mean(ex**2))) * L0)
            rms_alt = max(rms_alt, float(np.sqrt(np.mean(ey**2))) * L0)
            phi = max(phi, float(np.max(r.max_abs_phi)))
        lat = cond.latencies_s[-1]
        step = simulate(np.array([[cond.step_m / L0, 0, 0, 0, 0, 0]] * 8), cand.gains, duration=40.0 / T0,
                        dt=min(0.02, period / 4), period=period, estimator=cond.estimator, noise_std=noise,
                        delay=2.0 * lat / T0, eps=cond.eps_m / L0, seed=seed + 2, record_every=2,
                        reference=Trajectory(Constant(0.0), Constant(0.0)))  # fmt: skip
        settle = float(np.max(step.settling_time(SETTLE_BAND_M / L0))) * T0
        phi = max(phi, float(np.max(step.max_abs_phi)))
    if not all(math.isfinite(v) for v in (rms_lat, rms_alt)):
        rms_lat = rms_alt = math.inf
    return Scores(rms_lat, rms_alt, settle, phi)
