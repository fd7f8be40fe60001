"""Timing helpers shared by the benchmarks: medians of repeated runs, a machine line, a Markdown table."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence


def per_call_seconds(fn: Callable[[], object], *, repeats: int = 7, min_time_s: float = 0.2) -> list[float]:
    """Seconds per call of ``fn``, one value per repeat (each repeat loops long enough to last ``min_time_s``)."""
    loops = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        if time.perf_counter() - t0 >= min_time_s / 4 or loops >= 1 << 24:
            break
        loops *= 4
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        out.append((time.perf_counter() - t0) / loops)
    return out


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values))


def machine() -> str:
    return f"{platform.python_implementation()} {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cpu"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)
