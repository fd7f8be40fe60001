"""The failsafes as one unit: what stops the control loop (a stale link, a lost autopilot, a mode change, a fence,
a second stream claiming to be the autopilot, a controller that raised) and what the autopilot is then asked for
(its LAND, or its hold). After a failsafe the vehicle is the autopilot's: nothing here flies it."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Coroutine
from typing import Any

from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.events import FlightEvents
from pvtol_mav.offboard.loop import ControlLoop
from pvtol_mav.offboard.report import Failsafe, Report
from pvtol_mav.offboard.setpoint import Setpoint
from pvtol_mav.offboard.setup import patient
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import INTERRUPTED, Phase, Streaming
from pvtol_mav.offboard.vehicle import Vehicle

WATCHDOG_PERIOD_S = 0.02
FROZEN_S = 0.1  # the watchdog's own sleep this much late: the process itself was frozen
LAND_TRIES = 3
COMMAND_WAIT_S = 10.0  # [vehicle s] for the autopilot's answer to LAND or hold

Spawn = Callable[[Coroutine[Any, Any, None], str], "asyncio.Task[None]"]


class Failsafes:
    def __init__(self, link: LinkBase, spec: FlightSpec, clock: FlightClock, vehicle: Vehicle, loop: ControlLoop,
                 report: Report, events: FlightEvents, log: logging.Logger, spawn: Spawn) -> None:  # fmt: skip
        self.link = link
        self.spec = spec
        self.clock = clock
        self.vehicle = vehicle
        self.loop = loop
        self.report = report
        self.events = events
        self.log = log
        self._spawn = spawn
        self.dialect: Dialect | None = None  # the autopilot's, once adopted
        self.hold_task: asyncio.Task[None] | None = None
        self.spoof: str | None = None  # why a second stream is believed to claim to be the autopilot
        self._alarms_before = len(link.alarms)  # a long-lived link's alarms of earlier flights are not this one's
        loop.trip = self.trip
        loop.on_refuted = self._land_after_refuted

    def _land_after_refuted(self) -> None:
        self._spawn(self.command_land(), "land-after-refuted-touchdown")

    def trip(self, kind: str, detail: str, land: bool) -> None:
        """Stop producing setpoints at once; ``land``: command the autopilot's LAND.

        The autopilot keeps flying the last setpoint until its own loss timeout (PX4: COM_OF_LOSS_T, 1 s). So that
        this is not a strong climb or a hard bank the law happened to ask for, one last level setpoint at the hover
        thrust goes out first (not after a mode change: the vehicle is no longer ours); on the vehicle's clock as
        the frame's answer, after the LAND command (``output.SetpointOut.last_word``)."""
        loop, t = self.loop, self.vehicle.t_s
        neutral = None
        if loop.streaming in (Streaming.LAW, Streaming.SETTLE) and kind != "mode_change" and \
                loop.controller is not None and self.vehicle.att is not None:  # fmt: skip
            neutral = self._neutral(loop, self.vehicle.att.yaw_rad)
        if neutral is not None:
            loop.out.last_word(neutral)
        loop.streaming = Streaming.OFF
        self.report.failsafes.append(Failsafe(kind, t, detail))
        self.log.warning("failsafe %s at t=%.2fs: %s%s", kind, t, detail, "; commanding LAND" if land else "")
        if self.events.observer is not None:
            self.events.observer.event("failsafe", f"{kind}: {detail}")
            self.events.observer.status(failsafe=kind)
        if land and self.dialect is not None:
            self._spawn(self.command_land(), "failsafe-land")
        self.events.set_phase(Phase.FAILSAFE)

    def _neutral(self, loop: ControlLoop, yaw_rad: float) -> Setpoint | None:
        assert loop.controller is not None
        try:
            return loop.controller.neutral_at(yaw_rad)
        except Exception:  # the controller may be what failed; silence is then the answer
            self.log.exception("no neutral setpoint")
            return None

    async def command_land(self) -> None:
        assert self.dialect is not None
        for _ in range(LAND_TRIES):
            try:
                await self.dialect.land(patient(self.link, self.clock, self.log, COMMAND_WAIT_S))
                return
            except (LinkError, CommandRejectedError) as exc:
                self.log.warning("LAND command: %s", exc)
                await asyncio.sleep(0.2)

    def hold(self, name: str = "hold") -> None:
        """Ask for the autopilot's hold mode (once for the flight)."""
        if self.dialect is not None and self.hold_task is None:
            self.hold_task = self._spawn(self._hold(), name)

    async def _hold(self) -> None:
        assert self.dialect is not None
        try:
            await self.dialect.hold(patient(self.link, self.clock, self.log, COMMAND_WAIT_S))
        except (LinkError, CommandRejectedError) as exc:
            self.report.notes.append(f"the autopilot's hold mode: {exc}")

    # ---- what the receive path watches ----------------------------------------------------------------------
    def check_spoof(self) -> None:
        """A second stream claims to be the autopilot (link/guard.py, vehicle.py): what it says may be what the
        law flies on, so the law stops. In the air the autopilot lands or holds (``failsafe.on_spoof``) on its own
        estimate; on the ground the flight ends before arming."""
        if self.spoof is not None:
            return
        alarms = self.link.alarms
        why = alarms[-1] if len(alarms) > self._alarms_before else self.vehicle.conflict
        if not why:
            return
        self.spoof = why
        self.report.notes.append(f"spoofing: {why}")
        if self.events.phase in INTERRUPTED:
            return
        armed = self.vehicle.status.armed
        hold = self.spec.failsafe.on_spoof == "hold" and armed
        self.trip("spoofed_stream", why + ("; the autopilot's hold" if hold else ""), armed and not hold)
        if hold:
            self.hold("spoof-hold")

    def mode_seen(self) -> None:
        """A HEARTBEAT whose mode changed: the pilot or a ground station took the vehicle, yield at once."""
        d = self.dialect
        if self.loop.streaming.armed_flight and d is not None and not d.is_offboard(self.vehicle.status):
            self.trip("mode_change", f"mode is now {d.mode_name(self.vehicle.status)}", False)

    def position_seen(self) -> None:
        """On the vehicle's clock, telemetry is stale when consecutive samples are further apart than the timeout."""
        timeout = self.spec.failsafe.telemetry_timeout_s
        if self.clock.vehicle_clock and self.loop.streaming.armed_flight and self.vehicle.last_gap_s > timeout:
            self.trip("telemetry_stale", f"no LOCAL_POSITION_NED for {self.vehicle.last_gap_s:.2f} s", True)

    async def watchdog(self) -> None:
        fs, silence = self.spec.failsafe, self.clock.silence_s
        t_prev, nap = time.monotonic(), WATCHDOG_PERIOD_S
        while True:
            await asyncio.sleep(nap)
            now = time.monotonic()
            frozen = now - t_prev > nap + FROZEN_S
            t_prev = now
            # asleep until the first instant a timeout could expire (each sample moves it on), never longer than a
            # second nor shorter than the period: a stale stream is seen as soon as it is stale, at a few wake-ups a
            # second rather than one a period
            first = min(self.vehicle.last_sample_wall + silence(fs.telemetry_timeout_s),
                        self.vehicle.last_heard_wall + silence(fs.heartbeat_timeout_s))  # fmt: skip
            nap = min(max(first - now, WATCHDOG_PERIOD_S), 1.0)
            if frozen:
                # this process did not run for a while (on a loaded machine every process stalls together): what
                # the autopilot sent meanwhile is waiting in the socket, so the receive path runs before staleness
                # is judged
                continue
            # in flight only: before take-off a missing estimate is the sequence's business (it times out)
            flying = self.loop.streaming.armed_flight
            if flying and now - self.vehicle.last_sample_wall > silence(fs.telemetry_timeout_s):
                self.trip("telemetry_stale", f"no LOCAL_POSITION_NED for {fs.telemetry_timeout_s:g} s", True)
            if flying and now - self.vehicle.last_heard_wall > silence(fs.heartbeat_timeout_s):
                self.trip("heartbeat_lost", f"nothing from the autopilot for {fs.heartbeat_timeout_s:g} s", False)
