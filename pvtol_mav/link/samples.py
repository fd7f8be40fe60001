"""What the link hands the offboard layer: validated telemetry samples and vehicle status, in SI, NED/FRD."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.errors import PvtolError


class SampleError(PvtolError, ValueError):
    """A telemetry value that cannot be used (NaN, infinite, out of order); the message says which field."""


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise SampleError(f"{name} is not finite: {v!r}")


@dataclass(frozen=True, slots=True)
class PositionSample:
    """LOCAL_POSITION_NED: ``t_boot_s`` vehicle time [s]; position [m] and velocity [m/s] in local NED."""

    t_boot_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float

    def __post_init__(self) -> None:
        _finite("LOCAL_POSITION_NED", self.t_boot_s, self.north_m, self.east_m, self.down_m)
        _finite("LOCAL_POSITION_NED velocity", self.vn_m_s, self.ve_m_s, self.vd_m_s)


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """ATTITUDE: ZYX Euler angles [rad] and body FRD rates [rad/s] at ``t_boot_s`` [s]."""

    t_boot_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float

    def __post_init__(self) -> None:
        _finite("ATTITUDE", self.t_boot_s, self.roll_rad, self.pitch_rad, self.yaw_rad)
        _finite("ATTITUDE rates", self.roll_rate_rad_s, self.pitch_rate_rad_s, self.yaw_rate_rad_s)


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """From HEARTBEAT and EXTENDED_SYS_STATE."""

    autopilot: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    landed_state: int = 0  # MAV_LANDED_STATE: 1 on ground, 2 in air, 3 take-off, 4 landing

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & 128)
