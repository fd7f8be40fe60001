"""The service's sense of time: vehicle time [s] (the autopilot's ``time_boot_ms``) against the wall clock.

In real time (sped up or not), vehicle time runs ``time_scale`` times the wall clock, and a timeout of T vehicle
seconds is T / time_scale on the wall. In lockstep (``vehicle_clock``) the simulation advances as fast as the
service answers, so that ratio is not known — it changes with the load of the machine — and a wall-clock
timeout scaled by a guess would fire spuriously. There, deadlines are in vehicle time, telemetry is stale when
consecutive samples are further apart in vehicle time than the timeout, and the wall clock keeps only loose
bounds (``WALL_SLACK`` times the vehicle's timeout: lockstep runs faster than real time, but on a loaded machine
it can fall below) and ``SILENT_VEHICLE_S``, to catch a vehicle gone silent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

SILENT_VEHICLE_S = 2.0  # [wall s] vehicle clock: nothing at all from the vehicle this long is a stale link
WALL_SLACK = 10.0  # vehicle clock: a wall-clock bound is this many times the vehicle time it bounds
PLAUSIBLE_SCALE = 1000.0  # vehicle clock: a sample may be this many times the wall time ahead (an outage in lockstep)


@dataclass(frozen=True)
class Deadline:
    """``timeout_s`` of vehicle time from ``t0`` (when the clock is the vehicle's), or ``wall`` (monotonic)."""

    clock: FlightClock
    t0_s: float
    timeout_s: float
    wall: float

    def expired(self) -> bool:
        if time.monotonic() > self.wall:
            return True
        return self.clock.vehicle_clock and self.clock.now() - self.t0_s > self.timeout_s


class FlightClock:
    """``now()`` gives vehicle time [s]; ``time_scale`` is vehicle s per wall s, ignored with ``vehicle_clock``."""

    def __init__(self, time_scale: float, vehicle_clock: bool, now: Callable[[], float]) -> None:
        self.vehicle_clock = vehicle_clock
        self.time_scale = time_scale
        self.now = now

    @property
    def wall_scale(self) -> float:
        """Vehicle seconds per wall second for paces (retry intervals): real time under the vehicle's clock."""
        return 1.0 if self.vehicle_clock else self.time_scale

    @property
    def plausible_scale(self) -> float:
        """How far ahead of the wall time a sample may jump (``Vehicle``'s check against replayed stamps)."""
        return PLAUSIBLE_SCALE if self.vehicle_clock else self.time_scale

    def wall_s(self, vehicle_s: float) -> float:
        """A wall-clock bound [s] for ``vehicle_s`` of vehicle time."""
        return vehicle_s * WALL_SLACK if self.vehicle_clock else vehicle_s / self.time_scale

    def deadline(self, vehicle_s: float, margin_wall_s: float = 5.0) -> Deadline:
        return Deadline(self, self.now(), vehicle_s, time.monotonic() + self.wall_s(vehicle_s) + margin_wall_s)

    def silence_s(self, vehicle_s: float) -> float:
        """The wall time [s] without telemetry that makes it stale: the vehicle's timeout, or under the vehicle's
        clock (where staleness is measured between samples) the bound for a vehicle gone silent."""
        return max(vehicle_s, SILENT_VEHICLE_S) if self.vehicle_clock else vehicle_s / self.time_scale
