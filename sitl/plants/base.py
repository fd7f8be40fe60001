"""What every plant gives the autopilot emulator: a state in NED/FRD, SI units, and a step function."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from sitl.geometry import Quat, Vec3


@dataclass(slots=True)
class RigidState:
    """Kinematic state of the vehicle [SI]: position and velocity in local NED (origin at home, z down), attitude
    body FRD -> NED, body rates [rad/s], and whether it rests on the ground."""

    pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    q: Quat = (1.0, 0.0, 0.0, 0.0)
    rates_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
    on_ground: bool = True
    accel_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)


@dataclass(slots=True)
class Actuation:
    """What the inner loop asks of the plant: collective thrust command [0..1, raw, the autopilot's meaning],
    body torque demand as angular accelerations [rad/s^2], and whether the motors may spin (armed)."""

    collective: float = 0.0
    alpha_frd_rad_s2: Vec3 = (0.0, 0.0, 0.0)
    armed: bool = False


class Plant(Protocol):
    """A physics model stepped at a fixed rate."""

    name: str
    state: RigidState

    def step(self, dt_s: float, act: Actuation, wind_ned_m_s: Vec3) -> None:
        """Advance by ``dt_s`` [s] under ``act`` and the wind."""
        ...

    def hover_collective(self) -> float:
        """The collective command [0..1] that holds the vehicle level in still air."""
        ...

    def mass_kg(self) -> float:
        """Vehicle mass [kg]."""
        ...
