"""Setting up a link for a flight: message intervals, the autopilot's thrust meaning, the hover thrust and the roll
loop's gains read from its parameters."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect
from pvtol_mav.link.dialects.base import (
    MSG_ATTITUDE,
    MSG_EXTENDED_SYS_STATE,
    MSG_LOCAL_POSITION_NED,
    MSG_RC_CHANNELS,
    MSG_SYS_STATUS,
)
from pvtol_mav.link.samples import VehicleStatus
from pvtol_mav.offboard.setpoint import InnerLoopModel
from pvtol_mav.offboard.spec import FlightSpec


@dataclass(frozen=True)
class Setup:
    hover: float
    inner: InnerLoopModel
    inner_params: dict[str, float]
    notes: list[str]


async def set_up(link: LinkBase, dialect: Dialect, spec: FlightSpec) -> Setup:
    """Ask for the telemetry the flight needs (ArduCopter streams almost nothing unless asked) and read what the
    mapping needs from the autopilot."""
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
    return Setup(hover, inner, params, notes)


LANDING_MODES = ("AUTO.LAND", "AUTO.RTL", "LAND", "RTL")


async def leave_landing_mode(link: LinkBase, dialect: Dialect, status: VehicleStatus) -> str | None:
    """A vehicle on the ground, disarmed, still in the landing mode a failsafe (or the last flight) left it in
    cannot be armed (PX4: "not in an armable mode"; ArduCopter: "Mode not armable"), so its pre-arm verdict never
    clears: put it in the hold mode, as a pilot would. Returns the note for the report, if it did."""
    name = dialect.mode_name(status)
    if status.armed or name not in LANDING_MODES:
        return None
    try:
        await dialect.hold(link)
    except LinkError as exc:
        return f"the vehicle is in {name}, which is not armable, and the hold mode was refused: {exc}"
    return f"the vehicle was left in {name}, which is not armable: hold mode commanded"
