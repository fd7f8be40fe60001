"""A token bucket: ``rate_hz`` tokens a second, at most ``burst`` saved up. Pure: the caller gives the time."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pvtol_mav.errors import PvtolError


class RateLimitError(PvtolError, ValueError):
    """A rate or burst out of range."""


@dataclass
class TokenBucket:
    rate_hz: float
    burst: int
    _tokens: float = field(init=False)
    _t_s: float | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        if not (isinstance(self.rate_hz, (int, float)) and math.isfinite(self.rate_hz) and 0.01 <= self.rate_hz
                <= 10_000):  # fmt: skip
            raise RateLimitError(f"a command rate must be in [0.01, 10000] per second, got {self.rate_hz!r}")
        if isinstance(self.burst, bool) or not isinstance(self.burst, int) or not 1 <= self.burst <= 100_000:
            raise RateLimitError(f"a command burst must be an integer in 1..100000, got {self.burst!r}")
        self._tokens = float(self.burst)

    def take(self, now_s: float) -> bool:
        """One token at time ``now_s`` [s, monotonic]: True if there was one."""
        if self._t_s is not None:
            self._tokens = min(float(self.burst), self._tokens + max(0.0, now_s - self._t_s) * self.rate_hz)
        self._t_s = now_s
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False
