"""The autopilot's lateral velocity less its slow disagreement with its positions' rate.

The law's derivative terms come from the autopilot's velocity estimate (``control.estimator = "auto"`` until the
velocities drift from the positions by more than ``consistency.py`` allows). ArduCopter's EKF3 on its SITL with
stock parameters reads a lateral velocity of +1.6 to +3 cm/s for seconds of a hover whose position moves at
0.2-0.3 cm/s (GUID_OPTIONS 0 and 8 alike): far below that check's 0.1 m/s, and yet the law takes it for a drift
and holds ``4 v_b T0`` [m] off the reference to balance it (2 cm at 1.7 cm/s), which the roll trim can only follow
with its 4 s time constant while the bias changes: the hover's steady lateral offset.

This observer takes the slow part of the disagreement out: with the position ``p``, the autopilot's velocity
``v`` and ``e = p - p_hat``, ``p_hat' = v - b + 2 e / tau`` and ``b' = -e / tau^2`` (critically damped, time
constant ``tau``). A constant bias ``b0`` in ``v`` is found with ``tau``; above ``1 / tau`` the autopilot's
velocity passes as it is (its low lag and noise kept). The bias is learnt only while the vehicle is slow
(``|v| < SLOW_M_S``): the lag between the velocity and the position during a step's transient is no bias. It is
clamped to ``MAX_M_S``: beyond the consistency check's level the derivatives come from the positions anyway.
"""

from __future__ import annotations

import math

SLOW_M_S = 0.15  # the bias is learnt while the lateral speed is under this [m/s]
MAX_M_S = 0.1  # |b| at most [m/s]
REANCHOR_M = 0.3  # a position this far from the observer's: a jump (an estimator reset), not a drift


class VelocityBias:
    """Feed it the lateral position [m] and the autopilot's lateral velocity [m/s] each law tick; ``bias_m_s`` is
    what to take from that velocity. ``time_s`` 0: off (the bias stays 0)."""

    def __init__(self, time_s: float) -> None:
        self.time_s = time_s
        self.bias_m_s = 0.0
        self._p_hat: float | None = None

    def reanchor(self) -> None:
        """After an estimator reset or a gap: the next sample re-anchors the position (the bias is kept)."""
        self._p_hat = None

    def update(self, p_m: float, v_m_s: float, dt_s: float) -> float:
        """Add a sample ``dt_s`` [s] after the last; returns the bias [m/s]."""
        if self.time_s <= 0 or not (math.isfinite(p_m) and math.isfinite(v_m_s)):
            return self.bias_m_s
        if self._p_hat is None or not (dt_s > 0) or abs(p_m - self._p_hat) > REANCHOR_M:
            self._p_hat = p_m
            return self.bias_m_s
        dt = min(dt_s, 0.5 * self.time_s)  # one late sample does not overshoot the observer
        w = 1.0 / self.time_s
        e = p_m - self._p_hat
        if abs(v_m_s) < SLOW_M_S:
            self.bias_m_s = min(MAX_M_S, max(-MAX_M_S, self.bias_m_s - w * w * e * dt))
        self._p_hat += (v_m_s - self.bias_m_s + 2.0 * w * e) * dt
        return self.bias_m_s
