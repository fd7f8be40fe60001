"""The flight report: what happened and how well, from the control ticks and the events."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class Failsafe:
    kind: str
    t_s: float  # vehicle time [s]
    detail: str = ""


@dataclass
class Report:
    ok: bool = False
    reason: str = ""
    autopilot: str = ""
    phases: list[str] = field(default_factory=list)
    phase_times_s: dict[str, float] = field(default_factory=dict)
    hover_rms_lateral_m: float = math.nan
    hover_rms_altitude_m: float = math.nan
    final_error_lateral_m: float = math.nan
    final_error_altitude_m: float = math.nan
    step_settling_time_s: float = math.nan
    max_roll_deg: float = math.nan
    max_tilt_setpoint_deg: float = math.nan
    setpoint_rate_hz: float = math.nan
    setpoint_jitter_p99_ms: float = math.nan  # wall clock: p99 of |interval - median interval|
    landed: bool = False
    disarmed: bool = False
    failsafes: list[Failsafe] = field(default_factory=list)
    rejected_samples: int = 0
    notes: list[str] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> str:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v

        return json.dumps(clean(asdict(self)), indent=2)


def rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan
