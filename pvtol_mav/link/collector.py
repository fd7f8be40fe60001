"""Python's garbage collector paced by a stream: its pauses fall just after a message has gone out, not before one.

Left to itself, CPython collects whenever allocations cross a threshold, in the middle of whatever runs then; in a
250 Hz flight of the built-in SITL that was 170 young-generation collections (up to 4 ms), 16 of the middle one
(7-9 ms each: the flight's records pass through it) and one full collection of 54 ms, each a late setpoint or
several (docs/performance/index.md); the built-in SITL's full collections held its telemetry up to 18 ms. While a
stream runs (the service's setpoints, the SITL's telemetry): the objects alive when it started (the
imports, the set-up) are frozen out of the collector's view (``gc.freeze``), automatic collection is off, and
right after each message has gone out, when the young generation is due by the collector's own threshold, it is
collected there; every ``FREEZE_EVERY`` of those, what survived is frozen too instead of being collected again and
again in the older generations. At the end of the stream everything is handed back (``gc.unfreeze``) and
automatic collection resumes as it was, so cyclic garbage made in flight is collected then, not lost.
"""

from __future__ import annotations

import gc
import threading

FREEZE_EVERY = 10  # young collections between two freezes of what survived them (CPython's own gen-1 threshold)

# the collector is the process's: streams running at once (flights in threads of one Dask worker) share it, and
# the last to end hands it back as the first found it
_LOCK = threading.Lock()
_streams = 0
_was_enabled = True


class Collector:
    def __init__(self) -> None:
        self.engaged = False
        self.collections = 0
        self._young = 0

    def after_send(self) -> None:
        """A message has just gone out: engage (the first time), then collect the young generation if due."""
        if not self.engaged:
            _engage()
            self.engaged = True
        threshold = gc.get_threshold()[0]
        if threshold <= 0 or gc.get_count()[0] < threshold:
            return
        gc.collect(0)
        self.collections += 1
        self._young += 1
        if self._young >= FREEZE_EVERY:
            self._young = 0
            gc.freeze()

    def release(self) -> None:
        """The stream has ended: the collector as it was (once no other stream runs)."""
        if not self.engaged:
            return
        self.engaged = False
        _release()


def _engage() -> None:
    global _streams, _was_enabled
    with _LOCK:
        if _streams == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
            gc.freeze()
        _streams += 1


def _release() -> None:
    global _streams
    with _LOCK:
        _streams -= 1
        if _streams == 0:
            gc.unfreeze()
            if _was_enabled:
                gc.enable()
