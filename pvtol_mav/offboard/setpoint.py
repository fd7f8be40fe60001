"""From the laws' ``(u1, u2)`` and a pitch and yaw to an attitude/thrust setpoint; the quaternion built here.

Thrust: ``u1 = thrust / (m g)``. A collective command ``c`` in [0, 1] of a multicopter gives a thrust ~ motor
speed^2; with PX4's THR_MDL_FAC ``f`` the command is ``c = (1 - f) w + f w^2`` for a normalised speed ``w``, and
hover is ``c_h``. So ``w = w_h sqrt(u1)`` and ``c = (1 - f) w + f w^2`` (``f = 1``: thrust linear in ``c``, as
ArduPilot's thrust mode with MOT_THST_EXPO). Where the autopilot applies its own tilt compensation (ArduPilot,
GUID_OPTIONS bit 3) the service sends the level thrust ``u1 cos(sigma_p(phi)) = r1 + 1``, never dividing twice.

Roll: the autopilot's inner loop is taken as an attitude P loop (gain ``K_att`` [1/s], PX4 MC_ROLL_P) over a rate
loop of bandwidth ``K_r`` [1/s]: ``phi'' ~ K_r (K_att (phi_sp - phi) - phi')``. Asking for ``phi'' = u2`` gives
``phi_sp = phi + (phi' + u2 / K_r) / K_att`` and a roll-rate setpoint ``phi' + u2 / K_r``. Limits: it holds while
the inner loop is faster than the PVTOL loop (poles at -1/T0 = -3 rad/s for L0 = 1 m against ``K_att`` = 6.5 and
``K_r`` ~ 20); the gains must match the autopilot's; the roll-rate measurement enters with weight ``1/K_att``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.errors import PvtolError

UNIT_TOLERANCE = 1e-6


class SetpointError(PvtolError, ValueError):
    """A setpoint that must not be sent: non-finite, not unit, or outside its limits."""


@dataclass(frozen=True, slots=True)
class Limits:
    """Tilt [rad] and collective [0..1] limits enforced on every setpoint."""

    tilt_max_rad: float = math.radians(35.0)
    thrust_min: float = 0.05
    thrust_max: float = 0.9

    def __post_init__(self) -> None:
        if not 0.0 < self.tilt_max_rad < math.pi / 2:
            raise SetpointError(f"tilt limit must be in (0, 90) deg, got {math.degrees(self.tilt_max_rad):g}")
        if not 0.0 <= self.thrust_min < self.thrust_max <= 1.0:
            raise SetpointError(f"thrust limits need 0 <= min < max <= 1, got {self.thrust_min}, {self.thrust_max}")


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What goes into SET_ATTITUDE_TARGET: ``q`` (w, x, y, z) NED -> FRD, ``thrust`` field, the roll rate
    [rad/s], and the Euler angles [rad] and collective [0..1] it was built from (for logs)."""

    q: tuple[float, float, float, float]
    thrust: float
    roll_rate_rad_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    collective: float

    def __post_init__(self) -> None:
        values = (*self.q, self.thrust, self.roll_rate_rad_s, self.collective)
        if not all(math.isfinite(v) for v in values):
            raise SetpointError(f"non-finite setpoint {self}")
        if abs(math.sqrt(sum(v * v for v in self.q)) - 1.0) > UNIT_TOLERANCE:
            raise SetpointError(f"quaternion not unit: {self.q}")
        if not 0.0 <= self.thrust <= 1.0:
            raise SetpointError(f"thrust {self.thrust} outside [0, 1]")


def quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> unit quaternion (w, x, y, z), the rotation LOCAL_NED -> BODY_FRD MAVLink expects."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)  # fmt: skip


def collective_for(u1: float, hover: float, model_factor: float) -> float:
    """Collective command for ``u1`` (thrust over weight) given the hover collective and THR_MDL_FAC."""
    f = model_factor
    c_h = hover
    # the hover speed w_h solves c_h = (1 - f) w + f w^2
    w_h = c_h if f <= 0 else (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * c_h)) / (2 * f)
    w = w_h * math.sqrt(max(u1, 0.0))
    return (1 - f) * w + f * w * w


@dataclass(frozen=True, slots=True)
class InnerLoopModel:
    att_p: float = 6.5  # [1/s]
    rate_bandwidth: float = 20.0  # [1/s]


def build_setpoint(
    *,
    u1: float,
    u2_rad_s2: float,
    roll_rad: float,
    roll_rate_rad_s: float,
    pitch_sp_rad: float,
    yaw_sp_rad: float,
    hover: float,
    model_factor: float,
    limits: Limits,
    inner: InnerLoopModel,
    level_thrust: bool,
    p_rad: float,
    thrust_field: float | None = None,
) -> Setpoint:
    """The setpoint for the laws' output. ``level_thrust``: the autopilot divides by cos(tilt) itself, so the
    ``1/cos(sigma_p(phi))`` of (2.8) is taken back out. ``thrust_field`` overrides what goes in the thrust field
    (ArduPilot's climb-rate meaning)."""
    rate_sp = roll_rate_rad_s + u2_rad_s2 / inner.rate_bandwidth
    roll_sp = roll_rad + rate_sp / inner.att_p
    t = limits.tilt_max_rad
    roll_sp = min(t, max(-t, roll_sp))
    pitch_sp = min(t, max(-t, pitch_sp_rad))
    ratio = u1 * math.cos(min(p_rad, max(-p_rad, roll_rad))) if level_thrust else u1
    c = collective_for(ratio, hover, model_factor)
    c = min(limits.thrust_max, max(limits.thrust_min, c))
    field = c if thrust_field is None else min(1.0, max(0.0, thrust_field))
    return Setpoint(quaternion(roll_sp, pitch_sp, yaw_sp_rad), field, rate_sp, roll_sp, pitch_sp, yaw_sp_rad, c)
