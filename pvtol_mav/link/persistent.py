"""Commands and parameter reads that outlast a lossy link, as ground stations send them: each request is
repeated (a short timeout per try) until its answer comes or a total time budget of the whole set-up is spent,
and the log says what was waited for and how long.

At 30 % loss each way a request and its answer both get through with probability 0.49: five tries fail 3 % of
the time, and a flight has a dozen set-up requests. Retrying until a budget instead of a count makes the wait
as long as the link needs and no longer. A refusal (COMMAND_ACK other than ACCEPTED) is an answer: never
retried here.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError

COMMAND_NAMES = {c: mavlink.enums["MAV_CMD"][c].name.removeprefix("MAV_CMD_") for c in (
    MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE)}
OPTIONAL_TRIES = 6  # a parameter the caller allows to be missing (no answer at all): 6 tries, not the budget
T = TypeVar("T")


class PersistentLink:
    """``link`` with ``command``, ``set_message_interval`` and ``read_param`` retried until ``budget_s`` [wall s]
    from construction is spent, each try waiting ``try_timeout_s`` [wall s] for its answer — or, given
    ``vehicle_now`` (vehicle time [s], when the simulation runs at its own pace), ``try_vehicle_s`` of vehicle time
    if that comes first. Everything else is ``link``'s. ``waits`` lists the requests that needed more than one
    try, for the flight report."""

    def __init__(
        self,
        link: LinkBase,
        budget_s: float,
        try_timeout_s: float,
        log: logging.Logger,
        vehicle_now: Callable[[], float] | None = None,
        try_vehicle_s: float = 0.5,
    ) -> None:
        if budget_s <= 0 or try_timeout_s <= 0 or try_vehicle_s <= 0:
            raise ValueError(f"budget_s, try_timeout_s and try_vehicle_s must be > 0, got {budget_s!r}, "
                             f"{try_timeout_s!r}, {try_vehicle_s!r}")  # fmt: skip
        self._link = link
        self.deadline = time.monotonic() + budget_s
        self.budget_s = budget_s
        self.try_timeout_s = try_timeout_s
        self.vehicle_now = vehicle_now
        self.try_vehicle_s = try_vehicle_s
        self.log = log
        self.waits: list[str] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._link, name)

    async def _try(self, what: str, attempt: Awaitable[T]) -> T:
        """One try, cut short once ``try_vehicle_s`` of vehicle time has passed without its answer."""
        task = asyncio.ensure_future(attempt)
        if self.vehicle_now is None:
            return await task
        t0 = self.vehicle_now()
        try:
            while not task.done():  # the vehicle's time looked at on every message from it
                # not woken by the wall clock meanwhile (the try's own timeout bounds the wait): in lockstep a
                # wake-up between two frames would re-order the waiters, and with them the requests a frame's
                # answers send, and the link's faults would fall on other requests (docs/lockstep.md)
                waiter = asyncio.ensure_future(self._link.next_message(self.try_timeout_s))
                await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
                waiter.cancel()
                if not task.done() and self.vehicle_now() - t0 > self.try_vehicle_s:
                    raise LinkError(f"no {what} within {self.try_vehicle_s:g} s of vehicle time")
            return task.result()
        finally:
            if not task.done():
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)

    async def _persist(self, what: str, attempt: Callable[[], Awaitable[T]], tries: int | None = None) -> T:
        t0, n = time.monotonic(), 0
        while True:
            n += 1
            try:
                value = await self._try(what, attempt())
            except CommandRejectedError:
                raise
            except LinkError as exc:
                left = self.deadline - time.monotonic()
                if left <= 0 or (tries is not None and n >= tries):
                    raise LinkError(f"{what}: no answer after {n} tries in {time.monotonic() - t0:.1f} s "
                                    f"(set-up budget {self.budget_s:.1f} s)") from exc  # fmt: skip
                self.log.info("set-up: waiting for %s (try %d failed, %.1f s of the budget left)", what, n, left)
                continue
            if n > 1:
                text = f"waited {time.monotonic() - t0:.1f} s for {what} ({n} tries)"
                self.waits.append(text)
                self.log.info("set-up: %s", text)
            return value

    async def command(self, command: int, *params: float, timeout_s: float | None = None, retries: int = 0) -> int:
        """As ``LinkBase.command``, until the budget (``timeout_s`` and ``retries`` are this object's)."""
        name = COMMAND_NAMES.get(command, str(command))
        if command == MAV_CMD_SET_MESSAGE_INTERVAL and params:
            name += f"({int(params[0])})"
        one = self.try_timeout_s

        async def attempt() -> int:
            return await self._link.command(command, *params, timeout_s=one, retries=1)

        return await self._persist(f"COMMAND_ACK of {name}", attempt)

    async def set_message_interval(self, msg_id: int, interval_s: float) -> None:
        await self.command(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1 if interval_s < 0 else interval_s * 1e6)

    async def read_param(self, name: str, timeout_s: float | None = None, tries: int | None = None) -> float:
        """As ``LinkBase.read_param``, until the budget; with ``tries`` given (a parameter that may not exist,
        which an autopilot answers with silence), at most ``OPTIONAL_TRIES`` tries."""
        one = self.try_timeout_s

        async def attempt() -> float:
            return await self._link.read_param(name, timeout_s=one, tries=1)

        return await self._persist(f"PARAM_VALUE of {name}", attempt,
                                   None if tries is None else max(tries, OPTIONAL_TRIES))  # fmt: skip
