"""The SITL's loop: physics steps against the clock, in real time, at a speed-up, flat out, or in lockstep with
the controller (one answer per released frame: ``sitl.clock.Lockstep``)."""

from __future__ import annotations

import logging
import math
from typing import Protocol

from pvtol_mav.link.collector import Collector
from sitl.clock import Lockstep, Pacer
from sitl.routing import Router
from sitl.sensors import Sensors
from sitl.streams import LOCAL_POSITION_NED, Streams

log = logging.getLogger(__name__)

REOFFER_S = 0.2  # [wall s] lockstep, before the first setpoint: the t = 0 telemetry is sent again this often
UNRELEASED_S = 1.0  # [sim s] lockstep: input is read at least this often when no frames are made


class Vehicle(Protocol):
    """What the loop drives (``sitl.runner.Sitl``): its time, a physics step, reading its input."""

    @property
    def t_s(self) -> float: ...

    def step(self) -> None: ...

    def receive(self) -> None: ...

    def count(self, key: str) -> None: ...


class Loop:
    """Runs ``vehicle`` until ``running`` is cleared or a duration. ``lockstep_timeout_s``: the wall time a frame's
    answer is waited for before the simulation runs free (until setpoints resume)."""

    def __init__(self, vehicle: Vehicle, lockstep: Lockstep, pacer: Pacer, router: Router, streams: Streams,
                 sensors: Sensors, lockstep_timeout_s: float) -> None:  # fmt: skip
        self.vehicle = vehicle
        self.lockstep = lockstep
        self.pacer = pacer
        self.router = router
        self.streams = streams
        self.sensors = sensors
        self.lockstep_timeout_s = lockstep_timeout_s
        self.running = False
        self.collector = Collector()  # the garbage collector's pauses after a step's telemetry, not before it

    def run(self, duration_s: float | None, waits_for_serial0: bool) -> None:
        """Run until ``running`` is cleared (from a signal handler or another thread) or ``duration_s`` of simulated
        time. ``waits_for_serial0``: nothing runs until the first endpoint has a connection."""
        v, ls = self.vehicle, self.lockstep
        self.running = True
        if waits_for_serial0 and v.t_s == 0.0:
            self._wait_for_serial0()
        self.pacer.restart(v.t_s)
        end = math.inf if duration_s is None else v.t_s + duration_s
        try:
            if not ls.started:
                self._wait_for_first_setpoint()
            while self.running and v.t_s < end:
                v.receive()
                if ls.enabled:
                    if ls.engaged:
                        self._wait_for_setpoint()
                    # frames the downlink lost cannot be answered: that time passes at the speed-up, as it would
                    # for a vehicle (flat out only with speed-up 0)
                    self._step_frame()
                else:
                    v.step()
                self.collector.after_send()
                self.pace()
        finally:
            self.running = False
            self.collector.release()

    def _step_frame(self) -> None:
        """Lockstep: the steps up to the next state frame (LOCAL_POSITION_NED), with nothing read from the wire in
        between: a frame's inputs are everything received up to and including the setpoint that answered the one
        before (what came still takes the uplink's latency, in simulated time). The stretch ends where a frame
        reaches the controller (then its answer is waited for) or where one is made that the downlink loses or
        still delays (then input is read, and a lost frame's time passes at the speed-up)."""
        v, ls, streams = self.vehicle, self.lockstep, self.streams
        ls.setpoint_since_frame = False
        t0, lost = v.t_s, ls.frames_lost
        while self.running:
            due = streams.next_due.get(LOCAL_POSITION_NED, math.inf)
            v.step()
            if not ls.engaged:
                return  # free-running (the controller stopped): one step at a time, input between steps
            made = v.t_s >= due and streams.intervals.get(LOCAL_POSITION_NED, 0) > 0
            if ls.awaiting_answer or made or v.t_s - t0 >= UNRELEASED_S:
                break
        ls.unanswered = ls.frames_lost > lost

    def _wait_for_serial0(self) -> None:
        """ArduPilot's SITL on its default ports: nothing runs until SERIAL0 (the first endpoint) has a connection
        (its "Waiting for connection ...."); what comes on the others meanwhile is read and answered at t = 0."""
        eps = self.router.endpoints
        if eps[0].connected:
            return
        log.warning("waiting for a connection on %s (SERIAL0; SERIAL1, SERIAL2: %s)", eps[0].url,
                    ", ".join(ep.url for ep in eps[1:]))  # fmt: skip
        while self.running and not eps[0].connected:
            self.router.select(0.05)
            self.vehicle.receive()
        log.info("SERIAL0 connected")

    def _wait_for_first_setpoint(self) -> None:
        """Lockstep start: offer the t = 0 telemetry (again every ``REOFFER_S`` of wall time) until a setpoint
        arrives; the clock stands at 0 meanwhile (``_offer``)."""
        log.info("lockstep: waiting for the controller's first setpoint")
        ls, wall = self.lockstep, self.pacer.wall
        sensors = self.sensors.snapshot()
        self._offer()
        last = wall.monotonic()
        while self.running and not ls.setpoint_since_frame:
            self.router.select(0.05)
            self.vehicle.receive()
            if ls.setpoint_since_frame:
                break
            if wall.monotonic() - last >= REOFFER_S:
                # the same offer again: the sensors' draws as the first time, so that how many offers a controller
                # needed leaves the flight as it was
                self.sensors.restore(sensors)
                self.streams.restart()
                self._offer()
                last = wall.monotonic()
        ls.started = True

    def _offer(self) -> None:
        """Lockstep, at t = 0: the telemetry that falls due (whole, without the link's faults), and the replies
        to what came since the last offer.
        Requests are handled as they arrive (no latency; the loss applies), their replies wait for the next offer
        or the start: a controller that answers at once finds them after its first setpoint, whatever the
        scheduling, and a client that waits for them before it streams gets them at the next offer."""
        ls = self.lockstep
        ls.offering = True
        try:
            ls.awaiting_answer = False  # what the last offer held back goes out first
            self.router.flush()
            self.streams.telemetry()
            self.router.flush()
        finally:
            ls.offering = False

    def pace(self) -> None:
        """Sleep so that simulated time runs ``speedup`` times wall time (not in lockstep or with speedup 0); in a
        lockstep run's free start, ``lockstep_free_start`` times."""
        delay = self.pacer.delay(self.vehicle.t_s, self.lockstep)
        if delay > 0.0:
            self.router.select(delay)

    def _wait_for_setpoint(self) -> None:
        v, ls, wall = self.vehicle, self.lockstep, self.pacer.wall
        deadline = wall.monotonic() + self.lockstep_timeout_s
        while ls.awaiting_answer and self.running:
            left = deadline - wall.monotonic()
            if left <= 0:
                ls.engaged = False  # the controller stopped: free-run (its failsafe must act)
                self.pacer.restart(v.t_s)  # paced from now, not from the start
                v.count("lockstep_timeouts")
                log.info("t=%.2fs lockstep: no setpoint within %.2fs, running free", v.t_s, self.lockstep_timeout_s)
                return
            self.router.select(min(left, 0.01))
            v.receive()
