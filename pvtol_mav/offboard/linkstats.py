"""The link the flight flew with, measured: the round trip (TIMESYNC), the telemetry's loss and jitter.

The chapter's law is shown to hold a 71 ms sample; what delay and loss a flight actually had is what a user
needs to judge its figures and its gains by. The round trip: a TIMESYNC request (``tc1 = 0``, ``ts1`` the
service's clock [ns]) each second, answered by PX4 and ArduPilot (and the built-in SITL) with ``ts1`` echoed;
its age when the answer comes is the transport's round trip, both ways and both autopilot loops included, on this
machine's clock (a lockstep simulator's own latency is on its clock, not in it: it shows as the estimate's age,
not here). The
telemetry: the position samples' spacing on the vehicle's clock against its median (a sample missing in a
stream of 20 ms shows as a 40 ms gap: the loss is one minus the samples seen over those expected), and the
spacing of their arrival on this machine's clock less their spacing on the vehicle's (its p99 deviation from the
median: the jitter, what was lost between two samples apart).

The round trip is also measured on the vehicle's clock (the latest sample's time when the request went out and
when its answer came): what the laws feel in their own time, a lockstep simulator's latency included, within a
telemetry interval; and from the autopilot's answer to the setpoints (response.py: a sample to the attitude it
caused, the autopilot's own part included). The gain schedule (schedule.py) reads the longer of the two and the
loss over the last seconds (``recent``).
"""

from __future__ import annotations

import bisect
import math
import statistics
from dataclasses import dataclass, field

MAX_PENDING = 16  # unanswered requests kept (older ones are lost)
MAX_SAMPLES = 100_000  # position arrivals kept for the figures (a half-hour at 50 Hz)
RESPONSE_LOOKS = 5  # the response round trip the schedule reads: the median of the last looks ...
RESPONSE_EXTRA_MS = 100.0  # ... counted at most this far beyond TIMESYNC's (the autopilot's part: 30-45 ms)


def _quantile(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))]


@dataclass
class LinkStats:
    _pending: dict[int, tuple[float, float]] = field(default_factory=dict)  # ts1 [ns] -> sent at (wall, vehicle) [s]
    rtts_s: list[float] = field(default_factory=list)
    vehicle_rtts_s: list[float] = field(default_factory=list)  # on the vehicle's clock
    requests: int = 0
    _t_boot: list[float] = field(default_factory=list)  # the position samples' vehicle times [s]
    _wall: list[float] = field(default_factory=list)  # ... and their arrival times on this machine [s]
    # the round trip the laws fly with, from the attitude's answer to the setpoints (response.py) [s]
    response_rtts_s: list[float] = field(default_factory=list)
    response_looks: int = 0
    _cached: tuple[float, float] = (-math.inf, 0.0)  # round_trip_s's (next look-up [vehicle s], round trip [s])

    def request(self, wall_s: float, vehicle_s: float = math.nan) -> int:
        """A TIMESYNC request sent at ``wall_s`` (``vehicle_s`` on the vehicle's clock): its ``ts1`` [ns]."""
        ts1 = int(wall_s * 1e9)
        self._pending[ts1] = (wall_s, vehicle_s)
        if len(self._pending) > MAX_PENDING:
            self._pending.pop(next(iter(self._pending)))
        self.requests += 1
        return ts1

    def reply(self, ts1: int, wall_s: float, vehicle_s: float = math.nan) -> float | None:
        """A TIMESYNC answer (``tc1`` != 0) echoing ``ts1``, at ``wall_s`` (``vehicle_s``): its round trip [s]
        on the wall clock, if it was ours."""
        got = self._pending.pop(int(ts1), None)
        if got is None or wall_s < got[0]:
            return None
        sent, sent_vehicle = got
        self.rtts_s.append(wall_s - sent)
        if vehicle_s >= sent_vehicle and len(self.vehicle_rtts_s) < MAX_SAMPLES:
            self.vehicle_rtts_s.append(vehicle_s - sent_vehicle)
        return wall_s - sent

    def responded(self, rtt_s: float | None) -> None:
        """A look at the attitude's answer to the setpoints (response.py): the round trip it found, or None."""
        self.response_looks += 1
        if rtt_s is not None and len(self.response_rtts_s) < MAX_SAMPLES:
            self.response_rtts_s.append(rtt_s)

    def recent(self, t_s: float, rtts: int = 5, window_s: float = 5.0) -> tuple[float, float, float] | None:
        """The round trip on the vehicle's clock [ms] (median of the last ``rtts``; the attitude's answer's, the
        median of its last RESPONSE_LOOKS looks, where that is longer — it has the autopilot's part too — by at most
        RESPONSE_EXTRA_MS), the telemetry's loss over the last ``window_s`` of vehicle time before ``t_s`` and its
        interval [ms]; None before enough answers."""
        if len(self.vehicle_rtts_s) < min(rtts, 3):
            return None
        rtt = 1e3 * statistics.median(self.vehicle_rtts_s[-rtts:])
        if self.response_rtts_s:  # a second opinion, at most RESPONSE_EXTRA_MS beyond TIMESYNC's: a gusty or lossy
            # flight's look can find a lag of the gust's (in a 40-flight campaign 4 of them switched sets on it)
            extra = 1e3 * statistics.median(self.response_rtts_s[-RESPONSE_LOOKS:]) - rtt
            rtt += min(max(extra, 0.0), RESPONSE_EXTRA_MS)
        ts = self._t_boot
        i = bisect.bisect_left(ts, t_s - window_s)
        tail = ts[max(i, len(ts) - 1000):]
        if len(tail) < 10:
            return rtt, 0.0, math.nan
        step = statistics.median(b - a for a, b in zip(tail[-20:], tail[-19:], strict=False))
        expected = (tail[-1] - tail[0]) / step + 1.0 if step > 0 else float(len(tail))
        return rtt, max(0.0, 1.0 - len(tail) / expected), 1e3 * step

    def round_trip_s(self, t_s: float) -> float:
        """``recent``'s round trip [s], looked up again twice a second of vehicle time (0 before a measure)."""
        if t_s >= self._cached[0]:
            got = self.recent(t_s)
            self._cached = (t_s + 0.5, 0.0 if got is None else got[0] / 1e3)
        return self._cached[1]

    def position(self, t_boot_s: float, wall_s: float) -> None:
        """A position sample the flight used (in order on the vehicle's clock)."""
        if len(self._t_boot) < MAX_SAMPLES and (not self._t_boot or t_boot_s > self._t_boot[-1]):
            self._t_boot.append(t_boot_s)
            self._wall.append(wall_s)

    def summary(self) -> dict[str, float]:
        """The figures for the report: round trip [ms] (median, p95, max, answers), telemetry interval [ms],
        loss [share], arrival jitter p99 [ms]."""
        out: dict[str, float] = {"timesync_requests": float(self.requests), "timesync_answers": float(len(self.rtts_s))}
        if self.rtts_s:
            out["rtt_ms_median"] = 1e3 * statistics.median(self.rtts_s)
            out["rtt_ms_p95"] = 1e3 * _quantile(self.rtts_s, 0.95)
            out["rtt_ms_max"] = 1e3 * max(self.rtts_s)
        if self.vehicle_rtts_s:
            out["rtt_vehicle_ms_median"] = 1e3 * statistics.median(self.vehicle_rtts_s)
            out["rtt_vehicle_ms_max"] = 1e3 * max(self.vehicle_rtts_s)
        if self.response_looks:
            out["response_looks"] = float(self.response_looks)
            out["response_found"] = float(len(self.response_rtts_s))
        if self.response_rtts_s:
            out["response_rtt_ms_median"] = 1e3 * statistics.median(self.response_rtts_s)
            out["response_rtt_ms_max"] = 1e3 * max(self.response_rtts_s)
        gaps = [b - a for a, b in zip(self._t_boot, self._t_boot[1:], strict=False)]
        if len(gaps) >= 10:
            step = statistics.median(gaps)
            span = self._t_boot[-1] - self._t_boot[0]
            expected = span / step + 1.0 if step > 0 else float(len(self._t_boot))
            out["telemetry_interval_ms"] = 1e3 * step
            out["telemetry_loss"] = max(0.0, 1.0 - len(self._t_boot) / expected)
            # arrival spacing against sending spacing: the transport's jitter, whatever was lost between
            late = [(w1 - w0) - g for w0, w1, g in zip(self._wall, self._wall[1:], gaps, strict=False)]
            med = statistics.median(late)
            out["telemetry_jitter_p99_ms"] = 1e3 * _quantile([abs(x - med) for x in late], 0.99)
        return out
