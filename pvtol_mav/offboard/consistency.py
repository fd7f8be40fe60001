"""Do the autopilot's velocities agree with its positions? The check behind ``control.estimator = "auto"``.

The law's derivative terms come from the autopilot's velocity estimate by default. Where that velocity and the
rate of the position estimate disagree, the law balances a position error against a velocity that is not the
position's: on PX4 v1.15 SIH with its stock parameters the lateral velocity read +0.3-0.5 m/s for seconds while
the position fell 0.3 m/s, and a 2 m step stopped 0.8 m short with the vehicle holding 2 deg of roll. There the
derivatives must come from the positions the law closes its loop on.

The drift between them over the last ``window_s``: the sum of ``dp - (v_prev + v) / 2 * dt`` per axis (the
residual an estimator reset is found from, ``resets.py``, summed instead of tested sample by sample). A
consistent estimate keeps it at the millimetres of its noise; a drift beyond ``limit_m`` in either axis says
the velocities are not the positions' rate.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pvtol_mav.offboard.resets import unexplained_m

if TYPE_CHECKING:
    from pvtol_mav.link.samples import PositionSample
    from pvtol_mav.offboard.frames import PlaneState

WINDOW_S = 2.0
LIMIT_M = 0.2  # 0.1 m/s of disagreement held over the window


@dataclass
class VelocityConsistency:
    """Feed it the plane's lateral and vertical position [m] and velocity [m/s] each control tick (airborne)."""

    window_s: float = WINDOW_S
    limit_m: float = LIMIT_M
    worst_m: float = 0.0  # the largest drift over a window seen so far [m]
    axis: str = ""  # where it first went beyond ``limit_m`` (``"lateral"`` or ``"vertical"``), once it has
    _last: tuple[float, float, float, float, float] | None = None
    _steps: deque[tuple[float, float, float]] = field(default_factory=deque)
    _sum: list[float] = field(default_factory=lambda: [0.0, 0.0])

    @property
    def consistent(self) -> bool:
        return not self.axis

    def update(self, t_s: float, lat_m: float, v_lat_m_s: float, up_m: float, v_up_m_s: float) -> bool:
        """Add a sample (in time order); False from the first window whose drift is beyond ``limit_m``."""
        now = (t_s, lat_m, v_lat_m_s, up_m, v_up_m_s)
        if not all(math.isfinite(v) for v in now):
            return self.consistent
        last, self._last = self._last, now
        if last is None or t_s <= last[0]:
            return self.consistent
        dt = t_s - last[0]
        r_lat = unexplained_m(last[1], last[2], lat_m, v_lat_m_s, dt)
        r_up = unexplained_m(last[3], last[4], up_m, v_up_m_s, dt)
        self._steps.append((t_s, r_lat, r_up))
        self._sum[0] += r_lat
        self._sum[1] += r_up
        while self._steps and self._steps[0][0] <= t_s - self.window_s:
            _, a, b = self._steps.popleft()
            self._sum[0] -= a
            self._sum[1] -= b
        drift_lat, drift_up = abs(self._sum[0]), abs(self._sum[1])
        self.worst_m = max(self.worst_m, drift_lat, drift_up)
        if not self.axis and max(drift_lat, drift_up) > self.limit_m:
            self.axis = "lateral" if drift_lat >= drift_up else "vertical"
        return self.consistent

    def watch(self, st: PlaneState, raw: PositionSample | None, pos: PositionSample | None) -> bool:
        """``update`` with a control tick's plane state; ``raw``/``pos``: the autopilot's position estimate and the
        one the laws fly (vehicle.py: the range's height), whose difference is taken out of the height — the
        range tracker's steps are no velocity of the autopilot's, its own estimate is judged."""
        up, v_up = st.up_m, st.v_up_m_s
        if raw is not None and pos is not None and raw is not pos:
            up -= raw.down_m - pos.down_m
            v_up -= raw.vd_m_s - pos.vd_m_s
        return self.update(st.t_s, st.lat_m, st.v_lat_m_s, up, v_up)

    def verdict(self, t_s: float) -> str:
        """What the switch to the positions' rates says, once ``update`` has said False."""
        return (f"the autopilot's {self.axis} velocity drifted {self.worst_m:.2f} m from its positions' rate within "
                f"{self.window_s:g} s at t={t_s:.2f}s: derivatives from the positions (filtered) from now on")

    def restart(self) -> None:
        """After an estimator reset or a gap: the next sample starts a new window (the verdict stays)."""
        self._last = None
        self._steps.clear()
        self._sum = [0.0, 0.0]
