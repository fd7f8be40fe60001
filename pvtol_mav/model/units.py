"""Physical (SI) units <-> the chapter's normalised units (gravity = 1).

With a length scale ``L0`` [m] and ``T0 = sqrt(L0 / g)`` [s]: ``x = x_m / L0``, ``t = t_s / T0``, velocities
``v T0 / L0``, angles unchanged, angular rates ``omega T0``, ``u1 = thrust / (m g)`` (1 = hover when level) and
``u2 = phi_ddot T0^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pvtol_mav.errors import ParameterError
from pvtol_mav.model.dynamics import IPHID, IX, IXD, IY, IYD

__all__ = ["STANDARD_GRAVITY", "Scaling"]

STANDARD_GRAVITY = 9.80665  # [m/s^2]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Scaling:
    """The length scale that turns SI quantities into the chapter's normalised ones.

    Attributes
    ----------
    length_m
        ``L0`` [m], > 0. The default 1 m makes the chapter's T = 71 ms sampling a normalised period of 0.222.
    gravity_m_s2
        ``g`` [m/s^2], > 0.
    """

    length_m: float = 1.0
    gravity_m_s2: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        for name in ("length_m", "gravity_m_s2"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ParameterError(f"Scaling.{name} must be a finite number > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)

    @property
    def time_s(self) -> float:
        """``T0 = sqrt(L0 / g)`` [s]."""
        return math.sqrt(self.length_m / self.gravity_m_s2)

    @property
    def speed_m_s(self) -> float:
        """Velocity unit ``L0 / T0`` [m/s]."""
        return self.length_m / self.time_s

    def time_to_norm(self, t_s: npt.ArrayLike) -> Array:
        """[s] -> normalised time."""
        return np.asarray(t_s, dtype=np.float64) / self.time_s

    def time_from_norm(self, t: npt.ArrayLike) -> Array:
        """Normalised time -> [s]."""
        return np.asarray(t, dtype=np.float64) * self.time_s

    def state_to_norm(self, state_si: npt.ArrayLike) -> Array:
        """``(x_m, vx_m_s, y_m, vy_m_s, phi_rad, phi_dot_rad_s)`` -> normalised state."""
        s = np.array(state_si, dtype=np.float64, copy=True)
        s[..., [IX, IY]] /= self.length_m
        s[..., [IXD, IYD]] /= self.speed_m_s
        s[..., IPHID] *= self.time_s
        return s

    def state_from_norm(self, state: npt.ArrayLike) -> Array:
        """Normalised state -> ``(x_m, vx_m_s, y_m, vy_m_s, phi_rad, phi_dot_rad_s)``."""
        s = np.array(state, dtype=np.float64, copy=True)
        s[..., [IX, IY]] *= self.length_m
        s[..., [IXD, IYD]] *= self.speed_m_s
        s[..., IPHID] /= self.time_s
        return s

    def u1_from_thrust(self, thrust_n: npt.ArrayLike, mass_kg: float) -> Array:
        """Thrust [N] of a vehicle of ``mass_kg`` [kg] -> ``u1 = thrust / (m g)``."""
        return np.asarray(thrust_n, dtype=np.float64) / (mass_kg * self.gravity_m_s2)

    def thrust_from_u1(self, u1: npt.ArrayLike, mass_kg: float) -> Array:
        """``u1`` -> thrust [N] = ``u1 m g``."""
        return np.asarray(u1, dtype=np.float64) * (mass_kg * self.gravity_m_s2)

    def u2_from_roll_accel(self, roll_accel_rad_s2: npt.ArrayLike) -> Array:
        """Roll acceleration [rad/s^2] -> ``u2 = phi_ddot T0^2``."""
        return np.asarray(roll_accel_rad_s2, dtype=np.float64) * self.time_s**2

    def roll_accel_from_u2(self, u2: npt.ArrayLike) -> Array:
        """``u2`` -> roll acceleration [rad/s^2] = ``u2 / T0^2``."""
        return np.asarray(u2, dtype=np.float64) / self.time_s**2
