"""The result of a closed-loop simulation: named arrays and a summary."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pvtol_mav.model.dynamics import IPHI, IPHID, IX, IXD, IY, IYD

__all__ = ["SimResult"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SimResult:
    """A simulated flight (or a batch of them), in normalised units.

    Arrays have time first. With a single initial state the batch axis is absent: ``states`` is ``(n, 6)`` and
    ``u1`` is ``(n,)``; with ``N`` initial states they are ``(n, N, 6)`` and ``(n, N)``.

    Attributes
    ----------
    t
        Recorded times ``(n,)`` [normalised]; every ``record_every``-th integration step.
    states
        ``(x, x', y, y', phi, phi')`` at those times.
    x_ref, y_ref, phi_ref
        The reference (``(n,)``): lateral position, altitude, and the feed-forward roll ``phi_r`` [rad].
    u1, u2
        The inputs held over the step that starts at each recorded time.
    max_abs_u2, max_abs_phi
        Over *every* integration step, not only the recorded ones: shape ``()`` or ``(N,)``.
    dt, period
        Integration step and controller sampling period [normalised].
    """

    t: Array
    states: Array
    x_ref: Array
    y_ref: Array
    phi_ref: Array
    u1: Array
    u2: Array
    max_abs_u2: Array
    max_abs_phi: Array
    dt: float
    period: float

    @property
    def x(self) -> Array:
        return self.states[..., IX]

    @property
    def x_dot(self) -> Array:
        return self.states[..., IXD]

    @property
    def y(self) -> Array:
        return self.states[..., IY]

    @property
    def y_dot(self) -> Array:
        return self.states[..., IYD]

    @property
    def phi(self) -> Array:
        return self.states[..., IPHI]

    @property
    def phi_dot(self) -> Array:
        return self.states[..., IPHID]

    @property
    def batched(self) -> bool:
        return self.states.ndim == 3

    def _bcast(self, ref: Array) -> Array:
        return ref[:, None] if self.batched else ref

    @property
    def error_x(self) -> Array:
        """``x - x_ref`` ``(n[, N])``."""
        return self.x - self._bcast(self.x_ref)

    @property
    def error_y(self) -> Array:
        """``y - y_ref`` ``(n[, N])``."""
        return self.y - self._bcast(self.y_ref)

    def settling_time(self, tol: float) -> Array:
        """First recorded time after which ``|x - x_ref|``, ``|y - y_ref|`` and ``|phi - phi_r|`` all stay below
        ``tol``; ``inf`` where they never do. Shape ``()`` or ``(N,)``."""
        err = np.maximum.reduce(
            [np.abs(self.error_x), np.abs(self.error_y), np.abs(self.phi - self._bcast(self.phi_ref))]
        )
        outside = ~(err < tol)  # NaN counts as outside
        n = len(self.t)
        # index of the last sample outside the band, -1 if none
        rev_first = np.argmax(outside[::-1], axis=0)
        any_out = outside.any(axis=0)
        last_out = np.where(any_out, n - 1 - rev_first, -1)
        settled = last_out < n - 1
        idx = np.clip(last_out + 1, 0, n - 1)
        return np.where(settled, self.t[idx], np.inf)

    def summary(self, tol: float = 1e-2) -> dict[str, Any]:
        """Final errors, settling time (band ``tol``), max ``|u2|`` and ``|phi|``; floats, or lists for a batch."""

        def out(v: Array) -> Any:
            a = np.asarray(v, dtype=np.float64)
            return a.tolist() if a.ndim else float(a)

        return {
            "final_error_x": out(self.error_x[-1]),
            "final_error_y": out(self.error_y[-1]),
            "final_phi_rad": out(self.phi[-1]),
            "settling_time": out(self.settling_time(tol)),
            "settling_tol": float(tol),
            "max_abs_u2": out(self.max_abs_u2),
            "max_abs_phi_rad": out(self.max_abs_phi),
            "duration": float(self.t[-1]),
            "dt": self.dt,
            "period": self.period,
        }
