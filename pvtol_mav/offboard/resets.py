"""Estimator resets: a step of the local position that the velocity cannot explain.

PX4 and ArduPilot both reset their local frame: PX4 when GPS fusion starts after dead-reckoning (seen: a jump of
~160 m in its SITL), ArduPilot when the EKF changes its origin or its source. LOCAL_POSITION_NED carries no reset
counter, so the jump is found from consecutive samples: the residual ``dp - (v_prev + v) / 2 * dt`` beyond
``jump_m`` plus what an acceleration of ``accel_max`` could add over ``dt`` (long gaps on a lossy link).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.link.samples import PositionSample

ACCEL_MAX_M_S2 = 2.0 * 9.80665


@dataclass(frozen=True, slots=True)
class ResetEvent:
    """A reset at ``t_s`` [vehicle s]: the position step [m, NED] the velocity did not explain."""

    t_s: float
    dn_m: float
    de_m: float
    dd_m: float

    @property
    def size_m(self) -> float:
        return math.sqrt(self.dn_m**2 + self.de_m**2 + self.dd_m**2)


def unexplained_m(p0_m: float, v0_m_s: float, p1_m: float, v1_m_s: float, dt_s: float) -> float:
    """How far a position moved beyond what its velocity explains (trapezoid) between two samples [m]."""
    return p1_m - p0_m - 0.5 * (v0_m_s + v1_m_s) * dt_s


class ResetDetector:
    def __init__(self, jump_m: float, accel_max_m_s2: float = ACCEL_MAX_M_S2) -> None:
        self.jump_m = jump_m
        self.accel_max = accel_max_m_s2
        self._last: PositionSample | None = None
        self.count = 0

    def update(self, pos: PositionSample) -> ResetEvent | None:
        """The reset that ``pos`` shows, if any (samples arrive in time order)."""
        last, self._last = self._last, pos
        if last is None:
            return None
        dt = pos.t_boot_s - last.t_boot_s
        if dt <= 0:
            return None
        rn = unexplained_m(last.north_m, last.vn_m_s, pos.north_m, pos.vn_m_s, dt)
        re = unexplained_m(last.east_m, last.ve_m_s, pos.east_m, pos.ve_m_s, dt)
        rd = unexplained_m(last.down_m, last.vd_m_s, pos.down_m, pos.vd_m_s, dt)
        bound = self.jump_m + 0.5 * self.accel_max * dt * dt
        if math.sqrt(rn * rn + re * re + rd * rd) <= bound:
            return None
        self.count += 1
        return ResetEvent(pos.t_boot_s, rn, re, rd)
