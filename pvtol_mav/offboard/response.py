"""The round trip the laws fly with, measured in flight from the autopilot's answer to the setpoints.

TIMESYNC times the transport, both ways; what the laws feel is longer by the autopilot's own part: its
processing, its estimator's attitude lag, a queue in front of the setpoints that TIMESYNC's small frames pass.
Each roll setpoint is stamped with the vehicle time of the sample it answers, each attitude with its own; the
setpoints drive the inner loop's model (``InnerLoopModel``: the attitude gain and the rate loop's bandwidth, the
closed loop a second order) without any delay, and the delay is where the attitude's increments correlate best
with the model's: from a sample to the attitude it caused, the transport both ways, the service's tick and the
autopilot's part. It is looked for every ``EVERY_S`` over the last ``WINDOW_S`` while the law flies, and kept only
when the correlation is clear (``MIN_CORR``) and the roll moved (``MIN_MOVE_RAD``): a vehicle held still, or rolled
by a gust, says nothing.
"""

from __future__ import annotations

import collections
import math
from typing import TYPE_CHECKING

import numpy as np

from pvtol_mav.offboard.setpoint import InnerLoopModel

if TYPE_CHECKING:
    from pvtol_mav.offboard.linkstats import LinkStats

WINDOW_S = 8.0  # [vehicle s] the setpoints and attitudes a look uses
EVERY_S = 2.0  # [vehicle s] between two looks
LAG_MAX_S = 0.8  # the longest round trip looked for [s]
LAG_STEP_S = 0.01  # the coarse search's step [s], then LAG_FINE_S about its best
LAG_FINE_S = 0.001
INCREMENT_S = 0.04  # [s] the increments correlated span this at least
MAX_POINTS = 400  # attitude samples a look correlates at most (the window thinned beyond)
SUBSTEP_S = 0.002  # the model's integration step [s]
MIN_CORR = 0.3  # the best lag's correlation of increments, at least
MIN_MOVE_RAD = math.radians(0.3)  # the roll's std over the window, at least
MIN_SAMPLES = 40  # attitude samples in the window, at least


class ResponseDelay:
    def __init__(self, inner: InnerLoopModel) -> None:
        self.inner = inner
        self._model: collections.deque[tuple[float, float]] = collections.deque()  # (t [s], the model's roll)
        self._att: collections.deque[tuple[float, float]] = collections.deque()  # (t [s], roll [rad])
        self._state = (0.0, 0.0)  # the model's roll [rad] and roll rate [rad/s]
        self._sp: tuple[float, float] | None = None  # the setpoint held since (t [s], roll [rad])
        self._next_s = -math.inf
        self.delays_s: list[float] = []  # what each look found
        self.looks = 0

    def setpoint(self, t_s: float, roll_rad: float) -> None:
        """A roll setpoint sent in answer to the sample of vehicle time ``t_s``."""
        if self._sp is None:
            self._state = (roll_rad, 0.0)
            self._model.append((t_s, roll_rad))
        else:
            self._advance(t_s)
        self._sp = (t_s, roll_rad)

    def sent(self, t_s: float, roll_rad: float, linkstats: LinkStats) -> None:
        """``setpoint``, then the look when one is due, its finding handed to ``linkstats`` (called after the
        setpoint went out: a look costs ~1 ms every EVERY_S)."""
        self.setpoint(t_s, roll_rad)
        if self.due(t_s):
            linkstats.responded(self.look(t_s))

    def _advance(self, t_s: float) -> None:
        """The model from the last setpoint to ``t_s``, that setpoint held (semi-implicit Euler, SUBSTEP_S)."""
        assert self._sp is not None
        t0, u = self._sp
        span = t_s - t0
        if span <= 0.0:
            return
        n = min(math.ceil(span / SUBSTEP_S), 500)
        h = span / n
        kp, kr = self.inner.att_p, self.inner.rate_bandwidth
        y, v = self._state
        model = self._model
        for i in range(1, n + 1):
            v += h * kr * (kp * (u - y) - v)  # the rate loop following the attitude loop's rate demand
            y += h * v
            model.append((t0 + i * h, y))
        self._state = (y, v)
        while model and model[0][0] < t_s - WINDOW_S - LAG_MAX_S:
            model.popleft()

    def attitude(self, t_s: float, roll_rad: float) -> None:
        """An attitude sample at vehicle time ``t_s``."""
        att = self._att
        if att and t_s <= att[-1][0]:
            return
        att.append((t_s, roll_rad))
        while att and att[0][0] < t_s - WINDOW_S:
            att.popleft()

    def due(self, t_s: float) -> bool:
        """A look is due (every ``EVERY_S``)."""
        return t_s >= self._next_s

    def look(self, t_s: float) -> float | None:
        """The round trip [s] over the last window, when it is clear (else None); the next look EVERY_S on."""
        self._next_s = t_s + EVERY_S
        found = self.estimate()
        if found is not None:
            self.delays_s.append(found)
        return found

    def estimate(self) -> float | None:
        """The delay [s] whose model answer correlates best with the attitude's increments, refined between lags;
        None when the window is short, the roll still, or the correlation unclear."""
        self.looks += 1
        if len(self._att) < MIN_SAMPLES or len(self._model) < 2:
            return None
        att = np.asarray(self._att)
        model = np.asarray(self._model)
        t, y = att[:, 0], att[:, 1]
        keep = t - LAG_MAX_S >= model[0, 0]
        t, y = t[keep], y[keep]
        if len(t) < MIN_SAMPLES or float(np.std(y)) < MIN_MOVE_RAD:
            return None
        spacing = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        step = max(math.ceil(len(t) / MAX_POINTS), math.ceil(INCREMENT_S / spacing) if spacing > 0 else 1)
        if step > 1:  # increments over INCREMENT_S at least: the loop's answer, not the estimate's noise
            t, y = t[::step], y[::step]
        if len(t) < MIN_SAMPLES // 4:
            return None
        dy = np.diff(y)
        dy = dy - dy.mean()
        coarse = np.arange(0.0, LAG_MAX_S + 1e-9, LAG_STEP_S)
        corr = _correlations(coarse, t, dy, model)
        k = int(np.argmax(corr))
        fine = np.arange(max(0.0, coarse[k] - LAG_STEP_S), min(LAG_MAX_S, coarse[k] + LAG_STEP_S) + 1e-9, LAG_FINE_S)
        corr = _correlations(fine, t, dy, model)
        k = int(np.argmax(corr))
        if corr[k] < MIN_CORR:
            return None
        lag = float(fine[k])
        if 0 < k < len(fine) - 1:  # the parabola through the peak and its neighbours
            a, b, c = corr[k - 1], corr[k], corr[k + 1]
            curve = a - 2.0 * b + c
            if curve < 0:
                lag += LAG_FINE_S * 0.5 * float(a - c) / float(curve)
        return lag

    def median_s(self, last: int = 3) -> float | None:
        """The median of the last ``last`` looks' round trips [s] (None before one)."""
        got = self.delays_s[-last:]
        return float(np.median(got)) if got else None


def _correlations(lags: np.ndarray, t: np.ndarray, dy: np.ndarray, model: np.ndarray) -> np.ndarray:
    """For each lag: the correlation of the attitude's increments ``dy`` (at ``t``) with the model's, ``lag``
    earlier."""
    m = np.interp((t[None, :] - lags[:, None]).ravel(), model[:, 0], model[:, 1]).reshape(len(lags), len(t))
    dm = np.diff(m, axis=1)
    dm -= dm.mean(axis=1, keepdims=True)
    den = np.sqrt(np.sum(dm * dm, axis=1) * float(np.sum(dy * dy)))
    out: np.ndarray = np.sum(dm * dy[None, :], axis=1) / np.where(den > 0, den, np.inf)
    return out
