"""The flight's sequence as phases: connect, set up, ready, offboard, arm, lift-off, mission, land, disarm. Each is
an object with its name and timeout, run against a ``Context`` (the link, the clock, the vehicle view, the control
loop, the failsafes); each returns whether the sequence goes on. A failsafe or an abort ends a phase's waits
(``SequenceInterruptedError``); an operator's stop before the laws fly cancels the sequence wherever it waits.

Timeouts are vehicle seconds (``clock.FlightClock``): in lockstep the simulation's time, else the wall clock
scaled by the speed-up. ``endings.py`` has what follows a sequence that did not end by itself.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect
from pvtol_mav.link.dialects.sticks import StickReader
from pvtol_mav.link.guard import is_autopilot_heartbeat
from pvtol_mav.offboard.arming import arm_with_retries
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.controller import SETTLE_S, Controller
from pvtol_mav.offboard.events import FlightEvents
from pvtol_mav.offboard.failsafes import Failsafes
from pvtol_mav.offboard.liftoff import LANDED_ON_GROUND, LEAP_CLIMB_M_S
from pvtol_mav.offboard.loop import ControlLoop
from pvtol_mav.offboard.mission import Mission
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.setup import SETUP_BUDGET_S, leave_landing_mode, patient, set_up
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import INTERRUPTED, Phase, Streaming
from pvtol_mav.offboard.vehicle import Vehicle

# [vehicle s] for a state the autopilot has acknowledged to show in its HEARTBEAT (1 Hz): at 30 % loss all of ten
# go missing once in 170,000 waits (five: once in 400 — seen once in a 200-flight campaign)
HEARTBEAT_WAIT_S = 10.0
CONNECT_S = 15.0  # [wall s] for the autopilot's first HEARTBEAT
STREAMING_S = 1.0  # [vehicle s] of idle setpoints between the estimate and offboard
TAKEOFF_COMMAND_S = 3600.0  # [vehicle s] a mission that waits for a take-off command waits this long at most
AFTER_TAKEOFF_COMMAND_S = 60.0  # [vehicle s] to arm once the take-off command came
TOUCHDOWN_S = 30.0  # [vehicle s] after the landing's reference has ended
IDLE_AFTER_TOUCHDOWN_S = 0.5
LAND_DETECTOR_S = 3.0  # [vehicle s] the land detector may say "on the ground" this long after the disarm (PX4)
AUTOPILOT_LANDING_S = 60.0  # [vehicle s] for the autopilot's LAND to land and disarm
WAKE_S = 0.1  # [wall s] a wait looks again on each message, and this often when none comes


class SequenceInterruptedError(Exception):
    """A failsafe or an abort interrupted the sequence."""


@dataclass
class Consent:
    """A real vehicle is armed only on purpose (``Flight``'s ``arm``, ``confirm_arm``, ``confirm_loopback``)."""

    arm: bool = False
    confirm_arm: Callable[[str], Awaitable[bool]] | None = None
    confirm_loopback: bool = False


@dataclass
class Context:
    """What the phases work with; built by the flight."""

    link: LinkBase
    spec: FlightSpec
    clock: FlightClock
    vehicle: Vehicle
    loop: ControlLoop
    events: FlightEvents
    report: Report
    failsafes: Failsafes
    log: logging.Logger
    adopt: Callable[[Any], None]  # the autopilot whose HEARTBEAT came first (the flight's)
    spawn: Callable[[Any, str], Any]
    consent: Consent = field(default_factory=Consent)
    takeoff: asyncio.Event = field(default_factory=asyncio.Event)
    stop_reason: str | None = None  # an operator's stop before the laws fly: nothing arms
    deadline_wall: float = 0.0  # [monotonic s] for the vehicle to be ready and armed (from the set-up on)

    @property
    def dialect(self) -> Dialect:
        d = self.failsafes.dialect
        if d is None:
            raise LinkError("no autopilot adopted yet")
        return d

    def patient(self, budget_s: float = SETUP_BUDGET_S) -> Any:
        return patient(self.link, self.clock, self.log, budget_s)

    def not_stopped(self) -> None:
        """Before each step towards arming: a stop already asked for ends the sequence here."""
        if self.stop_reason is not None:
            raise asyncio.CancelledError()

    async def wait(self, cond: Callable[[], bool], timeout_s: float, what: str, any_phase: bool = False) -> None:
        """Until ``cond()``, looked at on each message, within ``timeout_s`` [vehicle s]; a failsafe, an abort or
        a stop ends the wait, unless ``any_phase`` (the waits that follow them)."""
        deadline = self.clock.deadline(timeout_s)

        def interrupted() -> bool:
            return not any_phase and (self.events.phase in INTERRUPTED or (
                self.stop_reason is not None and not self.loop.streaming.armed_flight))  # fmt: skip

        while not cond():
            if not any_phase and self.events.phase in INTERRUPTED:
                raise SequenceInterruptedError()
            if not any_phase and self.stop_reason is not None and not self.loop.streaming.armed_flight:
                raise asyncio.CancelledError()
            if deadline.expired():
                raise LinkError(f"timed out waiting for {what}")
            await self.link.until(lambda: cond() or interrupted() or deadline.expired(), WAKE_S)


class Step:
    """One phase of the sequence."""

    name = ""
    timeout_s = 0.0  # [vehicle s] (Connect: wall s)

    async def run(self, ctx: Context) -> bool:
        """Until the phase is done; False: the sequence ends here."""
        raise NotImplementedError


class Connect(Step):
    name, timeout_s = "connect", CONNECT_S

    async def run(self, ctx: Context) -> bool:
        hb = await ctx.link.wait_for("HEARTBEAT", is_autopilot_heartbeat, timeout_s=self.timeout_s)
        if ctx.failsafes.dialect is None:
            ctx.adopt(hb)
        ctx.events.set_phase(Phase.CONNECTED)
        return True


class SetUp(Step):
    """Idle setpoints from now on (PX4 wants a stream before OFFBOARD, ArduPilot ignores them until GUIDED, and a
    simulator in lockstep steps with them, so that the set-up's requests and retries are in vehicle time); the
    autopilot's parameters and streams (``setup.py``); the laws built for this autopilot."""

    name, timeout_s = "set-up", SETUP_BUDGET_S

    async def run(self, ctx: Context) -> bool:
        ctx.deadline_wall = time.monotonic() + ctx.spec.readiness.timeout_s / ctx.clock.wall_scale + 5.0
        ctx.loop.streaming = Streaming.IDLE
        dialect = ctx.dialect
        setup = await set_up(ctx.link, dialect, ctx.spec, ctx.log, ctx.clock)
        ctx.report.notes += setup.notes
        for note in setup.notes:
            if note.startswith("PX4's conditional range aid"):
                ctx.log.warning("before arming: %s", note)
        ctx.loop.stick_reader = StickReader(setup.sticks) if setup.sticks is not None else None
        await ctx.wait(lambda: ctx.vehicle.status.base_mode != 0, HEARTBEAT_WAIT_S, "the vehicle's mode in HEARTBEAT")
        left = await leave_landing_mode(ctx.patient(), dialect, ctx.vehicle.status)
        if left:
            ctx.report.notes.append(left)
            ctx.log.warning("%s", left)
        ctx.report.inner_loop = {**setup.inner_params, "att_p_used": setup.inner.att_p,
                                 "rate_bandwidth_used": setup.inner.rate_bandwidth}  # fmt: skip
        climb_mode = dialect.name == "ardupilot" and not dialect.tilt_compensated_by_autopilot
        controller = Controller(
            ctx.spec, setup.hover, level_thrust=dialect.tilt_compensated_by_autopilot,
            climb_to_thrust=(lambda c: dialect.thrust_field(0.0, c)) if climb_mode else None, inner=setup.inner,
            thrust_linear=dialect.name == "ardupilot" and dialect.tilt_compensated_by_autopilot,
        )  # fmt: skip
        # ArduCopter: its throttle held at zero until its landed state leaves ON_GROUND, and (its SITL) a vehicle
        # held on the ground while its estimate creeps up and then let go at ~1.2 m/s (docs/guide/flight.md)
        held = dialect.name == "ardupilot"
        controller.arducopter_spool = held
        ctx.loop.fly_with(controller, Mission(ctx.spec.mission, controller.scaling), shape_takeoff=not climb_mode,
                          ramp_on_landed_state=held,
                          liftoff_climb_m_s=LEAP_CLIMB_M_S if held and not climb_mode else 0.0)  # fmt: skip
        ctx.vehicle.last_sample_wall = time.monotonic()
        if not ctx.loop.out.lockstep:
            ctx.loop.tick()  # the controller's first idle setpoint now (on the vehicle's clock: the next frame's)
        ctx.spawn(ctx.failsafes.watchdog(), "watchdog")
        return True


class Ready(Step):
    """Until the autopilot's own verdict (readiness.py) holds, its reasons logged as they change; the plane
    anchored at the vehicle; a second of streaming; a take-off command, when the mission waits for one."""

    name = "ready"

    async def run(self, ctx: Context) -> bool:
        self.timeout_s = ctx.spec.readiness.timeout_s
        await self._ready(ctx)
        ctx.loop.anchor()
        ctx.events.set_phase(Phase.ESTIMATE)
        t_stream = ctx.vehicle.t_s
        await ctx.wait(lambda: ctx.vehicle.t_s - t_stream >= STREAMING_S, 10.0, "a second of streaming")
        ctx.events.set_phase(Phase.STREAMING)
        if not ctx.takeoff.is_set():
            ctx.events.set_phase(Phase.WAITING_TAKEOFF)
            await ctx.wait(ctx.takeoff.is_set, TAKEOFF_COMMAND_S, "a take-off command")
            limit = time.monotonic() + AFTER_TAKEOFF_COMMAND_S / ctx.clock.wall_scale + 5.0
            ctx.deadline_wall = max(ctx.deadline_wall, limit)
        return True

    async def _ready(self, ctx: Context) -> None:
        vehicle = ctx.vehicle
        readiness = vehicle.readiness
        assert readiness is not None
        t_connect, last_reason = vehicle.t_s, ""
        while True:
            verdict = readiness.update(vehicle.t_s)
            if verdict.ready:
                break
            if verdict.reason != last_reason and not verdict.reason.startswith("settling"):
                last_reason = verdict.reason
                ctx.log.info("waiting for the vehicle: %s", verdict.reason)
                ctx.events.status(readiness=verdict.reason)
            if ctx.events.phase in INTERRUPTED:
                raise SequenceInterruptedError()
            if time.monotonic() > ctx.deadline_wall:
                said = vehicle.last_text()
                why = (last_reason or verdict.reason) + (f" (autopilot: {said})" if said else "")
                raise LinkError(f"the vehicle was not ready within {self.timeout_s:g} s: {why}")
            await ctx.link.next_message(WAKE_S)
        ctx.report.ready_after_s = vehicle.t_s - t_connect


class Offboard(Step):
    name, timeout_s = "offboard", HEARTBEAT_WAIT_S

    async def run(self, ctx: Context) -> bool:
        await consent(ctx)
        ctx.not_stopped()
        dialect = ctx.dialect
        await dialect.enter_offboard(ctx.patient())
        await ctx.wait(lambda: dialect.is_offboard(ctx.vehicle.status), self.timeout_s,
                       "the offboard mode in HEARTBEAT")  # fmt: skip
        ctx.events.set_phase(Phase.OFFBOARD)
        return True


async def consent(ctx: Context) -> None:
    """A real vehicle is armed only on purpose: ``arm`` given, or confirmed; never by default."""
    link, c = ctx.link, ctx.consent
    where = link.remote_vehicle()
    if where is None and c.confirm_loopback:
        where = f"this machine's {link.peer_host or 'loopback'} (link.confirm_arm = always)"
    if where is None or c.arm:
        if where is not None:
            ctx.report.notes.append(f"a vehicle on {where}: armed as --arm says")
        return
    if c.confirm_arm is not None and await c.confirm_arm(where):
        ctx.report.notes.append(f"a vehicle on {where}: arming confirmed on the terminal")
        return
    raise LinkError(f"the vehicle is on {where}, not this machine: a real vehicle is armed only with --arm "
                    "(or a typed confirmation on a terminal)")  # fmt: skip


class Arm(Step):
    """Arm, retried on the autopilot's refusals until the readiness deadline; armed in HEARTBEAT."""

    name, timeout_s = "arm", HEARTBEAT_WAIT_S

    async def run(self, ctx: Context) -> bool:
        k = ctx.clock.wall_scale
        said = ctx.loop.ground_wander.verdict(ctx.spec.mission.takeoff_alt_m)
        if said:  # a take-off the estimate's height cannot hold: said before arming (the flight is the user's)
            ctx.report.notes.append(said)
            ctx.events.event("height_estimate", f"before arming: {said}")
        t_refusal = ctx.vehicle.t_s
        arming_link = ctx.patient(max(5.0, (ctx.deadline_wall - time.monotonic()) * k))
        ctx.not_stopped()
        await arm_with_retries(
            arming_link, ctx.dialect, deadline_wall=ctx.deadline_wall, retry_wall_s=ctx.spec.readiness.arm_retry_s / k,
            reason=lambda: ctx.vehicle.last_text(t_refusal - 1.0), refused=ctx.report.arming_refusals.append,
            log=ctx.log,
        )  # fmt: skip
        await ctx.wait(lambda: ctx.vehicle.status.armed, self.timeout_s, "armed in HEARTBEAT")
        ctx.events.set_phase(Phase.ARMED)
        return True


class Liftoff(Step):
    """The collective ramps up until the vehicle has left the ground (``loop.ControlLoop.spool_up``)."""

    name = "liftoff"

    async def run(self, ctx: Context) -> bool:
        loop = ctx.loop
        loop.spool_up()
        ctx.events.set_phase(Phase.LIFTOFF)
        self.timeout_s = ctx.spec.takeoff.liftoff_timeout_s + 5.0
        await ctx.wait(lambda: loop.t0 is not None or bool(loop.liftoff_failed), self.timeout_s, "lift-off")
        if loop.liftoff_failed:
            ctx.report.reason = loop.liftoff_failed
            await disarm(ctx)
            loop.streaming = Streaming.OFF
            return False
        return True


class Fly(Step):
    """Under the laws until the references end (the mission's, or a landing planned in flight)."""

    name, timeout_s = "mission", TAKEOFF_COMMAND_S

    async def run(self, ctx: Context) -> bool:
        await ctx.wait(ctx.loop.mission_ended, self.timeout_s, "the end of the mission")
        return True


class Land(Step):
    """Touchdown, then the settle that confirms it (``loop.ControlLoop.settle``); a touchdown the settle refutes
    is the autopilot's LAND's to finish (the sequence ends there)."""

    name, timeout_s = "land", TOUCHDOWN_S

    async def run(self, ctx: Context) -> bool:
        loop = ctx.loop
        if loop.liftoff_failed:
            return True
        await ctx.wait(loop.touched_down, self.timeout_s, "touchdown")
        ctx.events.set_phase(Phase.TOUCHDOWN)
        if loop.settle():
            await ctx.wait(lambda: loop.refuted is not None or ctx.vehicle.status.landed_state == LANDED_ON_GROUND or
                           loop.settled_for_s() >= SETTLE_S + 0.5, 10.0, "the settle on the ground")  # fmt: skip
        if loop.refuted is not None:
            await landed_by_autopilot(ctx)
            return False
        return True


class Disarm(Step):
    name, timeout_s = "disarm", HEARTBEAT_WAIT_S

    async def run(self, ctx: Context) -> bool:
        ctx.loop.streaming = Streaming.IDLE
        t_td = ctx.vehicle.t_s
        await ctx.wait(lambda: ctx.vehicle.t_s - t_td >= IDLE_AFTER_TOUCHDOWN_S, 10.0, "idle after touchdown")
        await disarm(ctx)
        ctx.loop.streaming = Streaming.OFF
        return True


SEQUENCE: Sequence[type[Step]] = (Connect, SetUp, Ready, Offboard, Arm, Liftoff, Fly, Land, Disarm)


async def run_sequence(ctx: Context, steps: Sequence[type[Step]] = SEQUENCE) -> None:
    for step in steps:
        if not await step().run(ctx):
            return


async def landed_by_autopilot(ctx: Context) -> None:
    """After a refuted touchdown: the autopilot's LAND lands and disarms; how far it still went down (on the
    estimate, whose offset does not change in those seconds) is how far above the ground the estimate said
    'on the ground'."""
    loop, vehicle = ctx.loop, ctx.vehicle
    assert loop.refuted is not None
    await ctx.wait(lambda: vehicle.status.landed_state == LANDED_ON_GROUND or not vehicle.status.armed,
                   AUTOPILOT_LANDING_S, "the autopilot's landing", any_phase=True)  # fmt: skip
    pos, frame = vehicle.pos, loop.frame
    loop.refuted_drop_m = max(0.0, loop.refuted[1] - frame.up_m(pos.down_m)) if frame and pos else 0.0
    await ctx.wait(lambda: not vehicle.status.armed, AUTOPILOT_LANDING_S, "disarmed by the autopilot after its landing",
                   any_phase=True)  # fmt: skip
    ctx.events.set_phase(Phase.DISARMED)


async def disarm(ctx: Context) -> None:
    """Disarm on the ground. An autopilot that refuses ("not landed": its land detector disagrees with the
    touchdown seen here) is never forced — a forced disarm of a vehicle still in the air drops it: the
    setpoints stop, its LAND mode takes it down, and its own land detector disarms it."""
    link, vehicle = ctx.patient(10.0), ctx.vehicle
    try:
        await ctx.dialect.disarm(link)
    except CommandRejectedError as exc:
        said = vehicle.last_text()
        note = (f"the autopilot refused to disarm (MAV_RESULT {exc.result}{': ' + said if said else ''}): "
                "its LAND mode lands and disarms the vehicle")  # fmt: skip
        ctx.log.warning("%s", note)
        ctx.report.notes.append(note)
        ctx.loop.streaming = Streaming.OFF
        await ctx.dialect.land(link)
        await ctx.wait(lambda: not vehicle.status.armed, AUTOPILOT_LANDING_S, "disarmed by the autopilot after its "
                       "landing")  # fmt: skip
        ctx.events.set_phase(Phase.DISARMED)
        return
    await ctx.wait(lambda: not vehicle.status.armed, HEARTBEAT_WAIT_S, "disarmed in HEARTBEAT")
    ctx.events.set_phase(Phase.DISARMED)
    deadline = time.monotonic() + LAND_DETECTOR_S / ctx.clock.wall_scale
    while vehicle.status.landed_state != LANDED_ON_GROUND and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
