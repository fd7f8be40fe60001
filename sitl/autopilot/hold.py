"""The emulated autopilot's own flight modes: stick-stabilised flight, altitude and position hold, landing.

A small cascaded controller (position P -> velocity PI -> tilt and collective), enough to hold, land and fail safe
the way the real autopilots' modes do; it uses only the autopilot's own hover-thrust parameter, never the plant's
true value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sitl.geometry import Vec3, euler_from_quat, quat_from_euler
from sitl.inner_loop import InnerSetpoint
from sitl.plants.base import RigidState

G = 9.80665


@dataclass
class HoldController:
    """Holds a position (or a climb rate) and a heading. Call :meth:`capture` on entering a mode."""

    hover_collective: float
    pos_p: float = 1.0  # [1/s]
    vel_p: float = 2.0  # [1/s]
    vel_i: float = 0.5  # [1/s^2]
    max_speed_xy_m_s: float = 3.0
    max_speed_up_m_s: float = 2.5
    max_speed_down_m_s: float = 1.5
    tilt_max_rad: float = math.radians(30.0)
    target_ned_m: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    _vz_integ: float = 0.0
    _xy_integ: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def capture(self, state: RigidState) -> None:
        """Hold where the vehicle is now, with its current heading."""
        self.target_ned_m = state.pos_ned_m
        self.yaw_rad = euler_from_quat(state.q)[2]
        self._vz_integ = 0.0
        self._xy_integ = [0.0, 0.0]

    def setpoint(
        self,
        dt_s: float,
        state: RigidState,
        *,
        climb_rate_m_s: float | None = None,
        hold_xy: bool = True,
        level: bool = False,
    ) -> InnerSetpoint:
        """Attitude and collective that hold the target (or climb at ``climb_rate_m_s``, up positive)."""
        px, py, pz = state.pos_ned_m
        vx, vy, vz = state.vel_ned_m_s
        tx, ty, tz = self.target_ned_m
        if climb_rate_m_s is None:
            vz_sp = self.pos_p * (tz - pz)
        else:
            vz_sp = -climb_rate_m_s
            self.target_ned_m = (tx, ty, pz)
        vz_sp = min(self.max_speed_down_m_s, max(-self.max_speed_up_m_s, vz_sp))
        ez = vz_sp - vz
        if not state.on_ground:
            self._vz_integ = min(5.0, max(-5.0, self._vz_integ + self.vel_i * 2 * ez * dt_s))
        az = self.vel_p * 2 * ez + self._vz_integ  # NED, down positive
        if hold_xy and not level:
            vx_sp = self.pos_p * (tx - px)
            vy_sp = self.pos_p * (ty - py)
            n = math.hypot(vx_sp, vy_sp)
            if n > self.max_speed_xy_m_s:
                vx_sp, vy_sp = vx_sp * self.max_speed_xy_m_s / n, vy_sp * self.max_speed_xy_m_s / n
            ex, ey = vx_sp - vx, vy_sp - vy
            if not state.on_ground:
                self._xy_integ[0] = min(3.0, max(-3.0, self._xy_integ[0] + self.vel_i * ex * dt_s))
                self._xy_integ[1] = min(3.0, max(-3.0, self._xy_integ[1] + self.vel_i * ey * dt_s))
            ax = self.vel_p * ex + self._xy_integ[0]
            ay = self.vel_p * ey + self._xy_integ[1]
        else:
            ax = ay = 0.0
        # specific force to produce: a - g (NED); collective from its magnitude through the hover thrust
        fz = az - G
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        a_fwd = cy * ax + sy * ay
        a_right = -sy * ax + cy * ay
        pitch = math.atan2(a_fwd, -fz)  # nose down (negative pitch) to accelerate forward
        pitch = -min(self.tilt_max_rad, max(-self.tilt_max_rad, pitch))
        roll = math.atan2(a_right * math.cos(pitch), -fz)
        roll = min(self.tilt_max_rad, max(-self.tilt_max_rad, roll))
        ratio = max(0.0, -fz) / G / max(0.2, math.cos(roll) * math.cos(pitch))
        collective = min(1.0, max(0.0, self.hover_collective * ratio))
        return InnerSetpoint(quat_from_euler(roll, pitch, self.yaw_rad), collective)


def stick_setpoint(
    roll_stick: float, pitch_stick: float, yaw_stick: float, throttle: float, yaw_rad: float, tilt_max_rad: float
) -> InnerSetpoint:
    """Stabilised flight from sticks: roll right / pitch forward in [-1, 1] -> angles, yaw stick -> yaw rate,
    throttle [0, 1] -> collective."""
    roll = roll_stick * tilt_max_rad
    pitch = -pitch_stick * tilt_max_rad
    return InnerSetpoint(quat_from_euler(roll, pitch, yaw_rad), throttle, (0.0, 0.0, 0.0))
