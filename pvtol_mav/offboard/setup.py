"""Setting up a link for a flight: message intervals, the autopilot's thrust meaning, the hover thrust and the roll
loop's gains read from its parameters. Every request is repeated until answered within a time budget
(``link/persistent.py``), so that a lossy link delays the set-up instead of ending the flight."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

from pvtol_mav.link.connection import CommandRejectedError, LinkBase
from pvtol_mav.link.dialects import Dialect
from pvtol_mav.link.dialects.base import (
    MSG_ATTITUDE,
    MSG_EXTENDED_SYS_STATE,
    MSG_LOCAL_POSITION_NED,
    MSG_RC_CHANNELS,
    MSG_SYS_STATUS,
)
from pvtol_mav.link.persistent import PersistentLink
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.setpoint import InnerLoopModel
from pvtol_mav.offboard.spec import FlightSpec

SETUP_BUDGET_S = 60.0  # [vehicle s] for all of the set-up's requests together
REQUEST_TRY_S = 0.5  # [vehicle s] a request's wait for its answer before it is sent again


def patient(
    link: LinkBase, clock: FlightClock, log: logging.Logger, budget_s: float = SETUP_BUDGET_S
) -> PersistentLink:
    """``link`` with its requests repeated until answered, within ``budget_s`` [vehicle s] from now."""
    now = clock.now if clock.vehicle_clock else None
    return PersistentLink(link, clock.wall_s(budget_s), clock.wall_s(REQUEST_TRY_S), log, now, REQUEST_TRY_S)


@dataclass(frozen=True)
class Setup:
    hover: float
    inner: InnerLoopModel
    inner_params: dict[str, float]
    notes: list[str]


async def set_up(
    raw: LinkBase,
    dialect: Dialect,
    spec: FlightSpec,
    log: logging.Logger | None = None,
    clock: FlightClock | None = None,
) -> Setup:
    """Ask for the telemetry the flight needs (ArduCopter streams almost nothing unless asked) and read what the
    mapping needs from the autopilot."""
    clock = clock or FlightClock(spec.time_scale, spec.vehicle_clock, lambda: 0.0)
    link = patient(raw, clock, log or logging.getLogger(__name__))
    period = spec.control.period_s
    intervals = [(MSG_LOCAL_POSITION_NED, period), (MSG_ATTITUDE, period), (MSG_EXTENDED_SYS_STATE, 0.2),
                 (MSG_SYS_STATUS, 0.5), (dialect.estimator_msg_id, 0.5)]  # fmt: skip
    if spec.pilot.mode == "sticks":
        intervals.append((MSG_RC_CHANNELS, 0.05))
    notes: list[str] = []
    for msg_id, interval in intervals:
        try:
            await link.set_message_interval(msg_id, interval)
        except CommandRejectedError as exc:
            if msg_id in (MSG_LOCAL_POSITION_NED, MSG_ATTITUDE):
                raise
            # the readiness wait then says which message never came
            notes.append(f"message {msg_id} not available at {1 / interval:g} Hz (MAV_RESULT {exc.result})")
    notes += await dialect.configure(link)
    hover_spec = spec.vehicle.hover_thrust
    if hover_spec in ("param", "estimate"):
        hover = float(await link.read_param(dialect.hover_param))
    else:
        hover = float(hover_spec)
    notes.append(f"hover thrust {hover:.3f} ({hover_spec})")
    inner = spec.vehicle.inner
    params: dict[str, float] = {}
    if spec.vehicle.inner_from_autopilot:
        params = await dialect.inner_loop(link)
        att_p = dialect.attitude_p(params)
        if att_p is not None:
            inner = dataclasses.replace(inner, att_p=att_p)
        notes.append(f"roll loop: attitude gain {inner.att_p:.2f} 1/s ("
                     f"{'from ' + ', '.join(f'{k}={v:g}' for k, v in params.items()) if att_p else 'configured'}), "
                     f"rate bandwidth {inner.rate_bandwidth:g} 1/s (configured)")  # fmt: skip
    notes += [f"set-up {w}" for w in link.waits]
    return Setup(hover, inner, params, notes)
