"""Answering a lockstep simulator: the setpoint for a state sample goes out after everything that sample (and what
came with it) set going has run.

A lockstep simulator steps on as soon as its frame is answered and reads its input only at frames. The service's
sequence reacts to what the vehicle says (a COMMAND_ACK, a HEARTBEAT that shows the new mode) a few event-loop
turns after the message came, and sends its next request then; a setpoint sent at once, from the receive
callback, would reach the simulator first, and the request would land at whichever later frame the scheduling of
the two processes decides: the same flight would not repeat. Here the answer waits until the event loop has
nothing else ready to run (every task woken by the sample has sent what it sends and is waiting again), so the
simulator finds, at each frame, the requests of the frame before and then the setpoint: the same flight twice is
the same flight.

This is for the vehicle's clock only (``link.vehicle_clock``): on a real vehicle the setpoint goes out from the
receive callback, with no turn of the event loop between the sample and it.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

MAX_TURNS = 200  # a task that never waits (a bug) must not hold the answer back for ever
FALLBACK_TURNS = 16  # an event loop that does not show its ready queue (not asyncio's own): this many turns


def _ready(loop: asyncio.AbstractEventLoop) -> int | None:
    """How many callbacks are ready to run besides the one running (asyncio's own loops keep them in
    ``_ready``); None when the loop does not say."""
    ready = getattr(loop, "_ready", None)
    try:
        return len(ready) if ready is not None else None
    except TypeError:
        return None


class AnswerAfterReactions:
    """``request()`` from a receive callback; ``answer()`` then runs once, when nothing else is ready to run.
    Requests before it ran are one answer (it reads the newest sample)."""

    def __init__(self, answer: Callable[[], None]) -> None:
        self._answer = answer
        self._pending = False
        self._turns = 0
        self.deferred_turns = 0  # the turns the answers waited, in all

    def request(self) -> None:
        if self._pending:
            return
        self._pending = True
        self._turns = 0
        asyncio.get_running_loop().call_soon(self._check)

    def _check(self) -> None:
        loop = asyncio.get_running_loop()
        ready = _ready(loop)
        busy = self._turns < FALLBACK_TURNS if ready is None else ready > 0
        if busy and self._turns < MAX_TURNS:
            self._turns += 1
            self.deferred_turns += 1
            loop.call_soon(self._check)
            return
        self._pending = False
        self._answer()
