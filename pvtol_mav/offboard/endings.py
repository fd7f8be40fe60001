"""What follows a sequence that did not end by itself: a failsafe (the autopilot flies: watch it land), an abort
(until the autopilot shows its hold mode), an operator's stop before the laws flew (undo an arming under way)."""

from __future__ import annotations

import asyncio
import contextlib
import time

from pvtol_mav.link.connection import CommandRejectedError, LinkError
from pvtol_mav.offboard.liftoff import LANDED_ON_GROUND
from pvtol_mav.offboard.sequence import AUTOPILOT_LANDING_S, HEARTBEAT_WAIT_S, Context
from pvtol_mav.offboard.states import Phase, Streaming

UNDO_ARMING_S = 1.0  # [wall s] for the disarm that undoes an arming under way when a stop came


async def after_failsafe(ctx: Context) -> None:
    """After a failsafe the autopilot flies: watch it land and disarm (up to a minute of vehicle time). After a
    mode change the pilot (or a ground station) has the vehicle: nothing to wait for."""
    ctx.loop.streaming = Streaming.OFF
    if any(f.kind == "mode_change" for f in ctx.report.failsafes):
        return
    if ctx.events.phase == Phase.ABORTED or ctx.failsafes.hold_task is not None:
        await aborted(ctx)
        return
    deadline = time.monotonic() + AUTOPILOT_LANDING_S / ctx.clock.wall_scale + 5.0
    while time.monotonic() < deadline and ctx.vehicle.status.armed:
        await asyncio.sleep(0.05)


async def aborted(ctx: Context) -> None:
    """After an abort (or a failsafe that asked for the hold): until the autopilot shows its hold mode
    (``HEARTBEAT_WAIT_S``); then the flight ends with the vehicle the autopilot's, and the report says where it
    was left."""
    if ctx.failsafes.dialect is None:
        return  # no autopilot adopted: nothing was asked of it
    hold = ctx.failsafes.hold_task
    if hold is not None:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(asyncio.shield(hold), ctx.clock.silence_s(HEARTBEAT_WAIT_S))
    dialect, report = ctx.dialect, ctx.report
    with contextlib.suppress(LinkError):
        await ctx.wait(lambda: not dialect.is_offboard(ctx.vehicle.status), HEARTBEAT_WAIT_S, "the hold mode",
                       any_phase=True)  # fmt: skip
    status = ctx.vehicle.status
    mode, armed = dialect.mode_name(status), status.armed
    held = not dialect.is_offboard(status)
    where = "in the air" if armed and status.landed_state != LANDED_ON_GROUND else "on the ground"
    why = f"failsafe {report.failsafes[0].kind}" if ctx.events.phase != Phase.ABORTED and report.failsafes else \
        "aborted"  # fmt: skip
    report.reason = (
        f"{why}: the vehicle is in the autopilot's {mode} mode, {'armed' if armed else 'disarmed'} {where}"
        + (" (landing it is the pilot's or the ground station's)" if armed else "")
        if held else f"{why}: the autopilot did not confirm its hold mode (mode {mode})"
    )  # fmt: skip
    ctx.log.warning("%s", report.reason)


async def stopped_before_arming(ctx: Context) -> None:
    """The sequence was cancelled by a stop before the vehicle flew under the laws: no setpoint more; an arming
    that may have gone out is undone at once (a second, at most)."""
    ctx.loop.streaming = Streaming.OFF
    report = ctx.report
    report.reason = f"stopped before arming ({ctx.stop_reason}, phase {ctx.events.phase})"
    ctx.log.warning("%s", report.reason)
    dialect = ctx.failsafes.dialect
    if dialect is not None and (ctx.vehicle.status.armed or ctx.events.phase in (Phase.OFFBOARD, Phase.ARMED)):
        try:
            await asyncio.wait_for(dialect.disarm(ctx.link), UNDO_ARMING_S)
            report.notes.append("an arming under way when the stop came was undone (disarmed)")
        except (TimeoutError, LinkError, CommandRejectedError) as exc:
            report.notes.append(f"disarm after the stop: {exc or 'no answer within 1 s'}")
    ctx.events.set_phase(Phase.STOPPED)
