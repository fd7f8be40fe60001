"""The SITL's main loop: physics at a fixed rate, the autopilot emulator, sensors, faults, MAVLink endpoints, and
the clock (real time, speed-up, lockstep)."""

from __future__ import annotations

import heapq
import logging
import math
import random
import select
import time
from dataclasses import dataclass, field, replace
from typing import Any

from pvtol_mav.link.px4_events import MSG_ID_REQUEST_EVENT, request_event
from sitl.autopilot.ardupilot import ARDUPILOT_INNER_LOOP, ArduPilotAutopilot, ardupilot_params
from sitl.autopilot.base import ACCEPTED, DENIED, LANDED_ON_GROUND, UNSUPPORTED, Autopilot
from sitl.autopilot.px4 import Px4Autopilot, px4_attitude_lag, px4_params, px4_sih_inner_loop
from sitl.boot import BootTimeline
from sitl.commands import autopilot_version, handle_command, handle_param, handle_set_mode
from sitl.faults import Faults, LinkShaper, Wind
from sitl.inner_loop import InnerLoop, InnerLoopParams
from sitl.link import Endpoint
from sitl.plants.base import Plant, RigidState
from sitl.px4_events import EventSender
from sitl.sensors import PRESETS, SensorModel, Sensors
from sitl.telemetry import (
    ARDUPILOT_EXTRA,
    ARDUPILOT_HOME,
    DEFAULT_INTERVALS,
    EKF_FLAGS,
    PX4_EXTRA,
    PX4_HOME,
    build,
)

log = logging.getLogger(__name__)

PX4_DEFAULT_URLS = ("udpout://127.0.0.1:14540", "udpout://127.0.0.1:14550")
# ArduPilot's SITL (libraries/AP_HAL_SITL): SERIAL0 "tcp:0:wait", SERIAL1 "tcp:2", SERIAL2 "tcp:3", each TCP port
# the base port plus that number; the base port 5760, or 5760 + 10 * instance (-I) when --base-port is not given
ARDUPILOT_BASE_PORT = 5760
ARDUPILOT_SERIAL_OFFSETS = (0, 2, 3)  # SERIAL0 (the primary: the clock waits for its connection), SERIAL1, SERIAL2


def ardupilot_urls(base_port: int = ARDUPILOT_BASE_PORT) -> tuple[str, ...]:
    """The ArduPilot flavour's default endpoints: SERIAL0, SERIAL1 and SERIAL2 on TCP, as ArduPilot's SITL serves."""
    return tuple(f"tcpin://127.0.0.1:{base_port + k}" for k in ARDUPILOT_SERIAL_OFFSETS)


ARDUPILOT_DEFAULT_URLS = ardupilot_urls()
PLANTS = ("quad", "pvtol", "jsbsim")
AUTOPILOTS = ("px4", "ardupilot")
REOFFER_S = 0.2  # [wall s] lockstep, before the first setpoint: the t = 0 telemetry is sent again this often
UNRELEASED_S = 1.0  # [sim s] lockstep: input is read at least this often when no frames are made
MAV_TYPE_GCS = 6
GCS_TIMEOUT_S = 3.0  # a ground station whose HEARTBEAT stops is gone after this (telemetry_status, 3 s in PX4)


@dataclass(frozen=True)
class SitlConfig:
    """Everything a SITL run needs; validated when built."""

    plant: str = "quad"
    autopilot: str = "px4"
    mavlink: tuple[str, ...] = ()
    speedup: float = 1.0  # 0 = as fast as possible
    lockstep: bool = False
    lockstep_timeout_s: float = 0.25  # wall time; then free-run until setpoints resume
    lockstep_free_start: float = 0.0  # > 0: run free at this speed-up from t = 0 to the first setpoint (0: wait)
    seed: int = 0
    physics_hz: float = 500.0
    sensors: SensorModel = field(default_factory=lambda: PRESETS["mocap"])
    faults: Faults = field(default_factory=Faults)
    sysid: int = 1
    # the boot's end [sim s]: estimator converged, GPS in use (sitl.boot); None: the real SITL's timeline (ArduPilot
    # 41 s, PX4 34.3 s), 0: fast-forwarded, ready at once
    boot_s: float | None = None
    real_quad: bool = True  # the quad plant: the flavour's real SITL model's numbers (False: a generic 1.5 kg quad)
    signing_key: bytes | None = None
    pvtol_eps_m: float = 0.0
    ground_release_m_s: float = 0.0  # quad: ArduPilot SITL's ground, held until this upward speed (QuadParams)
    # PX4: say everything in STATUSTEXT on every link, no EVENT (as the flavour did before it spoke PX4 v1.15's
    # events: sitl.px4_events)
    px4_statustext: bool = False
    # PX4 on SIH: EKF2's attitude reaches the attitude loop 0, 1 or 2 steps after its sample, as the real SIH's does
    # in one boot or another (sitl.autopilot.px4 PX4_ATTITUDE_LAG); None: drawn from the seed
    px4_attitude_lag: int | None = None
    # ArduPilot with its default endpoints: SERIAL0's TCP port (None: 5760 + 10 * instance, as ArduPilot's
    # --base-port and -I); SERIAL1 and SERIAL2 on base + 2 and + 3
    base_port: int | None = None
    instance: int = 0

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)}; got {self.plant!r}")
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}; got {self.autopilot!r}")
        if not (math.isfinite(self.speedup) and self.speedup >= 0):
            raise ValueError(f"speedup must be >= 0 (0: as fast as possible), got {self.speedup!r}")
        if not 50.0 <= self.physics_hz <= 5000.0:
            raise ValueError(f"physics_hz must be in [50, 5000], got {self.physics_hz!r}")
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid must be in [1, 255], got {self.sysid!r}")
        if not (math.isfinite(self.ground_release_m_s) and 0.0 <= self.ground_release_m_s <= 10.0):
            raise ValueError(f"ground_release_m_s must be in [0, 10], got {self.ground_release_m_s!r}")
        if self.boot_s is not None and not (math.isfinite(self.boot_s) and self.boot_s >= 0):
            raise ValueError(f"boot_s must be >= 0 (0: fast-forward) or None (the real timeline), got {self.boot_s!r}")
        if self.px4_attitude_lag not in (None, 0, 1, 2):
            raise ValueError(
                f"px4_attitude_lag must be 0, 1, 2 or None (drawn from the seed), got {self.px4_attitude_lag!r}"
            )
        if not (math.isfinite(self.lockstep_timeout_s) and 0.01 <= self.lockstep_timeout_s <= 60.0):
            raise ValueError(f"lockstep_timeout_s must be in [0.01, 60], got {self.lockstep_timeout_s!r}")
        if not 0 <= self.instance <= 5000:
            raise ValueError(f"instance (-I) must be in 0..5000, got {self.instance!r}")
        top = 65535 - ARDUPILOT_SERIAL_OFFSETS[-1]
        if not 1 <= self.serial0_port <= top:
            raise ValueError(f"the base port (SERIAL0's, --base-port / 5760 + 10 * -I) must be in 1..{top} (SERIAL2 "
                             f"is on base + 3), got {self.serial0_port}")  # fmt: skip

    @property
    def serial0_port(self) -> int:
        """ArduPilot: SERIAL0's TCP port, ``base_port`` or 5760 + 10 * ``instance``."""
        return self.base_port if self.base_port is not None else ARDUPILOT_BASE_PORT + 10 * self.instance

    @property
    def waits_for_serial0(self) -> bool:
        """ArduPilot on its default endpoints: the clock starts when SERIAL0 has a connection ("tcp:0:wait")."""
        return self.autopilot == "ardupilot" and not self.mavlink

    @property
    def urls(self) -> tuple[str, ...]:
        if self.mavlink:
            return self.mavlink
        return PX4_DEFAULT_URLS if self.autopilot == "px4" else ardupilot_urls(self.serial0_port)


def make_plant(name: str, eps_m: float = 0.0, thrust_linear: bool = False, quad: str = "generic",
               ground_release_m_s: float = 0.0) -> Plant:  # fmt: skip
    """The plant ``name``. ``thrust_linear``: the motor outputs are linearised so that the collective is a thrust
    fraction (ArduPilot's MOT_THST_EXPO on these ideal motors); otherwise it is PX4's raw command. ``quad``: the
    quad's numbers, ``"ardupilot"`` or ``"px4"`` from that real SITL's model (``sitl.plants.quad``), or the
    ``"generic"`` 1.5 kg quad. ``ground_release_m_s``: the quad's ground holds it until that upward speed
    (ArduPilot SITL's leap)."""
    fac = 1.0 if thrust_linear else 0.0
    if name == "quad":
        from sitl.plants.quad import ARDUPILOT_QUAD, PX4_SIH_QUAD, QuadParams, QuadPlant

        models = {"ardupilot": ARDUPILOT_QUAD, "px4": PX4_SIH_QUAD, "generic": QuadParams()}
        if quad not in models:
            raise ValueError(f"quad must be one of {', '.join(models)}; got {quad!r}")
        return QuadPlant(replace(models[quad], thr_mdl_fac=fac, ground_release_m_s=ground_release_m_s))
    if name == "pvtol":
        from sitl.plants.pvtol import PvtolParams, PvtolPlant

        return PvtolPlant(PvtolParams(eps_m=eps_m, thr_mdl_fac=fac))
    from sitl.plants.jsbsim_f450 import JsbsimF450

    return JsbsimF450()


def make_autopilot(flavour: str, hover: float, sysid: int, boot: BootTimeline | None = None,
                   px4_events: bool = True) -> Autopilot:  # fmt: skip
    if flavour == "px4":
        ap = Px4Autopilot(px4_params(hover), hover, sysid=sysid, boot=boot)
        if px4_events:
            ap.px4_events = EventSender(ap.frames)
        return ap
    return ArduPilotAutopilot(ardupilot_params(hover), hover, sysid=sysid, boot=boot)


class Sitl:
    """A simulated vehicle speaking MAVLink. ``run()`` until ``stop()`` or a duration; ``step()`` for tests."""

    def __init__(self, cfg: SitlConfig, plant: Plant | None = None) -> None:
        self.cfg = cfg
        self.flavour = cfg.autopilot
        self.sysid = cfg.sysid
        self.rng = random.Random(cfg.seed)
        quad = cfg.autopilot if cfg.real_quad else "generic"
        self.plant = (
            plant
            if plant is not None
            else make_plant(cfg.plant, cfg.pvtol_eps_m, cfg.autopilot == "ardupilot", quad, cfg.ground_release_m_s)
        )
        hover = self.plant.hover_collective()
        self.boot = BootTimeline(cfg.autopilot, cfg.boot_s)
        self.autopilot = make_autopilot(cfg.autopilot, hover, cfg.sysid, self.boot, not cfg.px4_statustext)
        # PX4 with events sends STATUSTEXT only where a ground station is heard (a HEARTBEAT of MAV_TYPE_GCS
        # within GCS_TIMEOUT_S: mavlink_main is_gcs_connected); endpoint index -> when
        self._gcs_heard: dict[int, float] | None = {} if getattr(self.autopilot, "px4_events", None) else None
        # the inner loop: the real autopilot's default gains on the real SITL's quad, else a generic tuning
        real = cfg.real_quad and cfg.plant == "quad"
        self.px4_attitude_lag = px4_attitude_lag(cfg.seed) if cfg.px4_attitude_lag is None else cfg.px4_attitude_lag
        self.inner = InnerLoop(
            (px4_sih_inner_loop(self.px4_attitude_lag) if cfg.autopilot == "px4" else ARDUPILOT_INNER_LOOP)
            if real
            else InnerLoopParams()
        )
        self.sensors = Sensors(cfg.sensors, random.Random(cfg.seed + 1), f"{cfg.seed}/attitude")
        self._held_seen = cfg.sensors.held_seen > 0.0 and cfg.ground_release_m_s > 0.0 and cfg.plant == "quad"
        self.wind = Wind(cfg.faults.wind, random.Random(cfg.seed + 2))
        self.uplink = LinkShaper(cfg.faults.uplink, f"{cfg.seed}/uplink")
        self.downlink = LinkShaper(cfg.faults.downlink, f"{cfg.seed}/downlink")
        self.home = PX4_HOME if cfg.autopilot == "px4" else ARDUPILOT_HOME
        self.dt_s = 1.0 / cfg.physics_hz
        self.t_s = 0.0
        self.steps = 0
        self.endpoints: list[Endpoint] = []
        self._routes: dict[tuple[int, int], Endpoint] = {}  # (system, component) -> the endpoint it was heard on
        self.counters: dict[str, int] = {}
        intervals = dict(DEFAULT_INTERVALS)
        intervals.update(ARDUPILOT_EXTRA if cfg.autopilot == "ardupilot" else PX4_EXTRA)
        self.intervals = intervals
        self.next_due = dict.fromkeys(intervals, 0.0)
        # (release_t, seq, bytes, endpoint, the frame's time_boot_ms or -1 for any other message)
        self._outq: list[tuple[float, int, bytes, int, int]] = []
        self._inq: list[tuple[float, int, Any, int]] = []
        self._seq = 0
        self._history: list[tuple[float, RigidState]] = []  # for sensor latency
        self._collective = 0.0
        self.extent = [0.0, 0.0, 0.0]  # max |north|, |east| and height [m] of the true state
        self._next_telemetry = 0.0
        self._running = False
        self._wall0 = 0.0
        self._sim0 = 0.0
        # lockstep starts engaged: the simulation waits for the controller's first setpoint before it starts
        self._lockstep_engaged = cfg.lockstep and not cfg.lockstep_free_start > 0
        self._started = not self._lockstep_engaged
        self._ever_engaged = False
        self._setpoint_since_frame = False
        # lockstep, one answer per frame: a state frame (LOCAL_POSITION_NED) that reached the controller is
        # answered by a setpoint stamped (time_boot_ms) with its time or later; until then nothing more goes out
        # and the physics waits. A frame the downlink lost or still delays cannot be answered: no wait for it.
        self._frame_ms = -1  # the newest frame released to the controller
        self._answered_ms = -1  # the newest vehicle time a setpoint was stamped with
        self._awaiting_answer = False
        self._unanswered = False  # lockstep: the stretch just stepped made a frame the downlink lost
        self._frames_lost = 0
        self._offering = False  # lockstep, before the first setpoint: the t = 0 telemetry is going out
        self._controller_eps: set[int] = set()  # the endpoints setpoints came from (frames to others: no answer)
        self._pilot_script = sorted(cfg.faults.pilot_mode_switch)
        self._last_mode_logged = ""

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def open(self) -> None:
        for url in self.cfg.urls:
            self.endpoints.append(Endpoint(url, self.sysid, 1, self.cfg.signing_key))
            log.info("MAVLink endpoint %s", url)

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
        self.endpoints.clear()

    def stop(self) -> None:
        self._running = False

    def count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    # ---- the loop ------------------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        """Run until ``stop()`` (from a signal handler or another thread) or ``duration_s`` of simulated time."""
        if not self.endpoints:
            self.open()
        self._running = True
        if self.cfg.waits_for_serial0 and self.t_s == 0.0:
            self._wait_for_serial0()
        self._wall0, self._sim0 = time.monotonic(), self.t_s
        end = math.inf if duration_s is None else self.t_s + duration_s
        try:
            if not self._started:
                self._wait_for_first_setpoint()
            while self._running and self.t_s < end:
                self.receive()
                if self.cfg.lockstep:
                    if self._lockstep_engaged:
                        self._wait_for_setpoint()
                    # frames the downlink lost cannot be answered: that time passes at the speed-up, as it would
                    # for a vehicle (flat out only with speed-up 0)
                    self._step_frame()
                else:
                    self.step()
                self.pace()
        finally:
            self._running = False

    def _step_frame(self) -> None:
        """Lockstep: the steps up to the next state frame (LOCAL_POSITION_NED), with nothing read from the wire in
        between: a frame's inputs are everything received up to and including the setpoint that answered the one
        before (what came still takes the uplink's latency, in simulated time). The stretch ends where a frame
        reaches the controller (then its answer is waited for) or where one is made that the downlink loses or
        still delays (then input is read, and a lost frame's time passes at the speed-up)."""
        self._setpoint_since_frame = False
        t0, lost = self.t_s, self._frames_lost
        while self._running:
            due = self.next_due.get("LOCAL_POSITION_NED", math.inf)
            self.step()
            if not self._lockstep_engaged:
                return  # free-running (the controller stopped): one step at a time, input between steps
            made = self.t_s >= due and self.intervals.get("LOCAL_POSITION_NED", 0) > 0
            if self._awaiting_answer or made or self.t_s - t0 >= UNRELEASED_S:
                break
        self._unanswered = self._frames_lost > lost

    def _wait_for_serial0(self) -> None:
        """ArduPilot's SITL on its default ports: nothing runs until SERIAL0 (the first endpoint) has a connection
        (its "Waiting for connection ...."); what comes on the others meanwhile is read and answered at t = 0."""
        if self.endpoints[0].connected:
            return
        log.warning("waiting for a connection on %s (SERIAL0; SERIAL1, SERIAL2: %s)", self.endpoints[0].url,
                    ", ".join(ep.url for ep in self.endpoints[1:]))  # fmt: skip
        while self._running and not self.endpoints[0].connected:
            self._select(0.05)
            self.receive()
        log.info("SERIAL0 connected")

    def _wait_for_first_setpoint(self) -> None:
        """Lockstep start: offer the t = 0 telemetry (again every ``REOFFER_S`` of wall time) until a setpoint
        arrives; the clock stands at 0 meanwhile (``_offer``)."""
        log.info("lockstep: waiting for the controller's first setpoint")
        sensors = self.sensors.snapshot()
        self._offer()
        last = time.monotonic()
        while self._running and not self._setpoint_since_frame:
            self._select(0.05)
            self.receive()
            if self._setpoint_since_frame:
                break
            if time.monotonic() - last >= REOFFER_S:
                # the same offer again: the sensors' draws as the first time, so that how many offers a controller
                # needed leaves the flight as it was
                self.sensors.restore(sensors)
                self.next_due = dict.fromkeys(self.next_due, 0.0)
                self._next_telemetry = 0.0
                self._offer()
                last = time.monotonic()
        self._started = True

    def _offer(self) -> None:
        """Lockstep, at t = 0: the telemetry that falls due (whole, without the link's faults), and the replies
        to what came since the last offer.
        Requests are handled as they arrive (no latency; the loss applies), their replies wait for the next offer
        or the start: a controller that answers at once finds them after its first setpoint, whatever the
        scheduling, and a client that waits for them before it streams gets them at the next offer."""
        self._offering = True
        try:
            self._awaiting_answer = False  # what the last offer held back goes out first
            self.flush()
            self.telemetry()
            self.flush()
        finally:
            self._offering = False

    def pace(self) -> None:
        """Sleep so that simulated time runs ``speedup`` times wall time (not in lockstep or with speedup 0); in a
        lockstep run's free start, ``lockstep_free_start`` times."""
        speedup = self.cfg.speedup
        if self.cfg.lockstep and not self._ever_engaged and self.cfg.lockstep_free_start > 0:
            speedup = self.cfg.lockstep_free_start
        if self.cfg.lockstep and self._lockstep_engaged and not (self._unanswered and speedup > 0):
            self._wall0, self._sim0 = time.monotonic(), self.t_s  # paced from here if it has to be
            return
        if speedup <= 0:
            return
        target = self._wall0 + (self.t_s - self._sim0) / speedup
        delay = target - time.monotonic()
        if delay > 0.0005:
            self._select(min(delay, 0.05))
        elif delay < -0.5:  # too slow to keep up: do not try to catch up a backlog
            self._wall0, self._sim0 = time.monotonic(), self.t_s

    def _select(self, timeout_s: float) -> None:
        fds = [fd for fd in (ep.fileno() for ep in self.endpoints) if fd is not None]
        if fds:
            try:
                select.select(fds, [], [], timeout_s)
            except (OSError, ValueError):
                time.sleep(timeout_s)
        else:
            time.sleep(timeout_s)

    def _wait_for_setpoint(self) -> None:
        deadline = time.monotonic() + self.cfg.lockstep_timeout_s
        while self._awaiting_answer and self._running:
            left = deadline - time.monotonic()
            if left <= 0:
                self._lockstep_engaged = False  # the controller stopped: free-run (its failsafe must act)
                self._wall0, self._sim0 = time.monotonic(), self.t_s  # paced from now, not from the start
                self.count("lockstep_timeouts")
                log.info(
                    "t=%.2fs lockstep: no setpoint within %.2fs, running free", self.t_s, self.cfg.lockstep_timeout_s
                )
                return
            self._select(min(left, 0.01))
            self.receive()

    def step(self) -> None:
        """One physics step, the autopilot's logic, and telemetry that falls due."""
        ap, plant = self.autopilot, self.plant
        now = self.t_s
        while self._pilot_script and self._pilot_script[0][0] <= now:
            _, mode = self._pilot_script.pop(0)
            ap.set_mode(mode, now, plant.state, "pilot mode switch")
        ap.tick(now, plant.state)
        if self.sensors.att_wanders:
            self.sensors.step(self.dt_s)
        # the autopilot's controllers fly on its estimate (the sensor model's attitude bias and wander, a held
        # vehicle's climb)
        est = self.sensors.attitude_estimate(plant.state)
        sp = ap.setpoint(self.dt_s, now, est)
        act = self.inner.update(self.dt_s, est, sp, ap.armed)
        self._collective = act.collective
        plant.step(self.dt_s, act, self.wind.at(now))
        if self._held_seen:  # the estimate's view of a vehicle the ground holds (SensorModel.held_seen)
            self.sensors.ground_held(self.dt_s, plant.held_up_m_s)  # type: ignore[attr-defined]
        self.steps += 1
        self.t_s = self.steps * self.dt_s
        n, e, d = plant.state.pos_ned_m
        ext = self.extent
        if abs(n) > ext[0]:
            ext[0] = abs(n)
        if abs(e) > ext[1]:
            ext[1] = abs(e)
        if -d > ext[2]:
            ext[2] = -d
        lat = self.cfg.sensors.latency_s
        if lat > 0.0:
            self._history.append((self.t_s, _copy(plant.state)))
            while len(self._history) > 1 and self._history[1][0] <= self.t_s - lat:
                self._history.pop(0)
        if self.t_s >= self._next_telemetry or self.autopilot.statustext or self.autopilot.frames:
            self.telemetry()
        if self._inq:
            self._handle_due()  # received at the last frame: applied at the end of the uplink's latency
        if self._outq:
            self.flush()

    # ---- telemetry -----------------------------------------------------------------------------------------
    def measured_state(self) -> RigidState:
        """The state as the sensors report it, ``latency_s`` old, plus the boot's dead-reckoning drift."""
        s = self.sensors.measure(self._history[0][1] if self._history else self.plant.state, self.t_s)
        if self.boot.done(self.t_s):
            return s
        off = self.boot.position_offset(self.t_s)
        if off == (0.0, 0.0, 0.0):
            return s
        pos = (s.pos_ned_m[0] + off[0], s.pos_ned_m[1] + off[1], s.pos_ned_m[2] + off[2])
        return RigidState(pos, s.vel_ned_m_s, s.q, s.rates_frd_rad_s, s.on_ground, s.accel_ned_m_s2)

    def position_valid(self) -> bool:
        t = self.t_s
        if any(s <= t < s + d for s, d in self.cfg.faults.sensor_dropouts):
            return False
        return self.autopilot.has_position(t)

    def _extra(self, names: list[str]) -> dict[str, Any]:
        """What the messages ``names`` need beyond the state: whether the estimate is valid, the estimator's flags
        (the boot's; the aligning ones in a sensor dropout), the collective, and, for SYS_STATUS only (its arming
        check is not free), the pre-arm verdict (its MAV_SYS_STATUS_PREARM_CHECK health bit, as both autopilots
        set it)."""
        valid = self.position_valid()
        flags = self.boot.stage(self.t_s).flags
        if not valid and self.autopilot.has_position(self.t_s):
            flags = EKF_FLAGS[self.flavour][1]
        extra: dict[str, Any] = {"position_valid": valid, "collective": self._collective, "estimator_flags": flags}
        if "SYS_STATUS" in names:
            ap = self.autopilot
            extra["prearm_ok"] = ap.armed or ap.check_arm(self.t_s) is None
        return extra

    def telemetry(self) -> None:
        if not self.endpoints:
            return
        # the state frame last of what falls due together: in lockstep a frame is the end of what the controller
        # is sent before its answer
        due = sorted((n for n, t in self.next_due.items() if t <= self.t_s and self.intervals[n] > 0),
                     key=lambda n: n == "LOCAL_POSITION_NED")  # fmt: skip
        if not due:
            self._drain_statustext()
            self._update_next_telemetry()
            return
        s = self.measured_state()
        extra = self._extra(due)
        for name in due:
            self.next_due[name] = self.t_s + self.intervals[name] - 1e-9
            self._broadcast(name, s, extra)
            if name == "LOCAL_POSITION_NED":
                self._setpoint_since_frame = False
        self._drain_statustext()
        self._update_next_telemetry()

    def _update_next_telemetry(self) -> None:
        self._next_telemetry = min((t for n, t in self.next_due.items() if self.intervals[n] > 0), default=math.inf)

    def _broadcast(self, name: str, s: RigidState, extra: dict[str, Any]) -> None:
        for i, ep in enumerate(self.endpoints):
            msg = build(name, ep.mav, s, self.autopilot, self.t_s, self.home, extra)
            if msg is not None:
                self._queue(ep.pack(msg), i, name, int(self.t_s * 1000) if name == "LOCAL_POSITION_NED" else -1)

    def _drain_statustext(self) -> None:
        """What the autopilot says: STATUSTEXT (PX4 with events: to ground stations only), and its other messages
        (PX4's EVENTs, CURRENT_EVENT_SEQUENCE) to every link."""
        ap, gcs = self.autopilot, self._gcs_heard
        while ap.statustext:
            severity, text = ap.statustext.popleft()
            for i, ep in enumerate(self.endpoints):
                if gcs is None or self.t_s - gcs.get(i, -math.inf) <= GCS_TIMEOUT_S:
                    self._queue(ep.pack(ep.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50])),
                                i, "STATUSTEXT")  # fmt: skip
        sender = getattr(ap, "px4_events", None)
        if sender is not None:
            sender.current_sequence(self.t_s)
        while ap.frames:
            frame = ap.frames.popleft()
            for i, ep in enumerate(self.endpoints):
                self._queue(ep.pack(frame), i, frame.get_type())
        self.flush()

    def _queue(self, buf: bytes, index: int, kind: str, frame_ms: int = -1) -> None:
        # the faults' draws by endpoint and kind; what a lockstep start sends at t = 0 (the replies, offered
        # again and again as often as the wall clock says) from a stream of its own, and without latency: the
        # clock stands
        stream = f"{index}/{kind}" if self._started else f"{index}/{kind}/t0"
        # the t = 0 telemetry is offered whole: the link's faults act from the start (and the controller knows
        # the offer is complete when its frame comes)
        release = self.t_s if self._offering else self.downlink.release_time(self.t_s, stream)
        if release is None:
            self.count("tx_dropped_by_fault")
            self._frames_lost += frame_ms >= 0 and self._to_controller(index)
            return
        self._seq += 1
        heapq.heappush(self._outq, (release if self._started else self.t_s, self._seq, buf, index, frame_ms))

    def flush(self) -> None:
        """Send what is due. Lockstep: at t = 0 only when offering; after a frame that reached the controller,
        nothing until its answer (``receive``)."""
        if self.cfg.lockstep and ((not self._started and not self._offering) or self._holding()):
            return
        now = self.t_s
        while self._outq and self._outq[0][0] <= now:
            _, _, buf, index, frame_ms = heapq.heappop(self._outq)
            if index >= len(self.endpoints):
                continue
            self.endpoints[index].send_bytes(buf)
            if frame_ms >= 0 and self._to_controller(index):
                self._frame_ms = max(self._frame_ms, frame_ms)
                self._awaiting_answer = self._frame_ms > self._answered_ms
                if self._holding():
                    return

    def _to_controller(self, index: int) -> bool:
        """Endpoint ``index`` carries the controller's link (every endpoint until a setpoint has come)."""
        return not self._controller_eps or index in self._controller_eps

    def _holding(self) -> bool:
        return self._awaiting_answer and self._lockstep_engaged

    def send(self, msg: Any, ep: Endpoint) -> None:
        """Reply on the endpoint a request came from (through the downlink faults)."""
        self._queue(ep.pack(msg), self.endpoints.index(ep), msg.get_type())
        self.flush()

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        name = _message_name(msg_id)
        if name is None or (name not in self.intervals and name not in DEFAULT_INTERVALS):
            return UNSUPPORTED
        if interval_us == -1:
            self.intervals[name] = 0.0
        elif interval_us == 0:
            self.intervals[name] = DEFAULT_INTERVALS.get(name, 1.0)
        elif interval_us > 0:
            self.intervals[name] = max(interval_us / 1e6, self.dt_s)
        else:
            return DENIED
        self.next_due[name] = self.t_s
        self._next_telemetry = self.t_s
        log.info("t=%.2fs interval of %s set to %.4fs", self.t_s, name, self.intervals[name])
        return ACCEPTED

    def send_now(self, msg_id: int, ep: Endpoint) -> int:
        if msg_id == 148:
            self.send(autopilot_version(self, ep.mav), ep)
            return ACCEPTED
        name = _message_name(msg_id)
        if name is None or (name not in DEFAULT_INTERVALS and name not in self.intervals):
            return UNSUPPORTED
        msg = build(name, ep.mav, self.measured_state(), self.autopilot, self.t_s, self.home, self._extra([name]))
        if msg is None:
            return DENIED
        self.send(msg, ep)
        return ACCEPTED

    def on_param_changed(self, name: str) -> None:
        value = self.autopilot.params[name]
        log.info("t=%.2fs parameter %s = %g", self.t_s, name, value)
        params = getattr(self.plant, "params", None)
        if name == "THR_MDL_FAC" and params is not None and hasattr(params, "thr_mdl_fac"):
            self.plant.params = replace(params, thr_mdl_fac=value)  # type: ignore[attr-defined]

    # ---- input ---------------------------------------------------------------------------------------------
    def receive(self) -> None:
        for i, ep in enumerate(self.endpoints):
            for msg in ep.poll():
                kind = msg.get_type()
                if (kind == "SET_ATTITUDE_TARGET" and msg.target_system in (0, self.sysid)) or \
                        (kind == "SYSTEM_TIME" and i in self._controller_eps):  # fmt: skip
                    self._answer(msg, i)
                release = self.uplink.release_time(self.t_s, f"{i}/{kind}")
                if release is None:
                    self.count("rx_dropped_by_fault")
                    continue
                self._seq += 1
                heapq.heappush(self._inq, (release if self._started else self.t_s, self._seq, msg, i))
        self._handle_due()
        if self._outq and not self._holding():
            self.flush()  # what the answer released

    def _answer(self, msg: Any, index: int) -> None:
        """For lockstep, a setpoint for us answers frames as it arrives, before the uplink's faults (lost or
        delayed, the controller has spoken), and even one this mode rejects (ArduPilot before GUIDED): the frames
        up to its stamp (``time_boot_ms``, the vehicle time it answers). A controller with nothing to fly (its
        failsafe has acted) answers with SYSTEM_TIME, stamped alike: the simulation steps on in lockstep and the
        autopilot's own offboard-loss failsafe acts in simulated time. A stamp older than the frame waited for
        answers an earlier one; a client that does not stamp in vehicle time (a time still to come) answers
        whatever it has been sent."""
        self._setpoint_since_frame = True
        self._controller_eps.add(index)
        stamp = int(msg.time_boot_ms)
        if stamp <= int(self.t_s * 1000) + 1:
            self._answered_ms = max(self._answered_ms, stamp)
        else:
            self._answered_ms = max(self._answered_ms, self._frame_ms)
        self._awaiting_answer = self._frame_ms > self._answered_ms
        if self.cfg.lockstep:
            self._lockstep_engaged = self._ever_engaged = True

    def _handle_due(self) -> None:
        now = self.t_s
        while self._inq and self._inq[0][0] <= now:
            _, _, msg, i = heapq.heappop(self._inq)
            if i < len(self.endpoints):
                try:
                    self.handle(msg, self.endpoints[i])
                except Exception:  # a handler bug must not take the vehicle down; it is counted
                    self.count("rx_handler_errors")
                    log.exception("error handling %s", msg.get_type())

    def _route(self, msg: Any, ep: Endpoint) -> bool:
        """MAVLink routing between the endpoints, as the autopilots do between their links (a ground station on
        one, a companion computer on another): each source is learnt on the endpoint it came from; a message
        addressed to a system/component learnt elsewhere goes there, a broadcast (no target, or target 0) to all
        the other endpoints. True when the message is (also) for this vehicle's autopilot."""
        self._routes[(msg.get_srcSystem(), msg.get_srcComponent())] = ep
        if len(self.endpoints) < 2:
            return True
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        ours = ts in (0, self.sysid) and tc in (0, 1)
        if ours and ts == self.sysid and tc == 1:
            return True
        buf = bytes(msg.get_msgbuf())
        routed = False
        for j, other in enumerate(self.endpoints):
            if other is ep:
                continue
            seen = [k for k, e in self._routes.items() if e is other]
            if ts == 0 or any(k[0] == ts and tc in (0, k[1]) for k in seen):
                self.count("routed")
                self._queue(buf, j, msg.get_type())
                routed = True
        if not ours and not routed:
            self.count("rx_wrong_target")  # for no one this vehicle knows: dropped, as the autopilots do
        return ours

    def handle(self, msg: Any, ep: Endpoint) -> None:
        kind = msg.get_type()
        self.count(f"rx_{kind}")
        if not self._route(msg, ep):
            return
        ap = self.autopilot
        if kind == "SET_ATTITUDE_TARGET":
            ap.accept_attitude_target(msg, self.plant.state, self.t_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            handle_command(self, ep, msg)
        elif kind == "SET_MODE":
            handle_set_mode(self, msg)
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            handle_param(self, ep, msg)
        elif kind == "MANUAL_CONTROL":
            self._manual_control(msg)
        elif kind == "RC_CHANNELS_OVERRIDE":
            self._rc_override(msg)
        elif kind == "HEARTBEAT" and msg.type == MAV_TYPE_GCS and self._gcs_heard is not None:
            self._gcs_heard[self.endpoints.index(ep)] = self.t_s
        elif kind == f"UNKNOWN_{MSG_ID_REQUEST_EVENT}":
            self._request_event(msg, ep)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            now_ns = int(self.t_s * 1e9)
            self.send(ep.mav.timesync_encode(now_ns, msg.ts1, msg.get_srcSystem(), msg.get_srcComponent()), ep)
        self._drain_statustext()

    def _request_event(self, msg: Any, ep: Endpoint) -> None:
        """PX4's REQUEST_EVENT (pymavlink's dialect lacks it): the events asked for, or RESPONSE_EVENT_ERROR."""
        sender = getattr(self.autopilot, "px4_events", None)
        req = request_event(msg)
        if sender is None or req is None or req[3] not in (0, self.sysid):
            return
        for frame in sender.answer(req[0], req[1], req[2]):
            self.send(frame, ep)

    def _manual_control(self, msg: Any) -> None:
        if msg.target not in (0, self.sysid):
            self.count("rx_wrong_target")
            return
        vals = (msg.x, msg.y, msg.z, msg.r)
        if not all(-1000 <= v <= 1000 for v in vals):
            self.count("rx_out_of_range")
            return
        self.autopilot.manual_control(msg.x, msg.y, msg.z, msg.r, self.t_s)

    def _rc_override(self, msg: Any) -> None:
        """The channels as MAVLink says (ArduPilot's GCS_MAVLINK::handle_rc_channels_override): 1-8 UINT16_MAX
        ignored, 0 released; 9-18 0 and UINT16_MAX ignored, UINT16_MAX - 1 released; a pulse outside
        800-2200 us ignored; the flavour reads the sticks from them (sitl.autopilot.rc)."""
        if msg.target_system not in (0, self.sysid):
            self.count("rx_wrong_target")
            return
        channels: dict[int, int | None] = {}
        for n in range(1, 19):
            us = int(getattr(msg, f"chan{n}_raw", 0))
            if (n <= 8 and us == 0) or (n > 8 and us == 65534):
                channels[n] = None
            elif 800 <= us <= 2200:
                channels[n] = us
        self.autopilot.rc_override(channels, self.t_s)

    # ---- introspection for tests and logs ------------------------------------------------------------------
    def landed(self) -> bool:
        return self.autopilot.landed_state == LANDED_ON_GROUND

    def summary(self) -> dict[str, Any]:
        """The truth at the end of a run: for campaigns and logs."""
        ap = self.autopilot
        return {
            "t_s": self.t_s,
            "armed": ap.armed,
            "landed": self.landed(),
            "mode": ap.mode,
            "max_abs_north_m": self.extent[0],
            "max_abs_east_m": self.extent[1],
            "max_up_m": self.extent[2],
            "failsafes": [e.text for e in ap.events if e.kind == "failsafe"],
            "counters": self.all_counters(),
        }

    def all_counters(self) -> dict[str, int]:
        out = dict(self.counters)
        for k, v in self.autopilot.counters.items():
            out[f"autopilot_{k}"] = v
        for ep in self.endpoints:
            for k, v in ep.counters.items():
                out[f"link_{k}"] = out.get(f"link_{k}", 0) + v
        out["uplink_dropped"] = self.uplink.dropped
        out["downlink_dropped"] = self.downlink.dropped
        return out


def _copy(s: RigidState) -> RigidState:
    return RigidState(s.pos_ned_m, s.vel_ned_m_s, s.q, s.rates_frd_rad_s, s.on_ground, s.accel_ned_m_s2)


_NAMES: dict[int, str] = {}


def _message_name(msg_id: int) -> str | None:
    if not _NAMES:
        from pymavlink.dialects.v20 import ardupilotmega as d

        for mid, cls in d.mavlink_map.items():
            _NAMES[mid] = cls.msgname
    return _NAMES.get(msg_id)
