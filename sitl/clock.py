"""The SITL's clock: lockstep's state (one answer per released frame) and the pacing of simulated against wall
time."""

from __future__ import annotations

from typing import Protocol


class WallClock(Protocol):
    """The wall clock the pacing reads and sleeps on (the ``time`` module, or a test's stand-in)."""

    def monotonic(self) -> float: ...

    def sleep(self, seconds: float, /) -> None: ...


class Lockstep:
    """Lockstep's state, one answer per frame: a state frame (LOCAL_POSITION_NED) that reached the controller is
    answered by a setpoint stamped (time_boot_ms) with its time or later; until then nothing more goes out and the
    physics waits. A frame the downlink lost or still delays cannot be answered: no wait for it. ``enabled``
    False: the same bookkeeping, never holding anything back."""

    def __init__(self, enabled: bool, free_start: float) -> None:
        self.enabled = enabled
        # lockstep starts engaged: the simulation waits for the controller's first setpoint before it starts
        self.engaged = enabled and not free_start > 0
        self.started = not self.engaged
        self.ever_engaged = False
        self.setpoint_since_frame = False
        self.frame_ms = -1  # the newest frame released to the controller
        self.answered_ms = -1  # the newest vehicle time a setpoint was stamped with
        self.awaiting_answer = False
        self.unanswered = False  # the stretch just stepped made a frame the downlink lost
        self.frames_lost = 0
        self.offering = False  # before the first setpoint: the t = 0 telemetry is going out
        self.controller_eps: set[int] = set()  # the endpoints setpoints came from (frames to others: no answer)

    def holding(self) -> bool:
        """A frame that reached the controller waits for its answer: nothing more goes out, the physics waits."""
        return self.awaiting_answer and self.engaged

    def gates_output(self) -> bool:
        """Nothing is sent now: at t = 0 only when offering; after a frame that reached the controller, nothing
        until its answer."""
        return self.enabled and ((not self.started and not self.offering) or self.holding())

    def to_controller(self, index: int) -> bool:
        """Endpoint ``index`` carries the controller's link (every endpoint until a setpoint has come)."""
        return not self.controller_eps or index in self.controller_eps

    def frame_sent(self, frame_ms: int) -> None:
        """A state frame stamped ``frame_ms`` went out to the controller."""
        self.frame_ms = max(self.frame_ms, frame_ms)
        self.awaiting_answer = self.frame_ms > self.answered_ms

    def answer(self, stamp_ms: int, index: int, now_s: float) -> None:
        """A setpoint (or SYSTEM_TIME) stamped ``stamp_ms`` came on endpoint ``index``: the frames up to its stamp
        are answered. A stamp older than the frame waited for answers an earlier one; a client that does not stamp
        in vehicle time (a time still to come) answers whatever it has been sent."""
        self.setpoint_since_frame = True
        self.controller_eps.add(index)
        if stamp_ms <= int(now_s * 1000) + 1:
            self.answered_ms = max(self.answered_ms, stamp_ms)
        else:
            self.answered_ms = max(self.answered_ms, self.frame_ms)
        self.awaiting_answer = self.frame_ms > self.answered_ms
        if self.enabled:
            self.engaged = self.ever_engaged = True


class Pacer:
    """Simulated time at ``speedup`` times wall time (0: as fast as possible), from an origin ``restart`` sets."""

    def __init__(self, speedup: float, free_start: float, wall: WallClock) -> None:
        self.speedup = speedup
        self.free_start = free_start  # a lockstep run's free start: this speed-up until lockstep engages
        self.wall = wall
        self.wall0 = 0.0
        self.sim0 = 0.0

    def restart(self, t_s: float) -> None:
        """Paced from here: wall time now is simulated time ``t_s``."""
        self.wall0, self.sim0 = self.wall.monotonic(), t_s

    def delay(self, t_s: float, lockstep: Lockstep) -> float:
        """How long to wait [wall s] before simulated time ``t_s`` (0: go on)."""
        speedup = self.speedup
        if lockstep.enabled and not lockstep.ever_engaged and self.free_start > 0:
            speedup = self.free_start
        if lockstep.enabled and lockstep.engaged and not (lockstep.unanswered and speedup > 0):
            self.restart(t_s)  # paced from here if it has to be
            return 0.0
        if speedup <= 0:
            return 0.0
        target = self.wall0 + (t_s - self.sim0) / speedup
        delay = target - self.wall.monotonic()
        if delay > 0.0005:
            return min(delay, 0.05)
        if delay < -0.5:  # too slow to keep up: do not try to catch up a backlog
            self.restart(t_s)
        return 0.0
