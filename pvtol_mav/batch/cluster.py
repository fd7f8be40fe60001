"""Running many independent tasks (campaign flights, tuning trials) on Dask distributed.

``connect()`` gives a client: to an existing scheduler (``tcp://HOST:8786``, started by ``dask scheduler`` with
``dask worker`` processes on any number of machines) or, by default, to an embedded ``LocalCluster`` sized to this
machine (one single-threaded worker process per core: a flight is an asyncio loop plus a SITL process, and the
GIL would serialise threads). ``run_tasks()`` submits one task per item and yields the results as they finish.

A worker that dies mid-task (killed, out of memory, its machine lost) makes the scheduler run the task again on
another worker, up to ``distributed.scheduler.allowed-failures`` times; the embedded cluster allows one retry
(``ALLOWED_FAILURES``), a scheduler started by hand has its own setting (``dask scheduler`` reads it from the
environment: ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1``, as the compose file sets it). Each start of a
task is logged as a scheduler event by the worker that runs it, so the caller learns how many times each item
was tried, whichever retried it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import dask
from distributed import Client, LocalCluster, as_completed, get_worker

log = logging.getLogger(__name__)

ALLOWED_FAILURES = 1  # a task whose worker died is run once more, then reported as lost
START_TOPIC = "pvtol-task-start"


class ClusterError(RuntimeError):
    """The scheduler could not be reached or has no workers."""


@dataclass(frozen=True)
class TaskResult:
    """One item's result (``value``), or ``error`` when its task raised or its workers died (``lost``);
    ``attempts``: how many times a worker started it."""

    item: Any
    value: Any = None
    error: str = ""
    lost: bool = False
    attempts: int = 1


@dataclass
class Progress:
    """Counts for a progress line; ``running`` = started and not finished, from the workers' start events."""

    total: int
    done: int = 0
    failed: int = 0
    running: int = 0
    retried: int = 0
    t0: float = 0.0
    started: frozenset[str] = frozenset()  # the keys whose start has been announced and that have not finished

    def eta_s(self, now: float) -> float | None:
        """Seconds left at the rate so far [wall s]; None before the first result."""
        if self.done == 0:
            return None
        return (now - self.t0) / self.done * (self.total - self.done)


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None, *, timeout_s: float = 60.0) -> Iterator[Client]:
    """A client on ``scheduler`` (an address) or on a new embedded LocalCluster of ``workers`` processes
    (default: one per core), closed on exit (the embedded cluster's workers with it)."""
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except TimeoutError as exc:
            client.close()
            raise ClusterError(f"the Dask scheduler at {scheduler} has no worker after {timeout_s:g} s") from exc
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {n}")
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                               scheduler_port=0, host="127.0.0.1")  # fmt: skip
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def _started(topic: str, key: Hashable) -> None:
    with contextlib.suppress(ValueError):  # not on a worker (called directly): nothing to tell
        get_worker().log_event(topic, {"key": key})


def _run(fn: Callable[..., Any], topic: str, key: Hashable, args: tuple[Any, ...]) -> Any:
    """The task as a worker runs it: announce the start, then call ``fn``."""
    _started(topic, key)
    return fn(*args)


def run_tasks(
    client: Client,
    fn: Callable[..., Any],
    items: Sequence[Any],
    args: Callable[[Any], tuple[Any, ...]] = lambda item: (item,),
    *,
    name: str = "task",
    progress: Callable[[Progress], None] | None = None,
    progress_every_s: float = 0.5,
    failed: Callable[[TaskResult], bool] = lambda r: bool(r.error),
) -> Iterator[TaskResult]:
    """Run ``fn(*args(item))`` for each item as one Dask task; yield a TaskResult per item as each finishes.
    ``progress`` is called from a background thread every ``progress_every_s`` and after each result, with the
    results that ``failed`` says are failures counted as failed."""
    topic = f"{START_TOPIC}-{name}-{time.monotonic_ns()}"
    starts: Counter[Hashable] = Counter()
    lock = threading.Lock()

    def on_start(event: tuple[float, dict[str, Any]]) -> None:
        with lock:
            starts[event[1]["key"]] += 1

    client.subscribe_topic(topic, on_start)
    keys = [f"{name}-{i}-{dask.base.tokenize(item)}" for i, item in enumerate(items)]
    by_key = dict(zip(keys, items, strict=True))
    futures = [client.submit(_run, fn, topic, k, args(it), key=k, pure=False) for k, it in by_key.items()]
    state = Progress(len(items), t0=time.monotonic())
    finished: set[str] = set()
    stop = threading.Event()

    def refresh() -> None:
        with lock:
            state.started = frozenset(str(k) for k in starts if k not in finished)
            state.running = len(state.started)
            state.retried = sum(1 for n in starts.values() if n > 1)
        if progress is not None:
            progress(state)

    def ticker() -> None:
        while not stop.wait(progress_every_s):
            refresh()

    thread = threading.Thread(target=ticker, name=f"{name}-progress", daemon=True)
    thread.start()
    try:
        for fut in as_completed(futures):
            key = str(fut.key)
            try:
                value, error, lost = fut.result(), "", False
            except Exception as exc:  # the task raised, or its workers died ALLOWED_FAILURES + 1 times
                value, lost = None, type(exc).__name__ == "KilledWorker"
                error = f"workers died running it ({exc})" if lost else repr(exc)
            with lock:
                finished.add(key)
                attempts = max(1, starts[key])
            result = TaskResult(by_key[key], value, error, lost, attempts)
            state.done += 1
            state.failed += failed(result)
            refresh()
            fut.release()
            yield result
    finally:
        stop.set()
        thread.join()
        with contextlib.suppress(Exception):
            client.unsubscribe_topic(topic)
        # only what has not finished (an early exit), and waited for: a cancel the scheduler still answers while
        # the client closes is the CommClosedError traceback at shutdown
        pending = [fut for fut in futures if not fut.done()]
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(pending)
