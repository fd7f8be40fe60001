"""Checks shared by both flavours on an incoming SET_ATTITUDE_TARGET."""

from __future__ import annotations

import math
from typing import Any

from sitl.geometry import Quat

UNIT_TOLERANCE = 1e-3


def addressed_to_us(msg: Any, sysid: int, compid: int) -> bool:
    """Target system/component ours or 0 (broadcast)."""
    return msg.target_system in (0, sysid) and msg.target_component in (0, compid)


def unit_quaternion(q: Any) -> Quat | None:
    """The quaternion if finite and unit within 1e-3, else None."""
    if len(q) != 4 or not all(math.isfinite(v) for v in q):
        return None
    n = math.sqrt(sum(v * v for v in q))
    if abs(n - 1.0) > UNIT_TOLERANCE:
        return None
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
