"""Setting up a link for a flight: message intervals, the autopilot's thrust meaning, the hover thrust, the roll
loop's gains and (``sticks`` mode) the pilot's stick map and calibration read from its parameters. Every request
is repeated until answered within a time budget (``link/persistent.py``), so that a lossy link delays the set-up
instead of ending the flight."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from dataclasses import dataclass

from pymavlink.dialects.v20.common import MAV_CMD_SET_MESSAGE_INTERVAL

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect
from pvtol_mav.link.dialects.base import (
    MSG_ATTITUDE,
    MSG_DISTANCE_SENSOR,
    MSG_EXTENDED_SYS_STATE,
    MSG_LOCAL_POSITION_NED,
    MSG_MANUAL_CONTROL,
    MSG_RC_CHANNELS,
    MSG_SYS_STATUS,
    UNUSED_STREAMS,
)
from pvtol_mav.link.dialects.px4 import RANGE_AID_ADVICE, RANGE_AID_HELD
from pvtol_mav.link.dialects.sticks import StickMap
from pvtol_mav.link.persistent import PersistentLink
from pvtol_mav.link.samples import VehicleStatus
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.setpoint import InnerLoopModel
from pvtol_mav.offboard.spec import FlightSpec

# on a slow serial line, beside the streams no flight uses (the dialect's), what only the logs read too (the
# autopilot's own thrust, in the tlog's figures)
SLOW_LINE_UNUSED = {**UNUSED_STREAMS, 83: "ATTITUDE_TARGET"}
SLOW_LINE_BAUD = 115_200
# MAVLink 2 frame bytes (12 of header and checksum + the payload) of what a flight asks for
FRAME_BYTES = {MSG_LOCAL_POSITION_NED: 40, MSG_ATTITUDE: 40, MSG_EXTENDED_SYS_STATE: 14, MSG_SYS_STATUS: 55,
               MSG_RC_CHANNELS: 54, MSG_MANUAL_CONTROL: 30, 230: 54, 193: 34, MSG_DISTANCE_SENSOR: 51}  # fmt: skip
# DISTANCE_SENSOR's interval at the shortest: the range height tracks at 1 Hz (offboard/rangeheight.py), 10 Hz
# is PX4's own rate for it
RANGE_INTERVAL_S = 0.1
LINE_SHARE_MAX = 0.9  # of baud / 10 bytes per second (8N1): more is refused
LINE_SHARE_WARN = 0.75


def line_budget(baud: int, intervals: list[tuple[int, float]]) -> tuple[float, float]:
    """(bytes per second the intervals ask for, the line's bytes per second)."""
    need = sum(FRAME_BYTES.get(m, 60) / iv for m, iv in intervals if iv > 0) + 21.0  # + HEARTBEAT at 1 Hz
    return need, baud / 10.0


IDLE_INTERVAL_S = 0.5  # position and attitude while no flight runs, on a slow line


async def quiet_unused_streams(link: LinkBase | PersistentLink, idle: bool = False, slow: bool = False) -> list[str]:
    """Turn off, each answered, the streams no flight uses on this link (the intervals are per link on PX4 and
    ArduPilot: a ground station's link keeps its own); ``idle`` (a slow serial line between flights): position and
    attitude at 2 Hz too, until a flight asks for its rates; ``slow``: what only the logs read too. Returns what
    could not be done."""
    failed = []
    wanted = [(m, -1.0) for m in (SLOW_LINE_UNUSED if slow or idle else UNUSED_STREAMS)]
    if idle:
        wanted += [(MSG_LOCAL_POSITION_NED, IDLE_INTERVAL_S), (MSG_ATTITUDE, IDLE_INTERVAL_S)]
    for msg_id, interval in wanted:
        try:
            await link.set_message_interval(msg_id, interval)
        except LinkError as exc:  # CommandRejectedError included: a message the autopilot does not send
            failed.append(f"message {msg_id}: {exc}")
    return failed


def streams_to_turn_off(setting: str, dialect: Dialect) -> dict[int, str]:
    """What ``control.unused_streams`` turns off at the set-up: ``off``, the dialect's unused streams; ``auto``, the
    same where the autopilot streams them unasked (PX4); ``keep``, nothing."""
    if setting == "off" or (setting == "auto" and dialect.quiet_by_default):
        return dialect.unused_streams
    return {}


def turn_off(link: LinkBase, unused: dict[int, str], times: int = 2) -> None:
    """Ask the autopilot to stop ``unused`` on this link, each ``times`` over, nothing waited for: a best effort
    (a stream a lossy link kept on costs CPU, nothing else), sent after the flight's own intervals were answered,
    so that no wait of the set-up takes one of these acks (the same command) for its own, and without a round
    trip each (17 on PX4: on a radio link with loss, seconds)."""
    for _ in range(times):
        for msg_id in unused:
            link.command_nowait(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)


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
    sticks: StickMap | None = None  # ``sticks`` mode: how the autopilot reads the pilot's pitch and yaw sticks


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
        intervals += [(msg_id, 0.05) for msg_id in dialect.stick_messages]
    if spec.control.range_height_m > 0:  # sent only where the vehicle has a rangefinder
        intervals.append((MSG_DISTANCE_SENSOR, max(period, RANGE_INTERVAL_S)))
    notes: list[str] = []
    baud = link.serial_baud
    if baud is not None and baud <= SLOW_LINE_BAUD:
        need, line = line_budget(baud, intervals)
        if need > LINE_SHARE_MAX * line:
            raise LinkError(f"the telemetry this flight needs ({need:.0f} B/s at a control period of {period:g} s) "
                            f"does not fit {baud} baud ({line:.0f} B/s, {LINE_SHARE_MAX:.0%} usable): use a longer "
                            "control.period_s or a faster line")  # fmt: skip
        await quiet_unused_streams(link, slow=True)  # first, answered: what the byte budget counts on
        unused = {m: n for m, n in dialect.unused_streams.items() if m not in SLOW_LINE_UNUSED}
        share = need / line
        notes.append(f"serial {baud} baud: telemetry {need:.0f} B/s, {share:.0%} of the line; unused streams off")
        if share > LINE_SHARE_WARN:
            notes.append(f"the telemetry takes {share:.0%} of the line: little room for retries and bursts")
    else:
        unused = streams_to_turn_off(spec.control.unused_streams, dialect)
    unused = {m: n for m, n in unused.items() if m not in dict(intervals)}
    for msg_id, interval in intervals:
        try:
            await link.set_message_interval(msg_id, interval)
        except CommandRejectedError as exc:
            if msg_id in (MSG_LOCAL_POSITION_NED, MSG_ATTITUDE):
                raise
            # the readiness wait then says which message never came
            notes.append(f"message {msg_id} not available at {1 / interval:g} Hz (MAV_RESULT {exc.result})")
    if unused:
        turn_off(raw, unused)
        notes.append(f"unused streams asked off: {', '.join(unused.values())}")
    said = await dialect.configure(link)
    if spec.control.range_height_m > 0:  # its height sinks where the service's range height does not reach
        said = [RANGE_AID_HELD.format(m=spec.control.range_height_m) if n == RANGE_AID_ADVICE else n for n in said]
    notes += said
    hover_spec = spec.vehicle.hover_thrust
    inner = spec.vehicle.inner

    async def hover_thrust() -> float:
        if hover_spec in ("param", "estimate"):
            return float(await link.read_param(dialect.hover_param))
        return float(hover_spec)

    async def inner_params() -> dict[str, float]:
        return await dialect.inner_loop(link) if spec.vehicle.inner_from_autopilot else {}

    async def stick_map() -> StickMap | None:
        if spec.pilot.mode != "sticks":
            return None
        return await dialect.stick_map(link, spec.pilot.pitch_channel, spec.pilot.yaw_channel)

    # read together: each PARAM_VALUE names its parameter
    hover, params, sticks = await asyncio.gather(hover_thrust(), inner_params(), stick_map())
    if sticks is not None:
        logger = log or logging.getLogger(__name__)
        if sticks.unread:
            logger.warning("the autopilot did not answer %s: the pilot's sticks are read with its documented "
                           "defaults for them", ", ".join(sticks.unread))  # fmt: skip
        for note in sticks.notes:
            logger.info("%s", note)
        notes += list(sticks.notes)
    notes.append(f"hover thrust {hover:.3f} ({hover_spec})")
    if spec.vehicle.inner_from_autopilot:
        att_p = dialect.attitude_p(params)
        if att_p is not None:
            inner = dataclasses.replace(inner, att_p=att_p)
        notes.append(f"roll loop: attitude gain {inner.att_p:.2f} 1/s ("
                     f"{'from ' + ', '.join(f'{k}={v:g}' for k, v in params.items()) if att_p else 'configured'}), "
                     f"rate bandwidth {inner.rate_bandwidth:g} 1/s (configured)")  # fmt: skip
    notes += [f"set-up {w}" for w in link.waits]
    return Setup(hover, inner, params, notes, sticks)


LANDING_MODES = ("AUTO.LAND", "AUTO.RTL", "LAND", "RTL")


async def leave_landing_mode(link: LinkBase | PersistentLink, dialect: Dialect, status: VehicleStatus) -> str | None:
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
