"""A writer thread that wakes every ``flush_s`` and hands what was put since to its writer in one batch: the tlog and
the CSV log. A wake-up per item (a frame, a row: 50 to 500 a second) cost the service more CPU than the writing,
and took the interpreter from the control loop each time (benchmarks/service_cpu.py)."""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class BatchWriter(Generic[T]):
    """``put`` from the control path (never blocks); ``write(items)`` and, once closed, ``finish()`` run on the
    thread. ``write`` handles its own errors (a full disk stops the log, never the flight)."""

    def __init__(self, name: str, write: Callable[[list[T]], None], finish: Callable[[], None],
                 flush_s: float = 0.2) -> None:  # fmt: skip
        self._write = write
        self._finish = finish
        self._flush_s = flush_s
        self._q: queue.SimpleQueue[T] = queue.SimpleQueue()
        self._closing = threading.Event()
        self._t = threading.Thread(target=self._run, name=name, daemon=True)
        self._t.start()

    def put(self, item: T) -> None:
        self._q.put(item)

    def qsize(self) -> int:
        return self._q.qsize()

    def _run(self) -> None:
        while True:
            closing = self._closing.wait(self._flush_s)
            items = []
            with contextlib.suppress(queue.Empty):
                while True:
                    items.append(self._q.get_nowait())
            if items:
                self._write(items)
            if closing:
                break
        self._finish()

    def close(self, timeout_s: float) -> None:
        """What was put is written, then ``finish``; waits at most ``timeout_s``."""
        self._closing.set()
        self._t.join(timeout=timeout_s)
