"""A gain schedule: a few gain sets, each for a band of the link's effective round trip.

A set is the laws' gains (2.8)-(2.10), (2.63) and the length scale ``L0`` [m] that puts them in physical units
(``T0 = sqrt(L0 / g)`` sets the loops' bandwidth, and with it how much delay they hold). The band of a set is
``[lo, hi)`` of the effective round trip [ms]: the round trip measured (TIMESYNC, on the vehicle's clock) plus
the mean extra age of a sample that the telemetry's loss adds (``interval * loss / (1 - loss)``). Each set says
whether the chapter's constraints (2.53)-(2.57) and phibar < 1/7 hold for it (``certified``) or it is tuned beyond
them, and the round trip it was verified at on the built-in SITL (``verified_rtt_ms``).

Pure data: the file is read and the flight's switching done in ``offboard/schedule.py``, the building and the
verification in ``batch/tuning/schedule.py``. The shipped schedule (``DEFAULT_SCHEDULE``) keeps the service's
default set below its first edge, so that a good link flies exactly what it flew without a schedule.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import asdict, dataclass
from typing import Any

from pvtol_mav.control.gains import Gains
from pvtol_mav.errors import ParameterError

__all__ = ["DEFAULT_SCHEDULE", "GainSchedule", "GainSet", "effective_rtt_ms"]


def effective_rtt_ms(rtt_ms: float, loss: float = 0.0, interval_ms: float = 20.0) -> float:
    """The round trip [ms] plus the mean extra age of a sample lost ``loss`` of the time (every ``interval_ms``)."""
    loss = min(max(loss if math.isfinite(loss) else 0.0, 0.0), 0.9)
    return rtt_ms + interval_ms * loss / (1.0 - loss)


@dataclass(frozen=True)
class GainSet:
    """One band's gains: ``name``, the band's lower edge [ms of effective round trip] (the set flies from there
    up to the next set's edge), the gains and ``L0`` [m], and how it was shown to hold."""

    name: str
    from_rtt_ms: float
    gains: Gains
    length_m: float
    verified_rtt_ms: float = math.nan  # the round trip it was flown at on the built-in SITL (tune --schedule)
    note: str = ""

    def violations(self, delta: float = 1e-3) -> list[str]:
        """The chapter's constraints that fail for ``delta``; empty: certified."""
        return self.gains.violations(delta)

    def certified(self, delta: float = 1e-3) -> bool:
        return not self.violations(delta)

    def describe(self) -> str:
        g = self.gains
        return (f"{self.name} (L0 {self.length_m:g} m, a {g.a:g}, b {g.b:g}, c {g.c:g}, d {g.d:g}, "
                f"a1 {g.a1:g}, a2 {g.a2:g})")  # fmt: skip


@dataclass(frozen=True)
class GainSchedule:
    """Gain sets by increasing ``from_rtt_ms``, the first from 0."""

    sets: tuple[GainSet, ...]

    def __post_init__(self) -> None:
        if not self.sets or self.sets[0].from_rtt_ms != 0.0:
            raise ParameterError("a gain schedule needs a first set from 0 ms")
        edges = [s.from_rtt_ms for s in self.sets]
        if any(b <= a for a, b in itertools.pairwise(edges)):
            raise ParameterError(f"the schedule's band edges must increase, got {edges}")
        for s in self.sets:
            if not 0.05 <= s.length_m <= 100.0:
                raise ParameterError(f"set {s.name}: length_m must be in [0.05, 100], got {s.length_m}")

    def band(self, rtt_ms: float) -> int:
        """The index of the set whose band holds ``rtt_ms``."""
        k = 0
        for i, s in enumerate(self.sets):
            if rtt_ms >= s.from_rtt_ms:
                k = i
        return k

    def upper_ms(self, k: int) -> float:
        return self.sets[k + 1].from_rtt_ms if k + 1 < len(self.sets) else math.inf

    def to_toml(self) -> str:
        lines = ["# a gain schedule (pvtol-mav tune --schedule): control.gain_schedule_file", ""]
        for s in self.sets:
            lines += ["[[set]]", f'name = "{s.name}"', f"from_rtt_ms = {s.from_rtt_ms:g}", f"length_m = {s.length_m:g}"]
            lines += [f"{k} = {v:.6g}" for k, v in asdict(s.gains).items()]
            if math.isfinite(s.verified_rtt_ms):
                lines.append(f"verified_rtt_ms = {s.verified_rtt_ms:g}")
            if s.note:
                lines.append(f'note = "{s.note}"')
            lines.append("")
        return "\n".join(lines)

    @classmethod
    def from_toml(cls, text: str) -> GainSchedule:
        data = tomllib.loads(text)
        sets = []
        for i, raw in enumerate(data.get("set", [])):
            d: dict[str, Any] = dict(raw)
            try:
                g = Gains(**{k: float(d.pop(k)) for k in ("a", "b", "c", "d", "p", "a1", "a2") if k in d})
                sets.append(GainSet(str(d.pop("name", f"set{i}")), float(d.pop("from_rtt_ms")), g,
                                    float(d.pop("length_m")), float(d.pop("verified_rtt_ms", math.nan)),
                                    str(d.pop("note", ""))))  # fmt: skip
            except (KeyError, TypeError, ValueError) as exc:
                raise ParameterError(f"gain schedule set {i}: {exc}") from exc
            if d:
                raise ParameterError(f"gain schedule set {i}: unknown keys {', '.join(sorted(d))}")
        return cls(tuple(sets))


_BASE = Gains(a=2.0, b=1.0, c=0.5, d=0.25, p=1.0, a1=2.0, a2=1.0)  # the service's default set (spec.ControlSpec)

#: The shipped schedule: the default set (L0 = 1 m) while it holds, then the same normalised gains at L0 = 2 m
#: (the loops' bandwidth 1/T0 lower by sqrt(2)). Flown on the built-in SITL (python -m benchmarks.gain_schedule
#: --verify; docs/guide/schedule.md): L0 = 1 m holds a 300 ms round trip and limit-cycles in altitude at 400 ms
#: (70 cm RMS), where L0 = 2 m holds (1.4 cm), and still at 700 ms (19 cm); a slower altitude loop at L0 = 1 m
#: (a1, a2 lower) held worse there than L0 = 2 m, and L0 = 2.5 or 3 m left the 1.5 m step short at 700 ms.
DEFAULT_SCHEDULE = GainSchedule((
    GainSet("link-good", 0.0, _BASE, 1.0, 300.0, "the service's default set"),
    GainSet("link-poor", 300.0, _BASE, 2.0, 700.0, "the default gains at L0 = 2 m"),
))  # fmt: skip
