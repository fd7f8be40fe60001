"""The flight's phase and what it tells its listeners: the log, a progress callback (a terminal), a sink (the CSV
log, through a queue) and an observer (MQTT). Every listener returns at once: they are called from the control
path."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from pvtol_mav.offboard.controller import Tick
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.hooks import FlightObserver
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.states import Phase

Progress = Callable[[str, PlaneState | None], None]
Sink = Callable[[Tick, str], None]


class FlightEvents:
    def __init__(self, report: Report, now_s: Callable[[], float], log: logging.Logger, *,
                 progress: Progress | None = None, sink: Sink | None = None,
                 observer: FlightObserver | None = None) -> None:  # fmt: skip
        """``now_s``: vehicle time [s]."""
        self.report = report
        self.now_s = now_s
        self.log = log
        self.progress = progress
        self.sink = sink
        self.observer = observer
        self.phase = Phase.CONNECT
        self.mission_t0: float | None = None  # vehicle time of mission time 0 (set at lift-off)

    def set_phase(self, name: Phase) -> None:
        if name == self.phase:
            return
        self.phase = name
        t = self.now_s()
        self.report.phases.append(name)
        self.report.phase_times_s[name] = t - self.mission_t0 if self.mission_t0 is not None else 0.0
        self.log.info("phase %s (t=%.2fs)", name, t)
        if self.progress:
            self.progress(name, None)
        if self.observer is not None:
            self.observer.event("phase", name)
            self.observer.status(phase=name)

    def event(self, kind: str, detail: str) -> None:
        """Something the operator should know (logged as a warning)."""
        self.log.warning("%s: %s", kind, detail)
        if self.observer is not None:
            self.observer.event(kind, detail)

    def status(self, **fields: Any) -> None:
        if self.observer is not None:
            self.observer.status(**fields)

    def tick(self, tick: Tick, phase: Phase) -> None:
        if self.sink is not None:
            self.sink(tick, phase)
        if self.observer is not None:
            self.observer.tick(tick, phase)

    def flying(self, phase: Phase, st: PlaneState) -> None:
        """Every so many ticks: where the vehicle is, for a progress display."""
        if self.progress is not None:
            self.progress(phase, st)
