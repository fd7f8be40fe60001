"""Faults, all reproducible from a seed: link loss, latency, jitter and outages; sensor dropouts; wind gusts;
scripted pilot actions. A fault file is TOML with the same keys as the dataclasses below."""

from __future__ import annotations

import math
import random
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sitl.geometry import Vec3


class FaultConfigError(ValueError):
    """A fault file or option is malformed; the message names the key."""


@dataclass(frozen=True)
class LinkFaults:
    """Per direction of the MAVLink link. ``outages`` are ``(start_s, duration_s)`` windows of total loss."""

    loss: float = 0.0  # probability a packet is dropped
    latency_s: float = 0.0
    jitter_s: float = 0.0  # uniform extra delay in [0, jitter_s]
    outages: tuple[tuple[float, float], ...] = ()
    # (start_s, latency_s): from start_s on the latency is latency_s instead (a link that degrades in flight)
    latency_steps: tuple[tuple[float, float], ...] = ()

    def latency_at(self, t_s: float) -> float:
        lat = self.latency_s
        for start, value in self.latency_steps:
            if t_s >= start:
                lat = value
        return lat

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise FaultConfigError(f"link loss must be in [0, 1], got {self.loss!r}")
        for name in ("latency_s", "jitter_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise FaultConfigError(f"link {name} must be >= 0, got {getattr(self, name)!r}")
        for w in self.outages:
            if len(w) != 2 or w[1] < 0:
                raise FaultConfigError(f"link outages are (start_s, duration_s) pairs, got {w!r}")
        for w in self.latency_steps:
            if len(w) != 2 or not (math.isfinite(w[1]) and w[1] >= 0.0):
                raise FaultConfigError(f"link latency_steps are (start_s, latency_s >= 0) pairs, got {w!r}")


@dataclass(frozen=True)
class WindModel:
    """Steady wind plus ``1 - cos`` gusts of random direction at random times (``gust_rate_hz`` on average)."""

    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_peak_m_s: float = 0.0
    gust_duration_s: float = 2.0
    gust_rate_hz: float = 0.0


@dataclass(frozen=True)
class Faults:
    uplink: LinkFaults = field(default_factory=LinkFaults)  # to the vehicle
    downlink: LinkFaults = field(default_factory=LinkFaults)  # from the vehicle
    sensor_dropouts: tuple[tuple[float, float], ...] = ()  # no position estimate in these windows
    wind: WindModel = field(default_factory=WindModel)
    pilot_mode_switch: tuple[tuple[float, str], ...] = ()  # (t_s, mode name): the pilot flips the mode switch


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = set(data) - known
    if unknown:
        raise FaultConfigError(f"unknown key(s) in {where}: {', '.join(sorted(unknown))}; allowed: {sorted(known)}")
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        if f.name not in data:
            continue
        v = data[f.name]
        if f.name in ("uplink", "downlink"):
            v = _build(LinkFaults, v, f"{where}.{f.name}")
        elif f.name == "wind":
            v = _build(WindModel, v, f"{where}.wind")
        elif isinstance(v, list):
            v = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        kwargs[f.name] = v
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise FaultConfigError(f"bad value in {where}: {exc}") from exc


def load_faults(path: str | Path) -> Faults:
    """Read a TOML fault file (sections ``[uplink]``, ``[downlink]``, ``[wind]``, top-level lists)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise FaultConfigError(f"cannot read fault file {path}: {exc}") from exc
    faults: Faults = _build(Faults, data, str(path))
    return faults


class LinkShaper:
    """Decides, per packet, whether it is delivered and when [sim s]. Each kind of message draws its loss and
    jitter from a stream of its own (seeded by ``seed`` and the kind), so that what one kind meets does not depend
    on how many of another kind went before: a peer's HEARTBEATs, sent on its wall clock, leave the setpoints'
    and the telemetry's faults as they were, and a lockstep flight repeats."""

    def __init__(self, faults: LinkFaults, seed: str) -> None:
        self.faults = faults
        self.seed = seed
        self._rngs: dict[str, random.Random] = {}
        self.dropped = 0

    def _rng(self, kind: str) -> random.Random:
        rng = self._rngs.get(kind)
        if rng is None:
            rng = self._rngs[kind] = random.Random(f"{self.seed}/{kind}")  # str seeds hash the same in every run
        return rng

    def release_time(self, now_s: float, kind: str) -> float | None:
        f = self.faults
        for start, dur in f.outages:
            if start <= now_s < start + dur:
                self.dropped += 1
                return None
        lat = f.latency_at(now_s) if f.latency_steps else f.latency_s
        if f.loss <= 0.0 and f.jitter_s <= 0.0:
            return now_s + lat
        rng = self._rng(kind)
        if f.loss > 0.0 and rng.random() < f.loss:
            self.dropped += 1
            return None
        return now_s + lat + (rng.random() * f.jitter_s if f.jitter_s > 0 else 0.0)


class Wind:
    """The wind at sim time ``t``; gust times are drawn once from the seed."""

    def __init__(self, model: WindModel, rng: random.Random, horizon_s: float = 3600.0) -> None:
        self.model = model
        self.gusts: list[tuple[float, Vec3]] = []
        if model.gust_rate_hz > 0 and model.gust_peak_m_s > 0:
            t = 0.0
            while t < horizon_s:
                t += rng.expovariate(model.gust_rate_hz)
                ang = rng.uniform(0, 2 * math.pi)
                self.gusts.append((t, (math.cos(ang), math.sin(ang), 0.0)))

    def at(self, t_s: float) -> Vec3:
        m = self.model
        wx, wy, wz = m.steady_ned_m_s
        dur = m.gust_duration_s
        for t0, d in self.gusts:
            if t0 > t_s:
                break
            if t_s < t0 + dur:
                g = 0.5 * m.gust_peak_m_s * (1 - math.cos(2 * math.pi * (t_s - t0) / dur))
                wx, wy, wz = wx + g * d[0], wy + g * d[1], wz + g * d[2]
        return (wx, wy, wz)
