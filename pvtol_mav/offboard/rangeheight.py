"""The height held on the vehicle's downward rangefinder (DISTANCE_SENSOR) near the ground.

A GPS-grade height estimate wanders by tens of centimetres over seconds (PX4 SIH's EKF2 with its range aid off:
0.17-0.22 m std, correlated over ~3 s; with PX4's conditional range aid on, it sinks against the truth at
0.02-0.10 m/s: docs/fidelity.md), which a hover at the chapter's 20 cm flies into the ground. A downward rangefinder
measures the height above the ground to a centimetre. The estimate's own error is what is tracked: the ground's
height in the estimate's frame, ``g = z_est + d cos(roll) cos(pitch)`` (NED, d the slant range), is constant over
flat ground with a perfect estimate, so its change is the estimate's error. A constant-velocity tracker follows
``g`` (its rate too, the estimate's velocity error), and the position handed on is the estimate less what ``g`` has
moved since the first valid range: continuous when the range comes or goes (then ``g`` is held), and an estimator
reset's height step taken out with it. Over uneven ground the height follows the ground, as PX4's own range height
does (``EKF2_HGT_REF`` 2); ``control.range_height = "off"`` leaves the estimate as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20.common import MAV_SENSOR_ROTATION_PITCH_270

from pvtol_mav.link.samples import AttitudeSample, PositionSample

# the tracker: natural frequency [rad/s] and damping; a 1 Hz bandwidth follows the estimate's wander (its rate
# ~0.13 m/s, smooth over ~1.5 s: a lag under 2 mm) and smooths the range's 1 cm steps (PX4 sends whole cm)
TRACK_W_RAD_S = 2.0 * math.pi * 1.0
TRACK_ZETA = 0.8
INNOVATION_MAX_M = 0.10  # per range sample: a spurious echo moves the height by at most a step this size
STALE_S = 0.3  # [vehicle s] the range away this long: the correction is held (and a sample this far off the
# estimate's is not used)
GAIN_DT_MAX_S = 0.1  # [s] the sample interval the tracker's gains take at most (stable to 2 zeta w dt = 1)
QUALITY_INVALID = 1  # DISTANCE_SENSOR.signal_quality: 0 unknown, 1 invalid, 2..100 (PX4's mapping)


@dataclass(frozen=True, slots=True)
class RangeSample:
    """DISTANCE_SENSOR: ``t_boot_s`` [s]; distance, its bounds [m]; orientation (MAV_SENSOR_ORIENTATION);
    signal quality (0 unknown, 1 invalid, up to 100)."""

    t_boot_s: float
    distance_m: float
    min_m: float
    max_m: float
    orientation: int
    quality: int

    @property
    def usable(self) -> bool:
        """Downward, within its own bounds, not marked invalid."""
        return (self.orientation == MAV_SENSOR_ROTATION_PITCH_270 and self.quality != QUALITY_INVALID
                and math.isfinite(self.distance_m) and self.min_m <= self.distance_m <= self.max_m)  # fmt: skip


class RangeHeight:
    """``max_m``: above this height [m] the range is not used (0: never); the tracker's state is ``g`` [m, NED
    down] and its rate [m/s]."""

    def __init__(self, max_m: float) -> None:
        self.max_m = max_m
        self.g: float | None = None  # the ground's height in the estimate's frame, tracked
        self.g_rate = 0.0
        self.g0 = 0.0  # g at the first valid range: the datum the estimate is corrected against
        self._t_s = 0.0  # vehicle time [s] of the tracker's state
        self._interval_s = 0.02  # [s] the range's sample interval, as last seen
        self.last_valid_s = -math.inf
        self.used = 0  # range samples taken in (those counted: on_range's ``count``)
        self.refused = 0  # not usable (out of bounds, wrong way, invalid, too high)

    @property
    def engaged(self) -> bool:
        """A range has come: the position handed on is corrected (held while the range is away)."""
        return self.g is not None

    def on_range(self, r: RangeSample, pos: PositionSample | None, att: AttitudeSample | None,
                 count: bool = True) -> bool:  # fmt: skip
        """Take in a range sample against the estimate's latest position and attitude (the raw ones); whether it
        was used. ``count``: in ``used``/``refused`` (the flight counts those of its armed time: how many come on
        the ground before and after is the wall clock's, not the flight's)."""
        used = self._take(r, pos, att)
        if count and used is not None:
            if used:
                self.used += 1
            else:
                self.refused += 1
        return bool(used)

    def _take(self, r: RangeSample, pos: PositionSample | None, att: AttitudeSample | None) -> bool | None:
        """``on_range``'s: whether it was used (None: no estimate yet, nothing refused)."""
        if pos is None or att is None:
            return None
        if not r.usable:
            return False
        h = r.distance_m * math.cos(att.roll_rad) * math.cos(att.pitch_rad)
        if not 0.0 <= h <= self.max_m:
            return False
        dt_pos = r.t_boot_s - pos.t_boot_s
        if abs(dt_pos) > STALE_S:
            return False
        g_meas = pos.down_m + pos.vd_m_s * dt_pos + h  # the estimate's down at the range's instant, plus the height
        if self.g is None:
            self.g, self.g0, self.g_rate, self._t_s = g_meas, g_meas, 0.0, r.t_boot_s
            self.last_valid_s = r.t_boot_s
            return True
        self._freeze_if_stale(r.t_boot_s)
        dt = max(r.t_boot_s - self._t_s, 0.0)
        self._t_s = max(self._t_s, r.t_boot_s)
        self.last_valid_s = r.t_boot_s
        self.g += self.g_rate * dt
        e = max(-INNOVATION_MAX_M, min(INNOVATION_MAX_M, g_meas - self.g))
        if dt <= GAIN_DT_MAX_S:
            self._interval_s = dt
        k = min(dt, self._interval_s)  # after a gap, one sample's correction, not the gap's
        self.g += 2.0 * TRACK_ZETA * TRACK_W_RAD_S * k * e
        self.g_rate += TRACK_W_RAD_S**2 * k * e
        return True

    def _freeze_if_stale(self, t_s: float) -> None:
        """The range away for longer than STALE_S: the tracker carried on its rate until then, and holds since."""
        end = self.last_valid_s + STALE_S
        if t_s > end and self.g is not None and self.g_rate != 0.0:
            self.g += self.g_rate * max(0.0, end - self._t_s)
            self._t_s = max(self._t_s, end)
            self.g_rate = 0.0

    def on_reset(self, dd_m: float) -> None:
        """The estimate's down stepped by ``dd_m`` (an estimator reset): the ground in its frame with it."""
        if self.g is not None:
            self.g += dd_m

    def correct(self, pos: PositionSample) -> PositionSample:
        """``pos`` with its height on the ground the range sees (unchanged before any range came)."""
        if self.g is None:
            return pos
        self._freeze_if_stale(pos.t_boot_s)
        dz = self.g - self.g0 + self.g_rate * max(0.0, pos.t_boot_s - self._t_s)
        return PositionSample(pos.t_boot_s, pos.north_m, pos.east_m, pos.down_m - dz, pos.vn_m_s, pos.ve_m_s,
                              pos.vd_m_s - self.g_rate)  # fmt: skip
