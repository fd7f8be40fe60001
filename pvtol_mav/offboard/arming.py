"""Arming as real autopilots allow it: refused while their pre-arm checks fail (PX4: COMMAND_ACK
TEMPORARILY_REJECTED and, v1.15, the event "Arming denied: Resolve system health failures first", older versions
"Preflight Fail: ..."; ArduPilot: FAILED and "PreArm: ..."), so retried, each refusal logged with the autopilot's
own reason, until a deadline."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect
from pvtol_mav.link.persistent import PersistentLink

MAV_RESULT = {1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED", 5: "IN_PROGRESS"}
RETRIED = frozenset({1, 2, 4, 5})


class ArmingError(LinkError):
    """Arming refused until the deadline; the message has the autopilot's last reason."""


async def arm_with_retries(
    link: LinkBase | PersistentLink,
    dialect: Dialect,
    *,
    deadline_wall: float,
    retry_wall_s: float,
    reason: Callable[[], str],
    refused: Callable[[str], None],
    log: logging.Logger,
) -> int:
    """Arm; on a refusal wait ``retry_wall_s`` and try again until ``deadline_wall`` (monotonic). ``reason()``
    gives the autopilot's latest STATUSTEXT; ``refused(text)`` is told of each refusal. Returns the refusals."""
    n = 0
    while True:
        t_try = time.monotonic()
        try:
            await dialect.arm(link)
            return n
        except CommandRejectedError as exc:
            if exc.result not in RETRIED:
                raise
            await asyncio.sleep(0.3)  # the STATUSTEXT that explains the refusal follows its ACK
            why = reason() or "no reason given"
            text = f"arming {MAV_RESULT.get(exc.result, exc.result)}: {why}"
            n += 1
            refused(text)
            log.warning("%s (retrying)", text)
            if time.monotonic() + retry_wall_s > deadline_wall:
                raise ArmingError(f"arming refused until the readiness deadline: {why}") from exc
        await asyncio.sleep(max(0.0, retry_wall_s - (time.monotonic() - t_try)))
