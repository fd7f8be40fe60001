"""The client side of the lockstep contract (docs/lockstep.md): the vehicle seen a frame at a time, and one answer
per frame, sent after the sequence has reacted to it.

A lockstep simulator (``sitl/clock.py``, ``sitl/loop.py``) releases a state frame (LOCAL_POSITION_NED, stamped
``time_boot_ms``), then sends nothing and steps no further until a setpoint (or SYSTEM_TIME) stamped with the
frame's time or later has come; it reads its input only at frames. Two things on this side make the flight a
function of what the simulator sent, not of how the two processes were scheduled:

- ``FrameGate``: what the simulator sent between two frames is handed to the subscribers together with the
  second, in order, however the datagrams happened to be read. What no frame follows (frames lost, a vehicle
  that sends none) is handed over once it spans ``FRAMELESS_S`` of the vehicle's own time, by its stamps, or
  holds two HEARTBEATs (a vehicle second): never after a wait on the wall clock.
- ``AnswerAfterReactions``: the answer to a frame goes out ``REACTION_TURNS`` turns of the event loop after the
  frame was handed over. The event loop runs its ready callbacks first in, first out, one turn at a time, so
  every task the frame woke (a COMMAND_ACK's waiter, a HEARTBEAT that shows the new mode), and what those tasks
  set going in turn, has run and sent its requests by then, as long as that chain is shorter (the rule before
  this one, "when nothing else is ready", waited 0-4 turns for 98 % of the campaign's frames, 13 at most,
  wall-clock timers included); and a longer one would still put its requests at the same place every time. No
  wall-clock wait and nothing private of the event loop: only ``call_soon``.

This is for the vehicle's clock only (``link.vehicle_clock``): on a real vehicle the link delivers each message as
it is read and the setpoint goes out from the receive callback, with no turn of the event loop between them.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from pvtol_mav.link.messages import Message

FRAME = "LOCAL_POSITION_NED"  # the state frame a lockstep simulator waits on
FRAMELESS_S = 0.25  # [vehicle s] what no frame follows is handed over once it spans this much of the vehicle's time
REACTION_TURNS = 16  # turns of the event loop between a frame's delivery and its answer


class FrameGate:
    """The delivery gate of a lockstep simulator's link (``MavlinkConnection(gate=...)``): ``gate(msg)`` is the
    list of messages to hand to the subscribers now (empty: held), in arrival order."""

    def __init__(self) -> None:
        self._held: list[Message] = []
        self._since_ms: int | None = None  # the vehicle time of the last frame handed over (or of what was held)
        self._heartbeats = 0

    def __call__(self, msg: Message) -> list[Message]:
        self._held.append(msg)
        kind = msg.get_type()
        stamp: Any = getattr(msg, "time_boot_ms", None)  # the vehicle's time [ms], on the stamped kinds
        if kind == FRAME:
            self._since_ms = int(stamp)
            return self._release()
        if kind == "HEARTBEAT":
            self._heartbeats += 1
        if isinstance(stamp, int) and self._since_ms is None:
            self._since_ms = stamp
        if self._heartbeats >= 2 or (isinstance(stamp, int) and self._since_ms is not None and
                                     stamp - self._since_ms >= FRAMELESS_S * 1000):  # fmt: skip
            if isinstance(stamp, int):
                self._since_ms = stamp
            return self._release()
        return []

    @property
    def held(self) -> int:
        """How many messages wait for a frame."""
        return len(self._held)

    def _release(self) -> list[Message]:
        out, self._held, self._heartbeats = self._held, [], 0
        return out


def frame_gate(vehicle_clock: bool) -> FrameGate | None:
    """The link's delivery gate: a frame at a time on the vehicle's clock (a lockstep simulator), none otherwise."""
    return FrameGate() if vehicle_clock else None


class AnswerAfterReactions:
    """``request()`` from a receive callback; ``answer()`` then runs once, ``REACTION_TURNS`` turns of the event
    loop later. Requests before it ran are one answer (it reads the newest sample)."""

    def __init__(self, answer: Callable[[], None], turns: int = REACTION_TURNS) -> None:
        self._answer = answer
        self._turns_for = turns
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
        if self._turns < self._turns_for:
            self._turns += 1
            self.deferred_turns += 1
            asyncio.get_running_loop().call_soon(self._check)
            return
        self._pending = False
        self._answer()
