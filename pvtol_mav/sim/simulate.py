"""Closed-loop simulation of the PVTOL (2.1) under the laws (2.8)-(2.10) and (2.63).

Fixed-step RK4 on the plant; the controller is sampled every ``period`` and its ``(u1, u2)`` held in between
(zero-order hold), as on a real flight computer. Measurements are the positions ``(x, y, phi)``, optionally noisy
(Gaussian, seeded) and delayed; velocities come from the chosen estimator, or, with ``estimator="exact"``, are
the plant's own (state feedback). A batch of initial states, shape ``(N, 6)``, is integrated at once: every
operation is a numpy operation over the batch, the only Python loop is over time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from pvtol_mav.control.estimators import ESTIMATORS, make_estimator
from pvtol_mav.control.gains import Gains
from pvtol_mav.control.pvtol import feedforward, pvtol_control
from pvtol_mav.control.reference import Trajectory
from pvtol_mav.errors import ParameterError
from pvtol_mav.model.dynamics import IPHI, IPHID, IX, IXD, IY, IYD, pvtol_rhs
from pvtol_mav.sim.result import SimResult

__all__ = ["simulate"]

Array = npt.NDArray[np.float64]

_POS = [IX, IY, IPHI]
_VEL = [IXD, IYD, IPHID]


def _nonneg(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def _noise_vector(noise_std: float | Sequence[float]) -> Array:
    if isinstance(noise_std, (int, float)):
        vals = [float(noise_std)] * 3
    else:
        vals = [float(v) for v in noise_std]
        if len(vals) != 3:
            raise ParameterError(f"noise_std must be one number or three (x, y, phi), got {len(vals)} values")
    for v in vals:
        _nonneg("noise_std", v)
    return np.array(vals)


def simulate(
    x0: npt.ArrayLike,
    gains: Gains,
    *,
    duration: float,
    dt: float = 0.01,
    period: float | None = None,
    reference: Trajectory | None = None,
    estimator: str = "exact",
    estimator_params: Mapping[str, float] | None = None,
    noise_std: float | Sequence[float] = 0.0,
    delay: float = 0.0,
    eps: float = 0.0,
    eps_model: float | None = None,
    seed: int | None = None,
    record_every: int = 1,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Simulate the closed loop from ``x0``.

    Parameters
    ----------
    x0
        Initial state ``(6,)`` or a batch ``(N, 6)``: ``(x, x', y, y', phi, phi')`` [normalised].
    gains
        Gains of both laws.
    duration
        Simulated time [normalised], > 0.
    dt
        Integration step [normalised]; lowered so that ``period`` is a whole number of steps.
    period
        Controller sampling period ``T`` [normalised]; ``None`` = every integration step (continuous-time law).
        The chapter's 71 ms is 0.222 with ``L0 = 1 m``.
    reference
        What to follow; default: hover at the origin, ``Trajectory.hover(0, 0)``.
    estimator
        ``"exact"`` (the plant's velocities) or one of :data:`pvtol_mav.control.ESTIMATORS`.
    estimator_params
        Passed to :func:`pvtol_mav.control.make_estimator`.
    noise_std
        Standard deviation of the position measurement noise: one number, or ``(x, y, phi)`` [normalised, rad].
    delay
        Measurement delay [normalised], rounded to a whole number of integration steps.
    eps
        The plant's epsilon in (2.1).
    eps_model
        The controller's epsilon (Olfati-Saber coordinates (2.5)-(2.7)); default ``eps`` (exact compensation).
    seed
        Seed of the noise generator.
    record_every
        Keep every ``record_every``-th step (the maxima are over all steps); for long batched runs.
    progress
        Called with the simulated time reached [normalised], a few hundred times over the run (a command line's
        progress bar); nothing here reads a clock or prints.
    """
    s0 = np.array(x0, dtype=np.float64)
    single = s0.ndim == 1
    if s0.shape[-1:] != (6,) or s0.ndim not in (1, 2):
        raise ParameterError(f"x0 must have shape (6,) or (N, 6), got {s0.shape}")
    if not np.all(np.isfinite(s0)):
        raise ParameterError("x0 must be finite")
    state = s0.reshape(-1, 6).copy()
    dur = float(duration)
    if not (math.isfinite(dur) and dur > 0.0):
        raise ParameterError(f"duration must be a finite number > 0, got {duration!r}")
    dt_req = float(dt)
    if not (math.isfinite(dt_req) and dt_req > 0.0):
        raise ParameterError(f"dt must be a finite number > 0, got {dt!r}")
    if period is None:
        n_sub, h = 1, dt_req
    else:
        per = float(period)
        if not (math.isfinite(per) and per > 0.0):
            raise ParameterError(f"period must be a finite number > 0, got {period!r}")
        n_sub = max(1, math.ceil(per / dt_req - 1e-9))
        h = per / n_sub
    if record_every < 1:
        raise ParameterError(f"record_every must be an integer >= 1, got {record_every!r}")
    if estimator != "exact" and estimator not in ESTIMATORS:
        raise ParameterError(f"estimator must be 'exact' or one of {', '.join(ESTIMATORS)}; got {estimator!r}")
    sigma = _noise_vector(noise_std)
    delay_steps = round(_nonneg("delay", delay) / h)
    eps_c = float(eps if eps_model is None else eps_model)
    traj = reference if reference is not None else Trajectory.hover()

    n_steps = max(1, math.ceil(dur / h - 1e-9))
    n = state.shape[0]
    rng = np.random.default_rng(seed)
    est = None if estimator == "exact" else make_estimator(estimator, h * n_sub, **dict(estimator_params or {}))

    # the reference at every sampling instant, computed once
    t_samples = np.arange(0, n_steps + n_sub, n_sub) * h
    ff_all = feedforward(traj.sample(t_samples))

    rec_idx = np.arange(0, n_steps + 1, record_every)
    if rec_idx[-1] != n_steps:
        rec_idx = np.append(rec_idx, n_steps)
    n_rec = len(rec_idx)
    states = np.empty((n_rec, n, 6))
    u1_rec = np.empty((n_rec, n))
    u2_rec = np.empty((n_rec, n))
    max_u2 = np.zeros(n)
    max_phi = np.abs(state[:, IPHI]).copy()

    history: deque[Array] = deque(maxlen=delay_steps + 1)
    u1 = np.ones(n)
    u2 = np.zeros(n)
    r = 0
    every = max(1, n_steps // 200)
    for k in range(n_steps + 1):
        if progress is not None and k % every == 0:
            progress(k * h)
        history.append(state)
        if k % n_sub == 0:
            meas = history[0]
            pos = meas[:, _POS]
            if sigma.any():
                pos = pos + rng.standard_normal(pos.shape) * sigma
            est_state = np.empty_like(meas)
            if est is None:
                est_state[:, _POS] = pos
                est_state[:, _VEL] = meas[:, _VEL]
            else:
                q_hat, v_hat = est.update(pos)
                est_state[:, _POS] = q_hat
                est_state[:, _VEL] = v_hat
            u1, u2 = pvtol_control(est_state, gains, ff_all.at(k // n_sub), eps_c)
            np.maximum(max_u2, np.abs(u2), out=max_u2)
        if r < n_rec and rec_idx[r] == k:
            states[r] = state
            u1_rec[r] = u1
            u2_rec[r] = u2
            r += 1
        if k == n_steps:
            break
        # RK4 with (u1, u2) held over the step
        k1 = pvtol_rhs(0.0, state, u1, u2, eps)
        k2 = pvtol_rhs(0.0, state + 0.5 * h * k1, u1, u2, eps)
        k3 = pvtol_rhs(0.0, state + 0.5 * h * k2, u1, u2, eps)
        k4 = pvtol_rhs(0.0, state + h * k3, u1, u2, eps)
        state = state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        np.maximum(max_phi, np.abs(state[:, IPHI]), out=max_phi)

    t_rec = (rec_idx * h).astype(np.float64)
    ff_rec = feedforward(traj.sample(t_rec))
    if single:
        states, u1_rec, u2_rec = states[:, 0], u1_rec[:, 0], u2_rec[:, 0]
        max_u2_out, max_phi_out = max_u2[0], max_phi[0]
    else:
        max_u2_out, max_phi_out = max_u2, max_phi
    return SimResult(
        t=t_rec,
        states=states,
        x_ref=np.asarray(ff_rec.x_r),
        y_ref=np.asarray(ff_rec.y_r),
        phi_ref=np.asarray(ff_rec.phi_r),
        u1=u1_rec,
        u2=u2_rec,
        max_abs_u2=np.asarray(max_u2_out),
        max_abs_phi=np.asarray(max_phi_out),
        dt=h,
        period=h * n_sub,
    )
