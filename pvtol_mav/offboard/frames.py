"""The chapter's plane on a quad, in one place.

The PVTOL plane is the vertical plane through the take-off point across the take-off heading. Its lateral axis
``lat`` points to the vehicle's right at take-off (east for a north heading), so that a positive roll (FRD, right
wing down) accelerates the vehicle towards ``+lat``. The chapter's (2.2) has ``x'' = -sin(phi) u1``: hence
``x = -lat / L0`` and ``phi = roll``. ``y`` is the height above the take-off point over ``L0``. The along-track
axis (forward at take-off) is held by the pitch loop or the pilot, and the heading by the yaw loop or the pilot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.link.samples import AttitudeSample, PositionSample
from pvtol_mav.model.units import Scaling


@dataclass(frozen=True, slots=True)
class PlaneFrame:
    """Origin [m, NED] and heading [rad] at take-off."""

    north0_m: float
    east0_m: float
    down0_m: float
    heading_rad: float

    def lateral_m(self, north_m: float, east_m: float) -> float:
        """Position along the lateral axis [m] (right of the take-off heading)."""
        dn, de = north_m - self.north0_m, east_m - self.east0_m
        return -math.sin(self.heading_rad) * dn + math.cos(self.heading_rad) * de

    def along_m(self, north_m: float, east_m: float) -> float:
        """Position along the take-off heading [m]."""
        dn, de = north_m - self.north0_m, east_m - self.east0_m
        return math.cos(self.heading_rad) * dn + math.sin(self.heading_rad) * de

    def up_m(self, down_m: float) -> float:
        return self.down0_m - down_m

    def ned_of(self, lateral_m: float, up_m: float, along_m: float = 0.0) -> tuple[float, float, float]:
        """NED of a point given in the plane's axes."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return (self.north0_m + c * along_m - s * lateral_m, self.east0_m + s * along_m + c * lateral_m,
                self.down0_m - up_m)  # fmt: skip


@dataclass(frozen=True, slots=True)
class PlaneState:
    """The vehicle in the plane's axes [SI]: lateral, along and up positions [m] and velocities [m/s], roll [rad]
    and roll rate [rad/s], pitch and yaw [rad]."""

    t_s: float
    lat_m: float
    v_lat_m_s: float
    up_m: float
    v_up_m_s: float
    roll_rad: float
    roll_rate_rad_s: float
    along_m: float
    v_along_m_s: float
    pitch_rad: float
    yaw_rad: float

    def chapter(self, scaling: Scaling) -> tuple[float, float, float, float, float, float]:
        """``(x, x', y, y', phi, phi')`` in the chapter's normalised units."""
        L0, T0 = scaling.length_m, scaling.time_s
        v = T0 / L0
        return (-self.lat_m / L0, -self.v_lat_m_s * v, self.up_m / L0, self.v_up_m_s * v, self.roll_rad,
                self.roll_rate_rad_s * T0)  # fmt: skip


def plane_state(frame: PlaneFrame, pos: PositionSample, att: AttitudeSample) -> PlaneState:
    c, s = math.cos(frame.heading_rad), math.sin(frame.heading_rad)
    return PlaneState(
        t_s=pos.t_boot_s,
        lat_m=frame.lateral_m(pos.north_m, pos.east_m),
        v_lat_m_s=-s * pos.vn_m_s + c * pos.ve_m_s,
        up_m=frame.up_m(pos.down_m),
        v_up_m_s=-pos.vd_m_s,
        roll_rad=att.roll_rad,
        roll_rate_rad_s=att.roll_rate_rad_s,
        along_m=frame.along_m(pos.north_m, pos.east_m),
        v_along_m_s=c * pos.vn_m_s + s * pos.ve_m_s,
        pitch_rad=att.pitch_rad,
        yaw_rad=att.yaw_rad,
    )


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
