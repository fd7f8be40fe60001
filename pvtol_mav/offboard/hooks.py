"""What the flight tells an observer (telemetry): ticks, events, status. Implemented by the edges (MQTT);
every call must return at once — the flight calls them from the control path."""

from __future__ import annotations

from typing import Any, Protocol

from pvtol_mav.offboard.controller import Tick


class FlightObserver(Protocol):
    def tick(self, tick: Tick, phase: str) -> None: ...

    def event(self, kind: str, detail: str) -> None: ...

    def status(self, **fields: Any) -> None: ...
