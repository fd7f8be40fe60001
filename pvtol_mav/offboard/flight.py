"""The flight: connect, wait until the autopilot says the vehicle is fit to fly, stream, enter offboard, arm, lift
off, take off, hover, follow the trajectory, land, disarm — and the failsafes around it.

The flight is made of parts, each its own module: what the vehicle is (``vehicle.py``: samples, readiness,
resets), the control loop (``loop.py``: the synchronous tick, run in the link's receive callback on each
LOCAL_POSITION_NED, and what it streams), the setpoints' way out and the lockstep answers (``output.py``), the
failsafes (``failsafes.py``), the sequence as phases (``sequence.py``, ``endings.py``) and the report
(``outcome.py``). This module wires them together, hands each message to them and takes the operator's commands.
Logging goes to a sink the caller provides (a queue to a writer thread), never to the disk from here.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import dialect_for
from pvtol_mav.link.guard import is_autopilot_heartbeat
from pvtol_mav.link.messages import HEARTBEAT, TIMESYNC, Heartbeat, Message
from pvtol_mav.link.px4_events import event_catalog
from pvtol_mav.link.samples import AttitudeSample, PositionSample, VehicleStatus
from pvtol_mav.offboard import endings, outcome
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.controller import Controller
from pvtol_mav.offboard.events import FlightEvents, Progress, Sink
from pvtol_mav.offboard.failsafes import Failsafes
from pvtol_mav.offboard.hooks import FlightObserver
from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.loop import ControlLoop
from pvtol_mav.offboard.readiness import Readiness
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.schedule import GainScheduler, schedule_for
from pvtol_mav.offboard.sequence import Consent, Context, SequenceInterruptedError, run_sequence
from pvtol_mav.offboard.setpoint import SetpointError
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import ENDED, Phase, Streaming
from pvtol_mav.offboard.vehicle import Vehicle

HEARTBEAT_PERIOD_S = 1.0
TIMESYNC_PERIOD_S = 0.5  # a TIMESYNC request this often once the autopilot is known: the link's round trip
CANCEL_AGAIN_S = 0.05


class Flight:
    def __init__(
        self,
        link: LinkBase,
        spec: FlightSpec,
        *,
        autopilot: str = "auto",
        sink: Sink | None = None,
        progress: Progress | None = None,
        observer: FlightObserver | None = None,
        logger: logging.Logger | None = None,
        heartbeats: bool = True,
        arm: bool = False,
        confirm_arm: Callable[[str], Awaitable[bool]] | None = None,
        confirm_loopback: bool = False,
    ) -> None:
        """``arm``: arm a vehicle that is not on this machine (a serial line, a non-loopback address) — a real
        one; without it, ``confirm_arm(where)`` is asked (a typed confirmation on a terminal), else it is refused.
        A vehicle on loopback (a SITL beside the service) is armed as always, unless ``confirm_loopback`` (a
        router on this machine stands between the service and a real vehicle). ``heartbeats``: False when a
        long-running service sends them for the whole link."""
        self.link = link
        self.spec = spec
        self.autopilot_choice = autopilot
        self.log = logger or logging.getLogger(__name__)
        self._own_heartbeats = heartbeats
        self.report = Report()
        self.clock = FlightClock(spec.time_scale, spec.vehicle_clock, lambda: self.vehicle.t_s)
        catalog = event_catalog(spec.readiness.px4_events) if spec.readiness.px4_events else None
        self.vehicle = Vehicle(self.clock.plausible_scale, spec.failsafe.reset_jump_m, self.log, catalog,
                               spec.control.range_height_m)  # fmt: skip
        self.events = FlightEvents(self.report, lambda: self.vehicle.t_s, self.log, progress=progress, sink=sink,
                                   observer=observer)  # fmt: skip
        self.linkstats = LinkStats()  # the round trip, the telemetry's loss and jitter (linkstats.py)
        self.loop = ControlLoop(link, spec, self.vehicle, self.report, self.events, self.log, self.linkstats)
        self._tasks: list[asyncio.Task[Any]] = []
        self.failsafes = Failsafes(link, spec, self.clock, self.vehicle, self.loop, self.report, self.events,
                                   self.log, self._spawn)  # fmt: skip
        self._next_sync_s = 0.0  # vehicle clock: the next TIMESYNC request [vehicle s]
        if spec.control.scheduled:  # the gains for the link measured (schedule.py)
            self.loop.schedule = GainScheduler(schedule_for(spec.control), self.linkstats, self.events, self.report)
        self.ctx = Context(link, spec, self.clock, self.vehicle, self.loop, self.events, self.report, self.failsafes,
                           self.log, self._adopt, self._spawn, Consent(arm, confirm_arm, confirm_loopback))  # fmt: skip
        if spec.mission.autostart:
            self.ctx.takeoff.set()
        self._stops = 0
        self._seq_task: asyncio.Future[None] | None = None

    # what the flight is doing, for its callers
    @property
    def phase(self) -> Phase:
        return self.events.phase

    @property
    def streaming(self) -> Streaming:
        return self.loop.streaming

    @property
    def controller(self) -> Controller | None:
        return self.loop.controller

    @property
    def status(self) -> VehicleStatus:
        return self.vehicle.status

    @property
    def pos(self) -> PositionSample | None:
        return self.vehicle.pos

    @property
    def att(self) -> AttitudeSample | None:
        return self.vehicle.att

    def _spawn(self, coro: Any, name: str) -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.append(task)
        return task

    # ---- the receive path -----------------------------------------------------------------------------------
    def on_message(self, msg: Message) -> None:
        self.failsafes.check_spoof()
        if self.failsafes.dialect is None and is_autopilot_heartbeat(msg):
            self._adopt(HEARTBEAT.cast(msg))  # at once: what follows it in the same read is the vehicle's too
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        sync = TIMESYNC.of(msg)
        if sync is not None and sync.tc1 != 0 and source == self.vehicle.target:
            self.linkstats.reply(sync.ts1, time.monotonic(), self.vehicle.t_s if self.pos else math.nan)
        seen = self.vehicle.on_message(msg)
        self.report.rejected_samples = self.vehicle.rejected
        loop = self.loop
        if seen is None:
            if source == self.vehicle.target:
                loop.out.unused_frame(msg)
            return
        if seen.kind in ("heartbeat", "mode"):
            dialect = self.failsafes.dialect
            if seen.kind == "mode" and dialect is not None:
                self.events.status(connected=True, armed=self.status.armed, mode=dialect.mode_name(self.status))
            self.failsafes.mode_seen()
        elif seen.kind == "rc":
            if seen.msg is not None:
                loop.sticks(seen.msg)
        elif seen.kind == "attitude":
            if loop.response is not None and self.vehicle.att is not None:
                loop.response.attitude(self.vehicle.att.t_boot_s, self.vehicle.att.roll_rad)
            # before a position estimate, attitude paces the idle stream (on the vehicle's clock, until the first
            # position sample: from then on a simulator in lockstep is answered for each of its frames, once)
            if loop.frame is None and (not loop.out.lockstep or self.pos is None):
                loop.out.sample()
        elif seen.kind == "position":
            if seen.reset is not None:
                loop.on_reset(seen.reset)
            if self.pos is not None:
                self.linkstats.position(self.pos.t_boot_s, time.monotonic())
                if self.spec.vehicle_clock and self.pos.t_boot_s >= self._next_sync_s:
                    self._next_sync_s = self.pos.t_boot_s + TIMESYNC_PERIOD_S
                    self._timesync()
            self.failsafes.position_seen()
            loop.out.sample()

    def _adopt(self, hb: Heartbeat) -> None:
        """The autopilot whose HEARTBEAT came first: its system, its dialect, its messages from now on."""
        self.link.target_system = hb.get_srcSystem()
        dialect = dialect_for(hb.autopilot if self.autopilot_choice == "auto" else self.autopilot_choice)
        self.failsafes.dialect = dialect
        self.link.bytewise_ints = dialect.bytewise_ints
        rs = self.spec.readiness
        readiness = Readiness(dialect.estimator_message, rs.settle_s, rs.require_prearm, rs.require_estimator)
        self.vehicle.attach(self.link.target_system, self.link.target_component, readiness)
        self.report.autopilot = dialect.name

    # ---- commands from outside (signals, MQTT) --------------------------------------------------------------
    def request_land(self, reason: str = "requested") -> None:
        """Land from where the vehicle is (``loop.ControlLoop.request_land``)."""
        self.loop.request_land(reason)

    def set_target(self, lateral_m: float | None, altitude_m: float | None) -> str | None:
        """A new lateral position and/or altitude (``loop.ControlLoop.set_target``): None when accepted."""
        return self.loop.set_target(lateral_m, altitude_m)

    def takeoff(self) -> str | None:
        """Start the mission when it waits for a take-off command (``mission.autostart = false``)."""
        if self.ctx.takeoff.is_set():
            return "the mission has already started (or takes off by itself)"
        self.ctx.takeoff.set()
        return None

    def has_ended(self) -> bool:
        """Nothing more to command: stopped, after a failsafe or an abort, or disarmed."""
        return self.phase in ENDED

    def request_stop(self, reason: str) -> str:
        """The operator's stop (a signal), obeyed at every phase; returns what was done. Before arming the flight
        ends at once (the sequence is cancelled wherever it waits, whatever the clock: nothing arms afterwards, and
        an arming already asked for is undone). Armed under the laws: land from where the vehicle is, then disarm.
        A second stop in the air: the autopilot's hold."""
        self._stops += 1
        if self.loop.t0 is not None and self.streaming is Streaming.IDLE:
            return "land"  # down already (touchdown, the disarm under way): the flight ends by itself
        if self.streaming.armed_flight:
            if self._stops > 1:
                self.abort_to_hold()
                return "hold"
            self.request_land(reason)
            return "land"
        if self.ctx.stop_reason is None:
            self.ctx.stop_reason = reason
            self.log.warning("stop %s in phase %s: the flight ends before arming", reason, self.phase)
        self._cancel_sequence()
        return "stop"

    def abort_to_hold(self) -> None:
        """Stop streaming and hand the vehicle to the autopilot's hold mode."""
        self.loop.streaming = Streaming.OFF
        self.report.notes.append("aborted to the autopilot's hold mode")
        self.failsafes.hold()
        self.events.set_phase(Phase.ABORTED)
        if not self.status.armed:
            self.ctx.stop_reason = self.ctx.stop_reason or "on an abort"
            self._cancel_sequence()

    def _cancel_sequence(self) -> None:
        """Cancel the sequence wherever it waits, again every 50 ms until it has ended: asyncio's ``wait_for``
        (Python 3.11) drops a cancellation that comes as its answer does, which on a busy link is often."""
        task = self._seq_task
        if task is not None and not task.done():
            task.cancel()
            asyncio.get_running_loop().call_later(CANCEL_AGAIN_S, self._cancel_sequence)

    # ---- the flight -----------------------------------------------------------------------------------------
    async def _heartbeats(self) -> None:
        while True:
            self.link.heartbeat()
            await asyncio.sleep(HEARTBEAT_PERIOD_S)

    async def _timesyncs(self) -> None:
        """TIMESYNC requests once the autopilot is known: the link's round trip (linkstats.py)."""
        while not self.spec.vehicle_clock:  # on the vehicle's clock: paced by the position samples instead
            await asyncio.sleep(TIMESYNC_PERIOD_S)
            self._timesync()

    def _timesync(self) -> None:
        if self.failsafes.dialect is not None:
            vehicle_s = self.vehicle.t_s if self.pos else math.nan
            self.link.send(self.link.mav.timesync_encode(0, self.linkstats.request(time.monotonic(), vehicle_s)))

    async def run(self) -> Report:
        unsubscribe = self.link.subscribe(self.on_message)
        if self._own_heartbeats:
            self._spawn(self._heartbeats(), "heartbeat")
        self._spawn(self._timesyncs(), "timesync")
        self._seq_task = asyncio.ensure_future(run_sequence(self.ctx))
        try:
            await self._seq_task
        except asyncio.CancelledError:
            if self.ctx.stop_reason is None:
                raise
            await endings.stopped_before_arming(self.ctx)
        except SequenceInterruptedError:
            await endings.after_failsafe(self.ctx)
        except (LinkError, CommandRejectedError) as exc:
            self.report.reason = str(exc)
            self.log.error("flight stopped: %s", exc)
        finally:
            self.loop.streaming = Streaming.OFF
            self.loop.out.collector.release()
            for t in self._tasks:
                t.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            unsubscribe()
        return outcome.complete(self.report, self.spec, self.loop, self.status, self.linkstats, self.link.counters)


__all__ = ["Flight", "SetpointError"]
