"""Quaternion and frame helpers on plain floats (fast in a 500 Hz Python loop).

Quaternions are ``(w, x, y, z)`` and rotate body FRD vectors into local NED (the attitude MAVLink reports in
ATTITUDE_QUATERNION and expects in SET_ATTITUDE_TARGET). Euler angles are ZYX: yaw, then pitch, then roll [rad].
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """ZYX Euler angles [rad] -> unit quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quat) -> Vec3:
    """Unit quaternion -> ZYX Euler angles ``(roll, pitch, yaw)`` [rad]."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    pitch = math.copysign(math.pi / 2, s) if abs(s) >= 1 else math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """Body vector -> NED: ``R(q) v``."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2 * (y * vz - z * vy)
    ty = 2 * (z * vx - x * vz)
    tz = 2 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def rotate_inv(q: Quat, v: Vec3) -> Vec3:
    """NED vector -> body: ``R(q)^T v``."""
    return rotate(quat_conj(q), v)


def body_z_ned(q: Quat) -> Vec3:
    """The body z axis (down through the frame) in NED: third column of ``R(q)``."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def attitude_error(q: Quat, q_sp: Quat) -> Vec3:
    """Rotation vector (body frame, [rad]) that takes ``q`` to ``q_sp``; the shorter way round."""
    e = quat_mul(quat_conj(q), q_sp)
    w, x, y, z = e
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        return (2 * x, 2 * y, 2 * z)
    angle = 2 * math.atan2(s, w)
    k = angle / s
    return (k * x, k * y, k * z)


def limit_tilt(q_sp: Quat, tilt_max_rad: float) -> Quat:
    """Keep the yaw of ``q_sp`` and shrink its tilt (angle between body z and NED z) to at most ``tilt_max_rad``."""
    bz = body_z_ned(q_sp)
    tilt = math.acos(max(-1.0, min(1.0, bz[2])))
    if tilt <= tilt_max_rad:
        return q_sp
    roll, pitch, yaw = euler_from_quat(q_sp)
    scale = tilt_max_rad / tilt
    return quat_from_euler(roll * scale, pitch * scale, yaw)
