"""The SITL: physics at a fixed rate, the autopilot emulator, sensors, faults, and the parts it is made of: the
loop and clock (``sitl.loop``, ``sitl.clock``: real time, speed-up, lockstep), the endpoints and routing
(``sitl.routing``), the estimate (``sitl.estimate``), the telemetry streams (``sitl.streams``) and the command
handler (``sitl.commands``)."""

from __future__ import annotations

import logging
import random
import time
from dataclasses import replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from pvtol_mav.link.px4_events import MSG_ID_REQUEST_EVENT
from sitl.autopilot.ardupilot_tuning import ARDUPILOT_INNER_LOOP
from sitl.autopilot.px4 import px4_attitude_lag, px4_sih_inner_loop
from sitl.autopilot.vocabulary import LANDED_ON_GROUND
from sitl.boot import BootTimeline
from sitl.clock import Lockstep, Pacer
from sitl.commands import CommandHandler
from sitl.config import (
    ARDUPILOT_BASE_PORT,
    ARDUPILOT_DEFAULT_URLS,
    ARDUPILOT_SERIAL_OFFSETS,
    AUTOPILOTS,
    PLANTS,
    PX4_DEFAULT_URLS,
    SitlConfig,
    ardupilot_urls,
    make_autopilot,
    make_plant,
    with_hover,
)
from sitl.estimate import Estimate
from sitl.faults import LinkShaper, Wind
from sitl.inner_loop import InnerLoop, InnerLoopParams
from sitl.link import Endpoint
from sitl.loop import Loop
from sitl.plants.base import Plant, RigidState
from sitl.routing import GCS_TIMEOUT_S, Router
from sitl.sensors import Sensors
from sitl.streams import Streams
from sitl.telemetry import ARDUPILOT_HOME, PX4_HOME

log = logging.getLogger(__name__)


__all__ = ["ARDUPILOT_BASE_PORT", "ARDUPILOT_DEFAULT_URLS", "ARDUPILOT_SERIAL_OFFSETS", "AUTOPILOTS", "GCS_TIMEOUT_S",
           "PLANTS", "PX4_DEFAULT_URLS", "Sitl", "SitlConfig", "ardupilot_urls", "make_autopilot", "make_plant"]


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
        if cfg.hover_thrust is not None:
            self.plant = with_hover(self.plant, cfg.hover_thrust)
        hover = self.plant.hover_collective()
        self.boot = BootTimeline(cfg.autopilot, cfg.boot_s)
        self.autopilot = make_autopilot(cfg.autopilot, hover, cfg.sysid, self.boot, not cfg.px4_statustext,
                                        cfg.sensors.range_aid_above_m > 0)  # fmt: skip
        for name, value in cfg.params:
            if not self.autopilot.params.set(name, value):
                raise ValueError(f"--param {name}={value:g}: no such parameter of the {cfg.autopilot} flavour, or out "
                                 "of its range")  # fmt: skip
        # the inner loop: the real autopilot's default gains on the real SITL's quad, else a generic tuning
        real = cfg.real_quad and cfg.plant == "quad"
        self.px4_attitude_lag = px4_attitude_lag(cfg.seed) if cfg.px4_attitude_lag is None else cfg.px4_attitude_lag
        self.inner = InnerLoop(
            (px4_sih_inner_loop(self.px4_attitude_lag) if cfg.autopilot == "px4" else ARDUPILOT_INNER_LOOP)
            if real
            else InnerLoopParams()
        )
        if cfg.inner_att_p is not None:  # a user's identified roll response (pvtol-mav tune --from-log)
            p = self.inner.params
            self.inner = InnerLoop(replace(p, att_p=(cfg.inner_att_p, cfg.inner_att_p, p.att_p[2])))
        self.sensors = Sensors(cfg.sensors, random.Random(cfg.seed + 1), f"{cfg.seed}/attitude")
        self._held_seen = cfg.sensors.held_seen > 0.0 and cfg.ground_release_m_s > 0.0 and cfg.plant == "quad"
        self.wind = Wind(cfg.faults.wind, random.Random(cfg.seed + 2))
        self.uplink = LinkShaper(cfg.faults.uplink, f"{cfg.seed}/uplink")
        self.downlink = LinkShaper(cfg.faults.downlink, f"{cfg.seed}/downlink")
        self.home = PX4_HOME if cfg.autopilot == "px4" else ARDUPILOT_HOME
        self.dt_s = 1.0 / cfg.physics_hz
        self.t_s = 0.0
        self.steps = 0
        self.counters: dict[str, int] = {}
        self._collective = 0.0
        self.extent = [0.0, 0.0, 0.0]  # max |north|, |east| and height [m] of the true state
        self._pilot_script = sorted(cfg.faults.pilot_mode_switch)
        # the parts: the estimate, the clock, the endpoints, the streams, the commands (``time`` read now: a
        # test's stand-in)
        self.estimate = Estimate(self.sensors, self.boot, self.autopilot, self.plant, cfg.autopilot,
                                 cfg.sensors.latency_s, cfg.faults.sensor_dropouts)  # fmt: skip
        self.lockstep = Lockstep(cfg.lockstep, cfg.lockstep_free_start)
        self.pacer = Pacer(cfg.speedup, cfg.lockstep_free_start, time)
        self.router = Router(cfg.sysid, self.lockstep, self.uplink, self.downlink, time, lambda: self.t_s,
                             self.count, getattr(self.autopilot, "px4_events", None) is not None)  # fmt: skip
        self.streams = Streams(cfg.autopilot, self.autopilot, self.home, self.dt_s, self.router, self.lockstep,
                               lambda: self.t_s, self.measured_state,
                               lambda names: self.estimate.extra(names, self.t_s, self._collective))  # fmt: skip
        self.commands = CommandHandler(self.autopilot, cfg.sysid, lambda: self.t_s, lambda: self.plant.state,
                                       self.count, self.router.send, self.streams, self.on_param_changed)  # fmt: skip
        self.loop = Loop(self, self.lockstep, self.pacer, self.router, self.streams, self.sensors,
                         cfg.lockstep_timeout_s)  # fmt: skip

    @property
    def endpoints(self) -> list[Endpoint]:
        """The MAVLink endpoints (``sitl.routing.Router``'s list: appending one adds it)."""
        return self.router.endpoints

    @property
    def _wall0(self) -> float:
        return self.pacer.wall0

    @_wall0.setter
    def _wall0(self, value: float) -> None:
        self.pacer.wall0 = value

    @property
    def _sim0(self) -> float:
        return self.pacer.sim0

    @_sim0.setter
    def _sim0(self, value: float) -> None:
        self.pacer.sim0 = value

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def open(self) -> None:
        self.router.open(self.cfg.urls, self.cfg.signing_key)

    def close(self) -> None:
        self.router.close()

    def stop(self) -> None:
        self.loop.running = False

    def count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    # ---- the loop (``sitl.loop``) -------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        """Run until ``stop()`` (from a signal handler or another thread) or ``duration_s`` of simulated time."""
        if not self.endpoints:
            self.open()
        self.loop.run(duration_s, self.cfg.waits_for_serial0)

    def pace(self) -> None:
        """Sleep so that simulated time runs ``speedup`` times wall time (``sitl.loop.Loop.pace``)."""
        self.loop.pace()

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
        self.estimate.record(self.t_s)
        if self.t_s >= self.streams.next_telemetry or self.autopilot.statustext or self.autopilot.frames:
            self.telemetry()
        if self.router.inq:
            self._handle_due()  # received at the last frame: applied at the end of the uplink's latency
        if self.router.outq:
            self.flush()

    # ---- telemetry -----------------------------------------------------------------------------------------
    def measured_state(self) -> RigidState:
        """The state as the sensors report it (``sitl.estimate``)."""
        return self.estimate.measured(self.t_s)

    def position_valid(self) -> bool:
        return self.estimate.position_valid(self.t_s)

    def telemetry(self) -> None:
        self.streams.telemetry()

    def flush(self) -> None:
        """Send what is due (``sitl.routing.Router.flush``: lockstep holds it back until a frame's answer)."""
        self.router.flush()

    def send(self, msg: Any, ep: Endpoint) -> None:
        """Reply on the endpoint a request came from (through the downlink faults)."""
        self.router.send(msg, ep)

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        return self.streams.set_message_interval(msg_id, interval_us)

    def send_now(self, msg_id: int, ep: Endpoint) -> int:
        return self.streams.send_now(msg_id, ep)

    def on_param_changed(self, name: str) -> None:
        value = self.autopilot.params[name]
        log.info("t=%.2fs parameter %s = %g", self.t_s, name, value)
        params = getattr(self.plant, "params", None)
        if name == "THR_MDL_FAC" and params is not None and hasattr(params, "thr_mdl_fac"):
            self.plant.params = replace(params, thr_mdl_fac=value)  # type: ignore[attr-defined]

    # ---- input ---------------------------------------------------------------------------------------------
    def receive(self) -> None:
        self.router.poll()
        self._handle_due()
        if self.router.outq and not self.lockstep.holding():
            self.flush()  # what the answer released

    def _handle_due(self) -> None:
        for msg, ep in self.router.due():
            try:
                self.handle(msg, ep)
            except Exception:  # a handler bug must not take the vehicle down; it is counted
                self.count("rx_handler_errors")
                log.exception("error handling %s", msg.get_type())

    def handle(self, msg: Any, ep: Endpoint) -> None:
        kind = msg.get_type()
        self.count(f"rx_{kind}")
        if not self.router.route(msg, ep):
            return
        commands = self.commands
        if kind == "SET_ATTITUDE_TARGET":
            self.autopilot.accept_attitude_target(msg, self.plant.state, self.t_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            commands.command(ep, msg)
        elif kind == "SET_MODE":
            commands.set_mode(msg)
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            commands.param(ep, msg)
        elif kind == "MANUAL_CONTROL":
            commands.manual_control(msg)
        elif kind == "RC_CHANNELS_OVERRIDE":
            commands.rc_override(msg)
        elif kind == "HEARTBEAT" and msg.type == mavlink.MAV_TYPE_GCS:
            self.router.gcs_heartbeat(ep)
        elif kind == f"UNKNOWN_{MSG_ID_REQUEST_EVENT}":
            commands.request_event(msg, ep)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            commands.timesync(msg, ep)
        self.router.relay(self.autopilot)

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

