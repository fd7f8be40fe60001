"""Python's garbage collector paced by a stream: its pauses fall just after a message has gone out, not before one.

Left to itself, CPython collects whenever allocations cross a threshold, in the middle of whatever runs then; in a
250 Hz flight of the built-in SITL that was 170 young-generation collections (up to 4 ms), 16 of the middle one
(7-9 ms each: the flight's records pass through it) and one full collection of 54 ms, each a late setpoint or
several (docs/performance/index.md); the built-in SITL's full collections held its telemetry up to 18 ms. While a
stream runs (the service's setpoints, the SITL's telemetry): the objects alive when it started (the imports, the
set-up) are frozen out of the collector's view (``gc.freeze``); right after each message has gone out, once the
young generation is half-way to the collector's own threshold, it is collected there, so that an allocation
rarely finds it due in the middle of a tick; and every ``FREEZE_EVERY`` of those, what survived is frozen too, so
that the older generations the collector still visits on its own stay small and quick. Automatic collection is
never turned off: a stream that never ends (a test's, a crash's) leaves only objects frozen. At the end of the
last stream running the frozen objects are handed back (``gc.unfreeze``), and cyclic garbage made in flight is
collected then, not lost.
"""

from __future__ import annotations

import gc
import threading

FREEZE_EVERY = 10  # young collections between two freezes of what survived them (CPython's own gen-1 threshold)
EARLY = 0.5  # collect the young generation after a message once it is this far to the threshold

# the frozen objects are the process's: streams running at once (flights in threads of one Dask worker) share them,
# and the last to end hands them back
_LOCK = threading.Lock()
_streams = 0


class Collector:
    def __init__(self) -> None:
        self.engaged = False
        self.collections = 0
        self._young = 0

    def after_send(self) -> None:
        """A message has just gone out: engage (the first time), then collect the young generation if near due."""
        if not self.engaged:
            _engage()
            self.engaged = True
        threshold = gc.get_threshold()[0]
        if threshold <= 0 or not gc.isenabled() or gc.get_count()[0] < EARLY * threshold:
            return  # collection off (the application's choice), or not near due
        gc.collect(0)
        self.collections += 1
        self._young += 1
        if self._young >= FREEZE_EVERY:
            self._young = 0
            gc.freeze()

    def release(self) -> None:
        """The stream has ended: once no other stream runs, the frozen objects handed back."""
        if not self.engaged:
            return
        self.engaged = False
        _release()


def _engage() -> None:
    global _streams
    with _LOCK:
        if _streams == 0:
            gc.freeze()
        _streams += 1


def _release() -> None:
    global _streams
    with _LOCK:
        _streams = max(0, _streams - 1)
        if _streams == 0:
            gc.unfreeze()
