"""Set-up requests over a lossy link (``link/persistent.py``): each is repeated until answered or the set-up's time
budget is spent; a refusal is an answer; a try is cut short in vehicle time when the vehicle's clock runs."""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

import pytest

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.persistent import OPTIONAL_TRIES, PersistentLink

log = logging.getLogger(__name__)


class LossyLink(LinkBase):
    """Answers the ``lost``-th and later tries; the earlier ones time out (``LinkError``) after ``timeout_s``."""

    def __init__(self, lost: int, result: int = 0) -> None:
        super().__init__()
        self.lost, self.result, self.tries = lost, result, 0

    async def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 5) -> int:
        assert retries == 1  # one try each: the persistence is the wrapper's
        self.tries += 1
        if self.tries <= self.lost:
            await asyncio.sleep(timeout_s)
            raise LinkError(f"command {command}: no COMMAND_ACK after 1 tries")
        if self.result:
            raise CommandRejectedError(command, self.result)
        return 0

    async def read_param(self, name: str, timeout_s: float = 2.0, tries: int = 3) -> float:
        self.tries += 1
        if self.tries <= self.lost:
            await asyncio.sleep(timeout_s)
            raise LinkError(f"parameter {name}: no PARAM_VALUE")
        return 0.5


def test_a_request_is_repeated_until_answered_and_the_wait_is_reported() -> None:
    link = LossyLink(lost=7)  # 7 lost tries: more than the five of LinkBase.command
    p = PersistentLink(link, budget_s=5.0, try_timeout_s=0.01, log=log)
    assert asyncio.run(p.command(511, 32, 20000)) == 0
    assert link.tries == 8
    assert len(p.waits) == 1 and "COMMAND_ACK of SET_MESSAGE_INTERVAL(32)" in p.waits[0] and "8 tries" in p.waits[0]


def test_the_budget_bounds_the_whole_set_up() -> None:
    p = PersistentLink(LossyLink(lost=10**6), budget_s=0.2, try_timeout_s=0.02, log=log)
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="PARAM_VALUE of MPC_THR_HOVER: no answer after"):
        asyncio.run(p.read_param("MPC_THR_HOVER"))
    assert time.monotonic() - t0 < 5.0  # ended by the budget, not by a count of tries


def test_a_refusal_is_an_answer_not_retried() -> None:
    link = LossyLink(lost=0, result=4)
    with pytest.raises(CommandRejectedError):
        asyncio.run(PersistentLink(link, 5.0, 0.01, log).command(400, 1))
    assert link.tries == 1


def test_a_parameter_that_may_be_missing_gets_a_bounded_number_of_tries() -> None:
    link = LossyLink(lost=10**6)
    with pytest.raises(LinkError, match=f"after {OPTIONAL_TRIES} tries"):
        asyncio.run(PersistentLink(link, 60.0, 0.001, log).read_param("MC_ROLLRATE_K", tries=2))
    assert link.tries == OPTIONAL_TRIES


class _Sample:
    def get_type(self) -> str:
        return "ATTITUDE"


def test_under_the_vehicle_clock_a_try_ends_after_its_vehicle_time() -> None:
    """A lockstep vehicle runs faster than the wall: a try waits 0.5 s of its time, not 0.5 s of the wall's."""
    vehicle = {"t": 0.0}

    async def run() -> Any:
        link = LossyLink(lost=1)
        p = PersistentLink(link, 60.0, 30.0, log, vehicle_now=lambda: vehicle["t"], try_vehicle_s=0.5)

        async def clock() -> None:
            while True:
                await asyncio.sleep(0.001)
                vehicle["t"] += 0.05  # 50 vehicle seconds per wall second
                link._dispatch(_Sample())  # the vehicle's time comes with its messages: the try looks at it then

        tick = asyncio.get_running_loop().create_task(clock())
        t0 = time.monotonic()
        try:
            await p.command(176, 1, 6, 0)
        finally:
            tick.cancel()
        return link.tries, time.monotonic() - t0

    tries, wall = asyncio.run(run())
    assert tries == 2 and wall < 10.0  # the first try gave up long before its 30 s wall bound
