"""The flight: connect, wait until the autopilot says the vehicle is fit to fly, stream, enter offboard, arm, lift
off, take off, hover, follow the trajectory, land, disarm — and the failsafes around it.

The control tick runs inside the link's receive callback, on each LOCAL_POSITION_NED: compute, check, send — no
await between the sample and its setpoint, and no timer that re-sends an old setpoint. When the tick stops (a
failsafe, an exception, a stale link), nothing more is sent and the autopilot's own offboard-loss failsafe acts.
Logging goes to a sink the caller provides (a queue to a writer thread), never to the disk from here. What the
vehicle is (samples, readiness, resets) is ``vehicle.py``'s; arming ``arming.py``'s; the set-up ``setup.py``'s.

Streaming states: ``None`` (nothing), ``"idle"`` (level, minimum thrust), ``"spool"`` (armed on the ground, the
collective ramping until lift-off, ``liftoff.py``), ``"law"`` (the chapter's laws), ``"settle"`` (after a touchdown
the estimate saw: the collective down to the minimum over a second, watching for a fall).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.control.reference import Constant, Trajectory, Waypoints
from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect, dialect_for
from pvtol_mav.link.dialects.base import IGNORE_BODY_RATES
from pvtol_mav.link.dialects.sticks import StickReader
from pvtol_mav.link.guard import is_autopilot_heartbeat
from pvtol_mav.link.px4_events import event_catalog
from pvtol_mav.link.samples import AttitudeSample, PositionSample, VehicleStatus
from pvtol_mav.offboard.arming import arm_with_retries
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.consistency import VelocityConsistency
from pvtol_mav.offboard.controller import FALL_M_S, SETTLE_S, Controller, Tick, level_idle
from pvtol_mav.offboard.frames import PlaneFrame, PlaneState, plane_state
from pvtol_mav.offboard.hooks import FlightObserver
from pvtol_mav.offboard.liftoff import LANDED_ON_GROUND, GroundContact, Liftoff
from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.lockstep import AnswerAfterReactions
from pvtol_mav.offboard.mission import LAND_TARGET_M, Mission, reference_at
from pvtol_mav.offboard.readiness import Readiness
from pvtol_mav.offboard.report import (
    Failsafe,
    Record,
    Report,
    Window,
    altitude_tolerance_m,
    end_short_of_target,
    far_from_reference,
    off_reference_shares,
    summarize,
)
from pvtol_mav.offboard.resets import ResetEvent
from pvtol_mav.offboard.setpoint import Setpoint, SetpointError
from pvtol_mav.offboard.setup import leave_landing_mode, patient, set_up
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.takeoff import TakeoffShaper
from pvtol_mav.offboard.vehicle import Vehicle

WATCHDOG_PERIOD_S = 0.02
# what the fault campaign flies the gains through (campaign.py: latency <= 100 ms each way, loss <= 30 %)
LINK_RTT_SHOWN_MS = 200.0
LINK_LOSS_SHOWN = 0.3
FROZEN_S = 0.1  # the watchdog's own sleep this much late: the process itself was frozen
FLOWN = ("hover", "trajectory", "target")  # the trims integrate, ground contact is watched
LEARN_HOVER = ("takeoff", *FLOWN)  # the hover thrust is learnt
# [vehicle s] for a state the autopilot has acknowledged to show in its HEARTBEAT (1 Hz): at 30 % loss all of ten
# go missing once in 170,000 waits (five: once in 400 — seen once in a 200-flight campaign)
HEARTBEAT_WAIT_S = 10.0


class Flight:
    def __init__(
        self,
        link: LinkBase,
        spec: FlightSpec,
        *,
        autopilot: str = "auto",
        sink: Callable[[Tick, str], None] | None = None,
        progress: Callable[[str, PlaneState | None], None] | None = None,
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
        router on this machine stands between the service and a real vehicle)."""
        self.link = link
        self._arm_remote = arm
        self._confirm_arm = confirm_arm
        self._confirm_loopback = confirm_loopback
        self._own_heartbeats = heartbeats  # False when a long-running service sends them for the whole link
        self.observer = observer
        self._takeoff = asyncio.Event()
        if spec.mission.autostart:
            self._takeoff.set()
        self.spec = spec
        self.autopilot_choice = autopilot
        self.sink = sink
        self.progress = progress
        self.log = logger or logging.getLogger(__name__)
        self.clock = FlightClock(spec.time_scale, spec.vehicle_clock, lambda: self.vehicle.t_s)
        events = event_catalog(spec.readiness.px4_events) if spec.readiness.px4_events else None
        self.vehicle = Vehicle(self.clock.plausible_scale, spec.failsafe.reset_jump_m, self.log, events)
        self.dialect: Dialect | None = None
        self.frame: PlaneFrame | None = None
        self.controller: Controller | None = None
        self.mission: Mission | None = None
        self.streaming: str | None = None  # None, "idle", "spool", "law" or "settle"
        self.phase = "connect"
        self.report = Report()
        self.records: list[Record] = []
        self.t0: float | None = None  # vehicle time of mission time 0 (set at lift-off)
        self._last_tick_t = -math.inf
        self._land_traj: Trajectory | None = None
        self._land_end_s = math.inf
        self._target_until = -math.inf
        self._law_setpoints = 0
        self._failed = False
        self._tasks: list[asyncio.Task[Any]] = []
        self._landed_since: float | None = None
        self._t_arm = 0.0
        self._refuted: tuple[float, float] | None = None  # a touchdown the settle refuted: when, at what height
        self._refuted_drop_m = 0.0  # ... and how far the autopilot's LAND then went down [m]
        self._settle_t0 = 0.0  # the settle after touchdown (_settle): when it began [vehicle s], from what collective
        self._settle_from = 0.0
        self._last_collective = 0.0
        self._liftoff = Liftoff(spec.takeoff.liftoff_height_m)
        self._ground = GroundContact(spec.failsafe.ground_contact_s)
        self._relifts_left = spec.takeoff.relifts
        self._liftoff_failed = ""
        self._shaper = TakeoffShaper(spec.takeoff.replan_dv_m_s, spec.takeoff.replan_decel_m_s2,
                                     brake_max_m_s2=spec.takeoff.brake_decel_m_s2)  # fmt: skip
        self.linkstats = LinkStats()  # the round trip, the telemetry's loss and jitter (linkstats.py)
        # estimator "auto": do the autopilot's velocities agree with its positions? (consistency.py)
        self._consistency = VelocityConsistency() if spec.control.estimator == "auto" else None
        # on the vehicle's clock (a lockstep simulator) a sample is answered after the sequence has reacted to it
        self._answers = AnswerAfterReactions(self._tick) if spec.vehicle_clock else None
        self._answered_ms = -1  # the stamp of the last setpoint (or SYSTEM_TIME) sent: the frames it answered
        self._stick_reader: StickReader | None = None  # ``sticks`` mode: the autopilot's stick map, from the set-up
        self._last_word: Setpoint | None = None  # on the vehicle's clock: a failsafe's neutral setpoint, to answer
        self._spoof: str | None = None  # why a second stream is believed to claim to be the autopilot
        self._alarms_before = len(link.alarms)  # a long-lived link's alarms of earlier flights are not this one's
        self._stop_reason: str | None = None  # a stop before arming: the sequence is cancelled, nothing arms
        self._stops = 0
        self._seq_task: asyncio.Task[None] | None = None
        self._hold_task: asyncio.Task[None] | None = None

    # the vehicle as seen (kept as attributes of the flight for the callers and the tests)
    @property
    def status(self) -> VehicleStatus:
        return self.vehicle.status

    @property
    def pos(self) -> PositionSample | None:
        return self.vehicle.pos

    @property
    def att(self) -> AttitudeSample | None:
        return self.vehicle.att

    # ---- events ---------------------------------------------------------------------------------------------
    def _set_phase(self, name: str) -> None:
        if name == self.phase:
            return
        self.phase = name
        t = self.vehicle.t_s
        self.report.phases.append(name)
        self.report.phase_times_s[name] = t - (self.t0 or t) if self.t0 is not None else 0.0
        self.log.info("phase %s (t=%.2fs)", name, t)
        if self.progress:
            self.progress(name, None)
        if self.observer is not None:
            self.observer.event("phase", name)
            self.observer.status(phase=name)

    def _event(self, kind: str, detail: str) -> None:
        self.log.warning("%s: %s", kind, detail)
        if self.observer is not None:
            self.observer.event(kind, detail)

    def _failsafe(self, kind: str, detail: str, land: bool) -> None:
        """Stop producing setpoints at once; optionally command the autopilot's LAND.

        The autopilot keeps flying the last setpoint until its own loss timeout (PX4: COM_OF_LOSS_T, 1 s). So that
        this is not a strong climb or a hard bank the law happened to ask for, one last level setpoint at the hover
        thrust goes out first (not after a mode change: the vehicle is no longer ours). On the vehicle's clock it
        answers the frame after the LAND command has gone out, so that a lockstep simulator reads them together."""
        t = self.vehicle.t_s
        neutral = None
        if self.streaming in ("law", "settle") and kind != "mode_change" and self.controller is not None and \
                self.att is not None:  # fmt: skip
            try:
                neutral = self.controller.neutral_at(self.att.yaw_rad)
            except Exception:  # the controller may be what failed; silence is then the answer
                self.log.exception("no neutral setpoint")
        if neutral is not None:
            if self._answers is None:
                self._send(neutral)
            else:
                self._last_word = neutral
                self._answers.request()
        self.streaming = None
        self.report.failsafes.append(Failsafe(kind, t, detail))
        self.log.warning("failsafe %s at t=%.2fs: %s%s", kind, t, detail, "; commanding LAND" if land else "")
        if self.observer is not None:
            self.observer.event("failsafe", f"{kind}: {detail}")
            self.observer.status(failsafe=kind)
        if land and self.dialect is not None:
            self._spawn(self._command_land(), "failsafe-land")
        self._set_phase("failsafe")

    async def _command_land(self) -> None:
        assert self.dialect is not None
        for _ in range(3):
            try:
                await self.dialect.land(patient(self.link, self.clock, self.log, 10.0))
                return
            except (LinkError, CommandRejectedError) as exc:
                self.log.warning("LAND command: %s", exc)
                await asyncio.sleep(0.2)

    def _spawn(self, coro: Any, name: str) -> None:
        self._tasks.append(asyncio.get_running_loop().create_task(coro, name=name))

    # ---- the receive path and the control tick --------------------------------------------------------------
    def on_message(self, msg: Any) -> None:
        if self._spoof is None:
            why = self.link.alarms[-1] if len(self.link.alarms) > self._alarms_before else self.vehicle.conflict
            if why:
                self._spoofed(why)
        if self.dialect is None and is_autopilot_heartbeat(msg):
            self._adopt(msg)  # at once: what follows it in the same read is the vehicle's too
        if msg.get_type() == "TIMESYNC" and msg.tc1 != 0 and \
                (msg.get_srcSystem(), msg.get_srcComponent()) == self.vehicle.target:  # fmt: skip
            self.linkstats.reply(msg.ts1, time.monotonic())
        seen = self.vehicle.on_message(msg)
        self.report.rejected_samples = self.vehicle.rejected
        if seen is None:
            if self._answers is not None and msg.get_type() == "LOCAL_POSITION_NED" and \
                    (msg.get_srcSystem(), msg.get_srcComponent()) == self.vehicle.target and \
                    msg.time_boot_ms > self._answered_ms:  # fmt: skip
                # a frame not used and not answered yet (t = 0 offered again after a lost ATTITUDE) is answered too;
                # one out of order is older than an answer already sent, which answered it
                self._answers.request()
            return
        if seen.kind in ("heartbeat", "mode"):
            if seen.kind == "mode" and self.observer is not None and self.dialect is not None:
                self.observer.status(connected=True, armed=self.status.armed, mode=self.dialect.mode_name(self.status))
            if self.streaming in ("law", "spool") and self.dialect is not None and \
                    not self.dialect.is_offboard(self.status):  # fmt: skip
                # the pilot or a ground station took the vehicle: yield at once
                self._failsafe("mode_change", f"mode is now {self.dialect.mode_name(self.status)}", land=False)
        elif seen.kind == "rc" and self.controller is not None:
            self._sticks(seen.msg)
        elif seen.kind == "attitude":
            # before a position estimate, attitude paces the idle stream (on the vehicle's clock, until the first
            # position sample: from then on a simulator in lockstep is answered for each of its frames, once)
            if self.frame is None and (self._answers is None or self.pos is None):
                self._sample()
        elif seen.kind == "position":
            if seen.reset is not None:
                self._on_reset(seen.reset)
            if self.pos is not None:
                self.linkstats.position(self.pos.t_boot_s, time.monotonic())
            fs = self.spec.failsafe
            if self.clock.vehicle_clock and self.streaming in ("law", "spool") and \
                    self.vehicle.last_gap_s > fs.telemetry_timeout_s:  # fmt: skip
                self._failsafe("telemetry_stale", f"no LOCAL_POSITION_NED for {self.vehicle.last_gap_s:.2f} s",
                               land=True)  # fmt: skip
            self._sample()

    def _spoofed(self, why: str) -> None:
        """A second stream claims to be the autopilot (link/guard.py, vehicle.py): what it says may be what the
        law flies on, so the law stops. In the air the autopilot lands or holds (``failsafe.on_spoof``) on its own
        estimate; on the ground the flight ends before arming."""
        self._spoof = why
        self.report.notes.append(f"spoofing: {why}")
        if self.phase in ("failsafe", "aborted"):
            return
        armed = self.status.armed
        hold = self.spec.failsafe.on_spoof == "hold" and armed
        self._failsafe("spoofed_stream", why + ("; the autopilot's hold" if hold else ""), land=armed and not hold)
        if hold and self.dialect is not None and self._hold_task is None:
            self._hold_task = asyncio.get_running_loop().create_task(self._hold(), name="spoof-hold")
            self._tasks.append(self._hold_task)

    def _sample(self) -> None:
        """A state sample came: answer it now, or on the vehicle's clock once what it set going has run."""
        if self._answers is not None:
            self._answers.request()
        else:
            self._tick()

    def _on_reset(self, ev: ResetEvent) -> None:
        """An estimator reset. On the ground: re-anchor the plane on the vehicle. In flight: shift the plane by
        the jump (the vehicle did not move; its estimate did), so that nothing lunges, and land from there."""
        self.report.estimate_resets += 1
        if self._consistency is not None:
            self._consistency.restart()
        if self.frame is None or self.pos is None:
            return  # not anchored yet: the readiness wait starts again (vehicle.py)
        f = self.frame
        detail = f"position estimate stepped {ev.size_m:.2f} m (N {ev.dn_m:.2f}, E {ev.de_m:.2f}, D {ev.dd_m:.2f})"
        if self.streaming == "law" and self.controller is not None and self.controller.airborne:
            self.frame = PlaneFrame(f.north0_m + ev.dn_m, f.east0_m + ev.de_m, f.down0_m + ev.dd_m, f.heading_rad)
            self.report.failsafes.append(Failsafe("estimate_reset", ev.t_s, detail))
            self._event("estimate_reset", f"{detail} in flight: frame shifted by the jump, landing")
            self.request_land("estimate_reset")
            return
        self.frame = PlaneFrame(self.pos.north_m, self.pos.east_m, self.pos.down_m, f.heading_rad)
        self._liftoff.ground_up_m = 0.0
        self.report.notes.append(f"estimate reset on the ground at t={ev.t_s:.2f}s: {detail}; plane re-anchored")
        self._event("estimate_reset", f"{detail} on the ground: plane re-anchored")

    def _sticks(self, msg: Any) -> None:
        """The pilot's sticks as the autopilot reads them: its channel map and calibration, read at the set-up."""
        assert self.controller is not None
        if self._stick_reader is None:
            return
        reading, sticks = self._stick_reader.read(msg), self.controller.sticks
        if reading.pitch is not None:
            sticks.pitch = reading.pitch
        if reading.yaw is not None:
            sticks.yaw = reading.yaw
        if reading.pitch is not None or reading.yaw is not None:
            sticks.t_s = self.vehicle.t_s

    def _tick(self) -> None:
        if self.streaming is None or self.att is None:
            if self.streaming is None and self._answers is not None and self._answered_ms >= 0:
                if self._last_word is not None:
                    sp, self._last_word = self._last_word, None
                    self._send(sp)
                else:
                    self._frame_seen()  # the stream has stopped: a lockstep simulator steps on all the same
            return
        if self.controller is None:  # during the set-up: level, minimum thrust, at the current heading
            thrust_min = self.spec.vehicle.limits.thrust_min
            self._send(level_idle(self.att.yaw_rad, thrust_min, thrust_min))
            return
        if self.frame is None:  # before the estimate: level, minimum thrust, at the current heading
            self._send(self.controller.idle_at(self.att.yaw_rad))
            return
        pos = self.pos
        assert pos is not None
        period = self.spec.control.period_s
        if pos.t_boot_s - self._last_tick_t < 0.5 * period:
            return  # faster telemetry than the control period: decimate
        dt = min(pos.t_boot_s - self._last_tick_t, 4 * period)
        self._last_tick_t = pos.t_boot_s
        try:
            st = plane_state(self.frame, pos, self.att)
            if self.streaming == "idle":
                self._send(self.controller.idle(st))
            elif self.streaming == "settle":
                self._settle_tick(st)
            elif self.streaming == "spool":
                self._spool_tick(st, dt)
            else:
                self._law_tick(st, dt)
        except Exception as exc:  # the controller failed: no more setpoints, the autopilot's failsafe takes over
            self._failed = True
            self.log.exception("control tick failed; setpoints stop")
            self._failsafe("controller_exception", repr(exc), land=False)

    def _spool_tick(self, st: PlaneState, dt: float) -> None:
        assert self.controller is not None and self.mission is not None
        if self._liftoff.update(st.t_s, st.up_m):
            self._lifted(st)
            self._law_tick(st, dt)
            return
        if st.t_s - self._t_arm > self.spec.takeoff.liftoff_timeout_s:
            self._liftoff_failed = (f"no lift-off within {self.spec.takeoff.liftoff_timeout_s:g} s of arming "
                                    f"(height {st.up_m:.3f} m)")  # fmt: skip
            self.streaming = "idle"
            self._send(self.controller.idle(st))
            return
        on_ground = self.status.landed_state == LANDED_ON_GROUND  # the autopilot's own verdict: not integrating
        self._send(self.controller.spool(st, st.t_s - self._t_arm, dt, integrating=not on_ground))

    def _lifted(self, st: PlaneState) -> None:
        """Lift-off: the mission clock starts where the take-off ramp is as high as the vehicle now is."""
        assert self.controller is not None and self.mission is not None
        tau = self.mission.time_at_height(st.up_m)
        first = self.t0 is None
        self.t0 = st.t_s - tau
        self._land_traj, self._land_end_s, self._target_until = None, math.inf, -math.inf
        if first:
            self.report.liftoff_delay_s = st.t_s - self._t_arm
        else:
            self.records.clear()  # the figures describe the flight after the last lift-off
        self.log.info("lift-off at t=%.2fs (%.3f m, %.2f s after arming)", st.t_s, st.up_m, st.t_s - self._t_arm)
        self.controller.lifted_off(st.t_s - self._t_arm, st.up_m)
        self.controller.airborne = True
        self._ground.reset()
        self.streaming = "law"

    def _law_tick(self, st: PlaneState, dt: float) -> None:
        assert self.controller is not None and self.mission is not None and self.t0 is not None
        t_m = st.t_s - self.t0
        phase, ff, ref_lat, ref_up = self._reference(t_m)
        if phase == "takeoff" and self._land_traj is None:
            if self._shaper.reshape(self.mission, t_m, st, ff):
                phase, ff, ref_lat, ref_up = self._reference(t_m)
            self.report.takeoff_replans = self._shaper.replans
        else:
            self._shaper.brake_m_s2 = None
        braking = self._shaper.brake_m_s2 is not None
        if phase != self.phase and phase in ("takeoff", "hover", "trajectory", "target", "land", "touchdown"):
            self._set_phase(phase)
        fs = self.spec.failsafe
        if abs(st.lat_m) > fs.fence_lateral_m or abs(st.along_m) > fs.fence_along_m or st.up_m > fs.fence_alt_m:
            self._failsafe("geofence", f"lateral {st.lat_m:.2f} m, along {st.along_m:.2f} m, up {st.up_m:.2f} m",
                           land=True)  # fmt: skip
            return
        if phase in FLOWN and self._ground.update(st.t_s, st.up_m, ref_up, self.status.landed_state):
            self._ground_contact(st, ref_up)
            return
        self._check_velocities(st, phase)
        self.controller.integrate = phase in FLOWN
        self.controller.learn_hover = phase in LEARN_HOVER and not braking
        self.controller.brake_m_s2 = self._shaper.brake_m_s2
        tick = self.controller.tick(st, ff, ref_lat, ref_up, dt)
        self._send(tick.setpoint)
        self._law_setpoints += 1
        self.records.append(
            Record(
                time.perf_counter(), t_m, phase, st.lat_m, st.up_m, ref_lat, ref_up, st.roll_rad, tick.setpoint.roll_rad
            )
        )
        if self.sink is not None:
            self.sink(tick, phase)
        if self.observer is not None:
            self.observer.tick(tick, phase)
        if self.progress is not None and self._law_setpoints % 25 == 0:
            self.progress(phase, st)

    def _check_velocities(self, st: PlaneState, phase: str) -> None:
        """Estimator "auto": once the autopilot's velocities drift from its positions' rate, the law's derivatives
        come from the positions for the rest of the flight. Watched from the hover on: a take-off's lift-off is
        no steady flight (ArduCopter's SITL holds the vehicle on the ground while its estimate climbs)."""
        c, cc = self.controller, self._consistency
        if cc is None or c is None or phase not in FLOWN or c.estimator is not None:
            return
        if not cc.update(st.t_s, st.lat_m, st.v_lat_m_s, st.up_m, st.v_up_m_s):
            c.use_position_rates(st)
            detail = (f"the autopilot's {cc.axis} velocity drifted {cc.worst_m:.2f} m from its positions' rate "
                      f"within {cc.window_s:g} s at t={st.t_s:.2f}s: derivatives from the positions (filtered) "
                      f"from now on")  # fmt: skip
            self.report.estimator = f"positions (filtered) from t={st.t_s:.2f}s"
            self.report.notes.append(detail)
            self._event("estimator", detail)

    def _ground_contact(self, st: PlaneState, ref_up: float) -> None:
        """On the ground while the reference is up: lift off again (``takeoff.relifts`` times), then land."""
        assert self.controller is not None
        self.report.ground_contacts += 1
        detail = f"on the ground at t={st.t_s:.2f}s ({st.up_m:.3f} m up, reference {ref_up:.2f} m)"
        if self._relifts_left > 0:
            self._relifts_left -= 1
            self._event("ground_contact", f"{detail}: lifting off again")
            self.report.notes.append(f"{detail}: lifted off again")
            self.controller.airborne = False
            self._liftoff = Liftoff(self.spec.takeoff.liftoff_height_m, ground_up_m=st.up_m)
            self._t_arm = st.t_s
            self.streaming = "spool"
            self._set_phase("liftoff")
            self._send(self.controller.spool(st, 0.0, 0.0))
            return
        self.report.failsafes.append(Failsafe("ground_contact", st.t_s, detail))
        self._event("ground_contact", f"{detail}: landing")
        self.request_land("ground_contact")
        self._ground.reset()

    def _reference(self, t_m: float) -> tuple[str, FeedForward, float, float]:
        assert self.mission is not None
        if self._land_traj is not None:
            ff, lat, up = reference_at(self._land_traj, t_m, self.mission.scaling)
            if t_m < self._target_until:
                return "target", ff, lat, up
            return ("land" if t_m < self._land_end_s else "touchdown"), ff, lat, up
        ff, lat, up = self.mission.at(t_m)
        return self.mission.phase_at(t_m), ff, lat, up

    def _frame_seen(self) -> None:
        """On the vehicle's clock, a frame with no setpoint to answer it (the stream has stopped: a failsafe, the end):
        SYSTEM_TIME stamped with the frame's time tells a lockstep simulator to step on. Nothing flies on it, so
        the autopilot's own offboard-loss failsafe still acts, in simulated time, as it would on a vehicle; a
        silent service (killed, hung) leaves the simulator to run free after its timeout."""
        link = self.link
        self._answered_ms = round(self.vehicle.t_s * 1000) & 0xFFFFFFFF
        link.send(link.mav.system_time_encode(0, self._answered_ms))

    def _send(self, sp: Setpoint) -> None:
        # stamped with the time of the newest position sample (0 before one): the frame it answers, as a lockstep
        # simulator reads it (an attitude sample's time, often later, would answer frames still to come)
        ms = self._answered_ms = round(self.vehicle.t_s * 1000) & 0xFFFFFFFF
        self._last_collective = sp.collective
        link = self.link
        link.send(link.mav.set_attitude_target_encode(
            ms, link.target_system, link.target_component, IGNORE_BODY_RATES, list(sp.q), sp.roll_rate_rad_s, 0.0,
            0.0, sp.thrust,
        ))  # fmt: skip

    # ---- commands from outside (signals, MQTT) --------------------------------------------------------------
    def request_land(self, reason: str = "requested") -> None:
        """Land from where the vehicle is: a smooth descent, holding the lateral position. Still on the ground
        (spooling up): stop there and disarm."""
        if self.streaming == "spool":
            self._liftoff_failed = f"landing {reason} before lift-off"
            self.streaming = "idle"
            return
        if self.streaming != "law" or self.pos is None or self.frame is None or self.t0 is None:
            return
        assert self.mission is not None
        st = plane_state(self.frame, self.pos, self.att) if self.att else None
        if st is None:
            return
        t_m = st.t_s - self.t0
        L0, T0 = self.mission.scaling.length_m, self.mission.scaling.time_s
        dur = max(2.0, (st.up_m - LAND_TARGET_M) / 0.3)
        self._land_traj = Trajectory(
            Constant(-st.lat_m / L0), Waypoints((t_m / T0, (t_m + dur) / T0), (st.up_m / L0, LAND_TARGET_M / L0))
        )
        self._land_end_s = t_m + dur
        self._target_until = -math.inf
        self.report.notes.append(f"landing {reason} at t={t_m:.2f}s")
        self.log.info("landing (%s) from %.2f m over %.1f s", reason, st.up_m, dur)

    def request_stop(self, reason: str) -> str:
        """The operator's stop (a signal), obeyed at every phase; returns what was done. Before arming the flight
        ends at once (the sequence is cancelled wherever it waits, whatever the clock: nothing arms afterwards, and
        an arming already asked for is undone). Armed under the laws: land from where the vehicle is, then disarm.
        A second stop in the air: the autopilot's hold."""
        self._stops += 1
        if self.t0 is not None and self.streaming == "idle":
            return "land"  # down already (touchdown, the disarm under way): the flight ends by itself
        if self.streaming in ("spool", "law"):
            if self._stops > 1:
                self.abort_to_hold()
                return "hold"
            self.request_land(reason)
            return "land"
        if self._stop_reason is None:
            self._stop_reason = reason
            self.log.warning("stop %s in phase %s: the flight ends before arming", reason, self.phase)
        self._cancel_sequence()
        return "stop"

    def takeoff(self) -> str | None:
        """Start the mission when it waits for a take-off command (``mission.autostart = false``)."""
        if self._takeoff.is_set():
            return "the mission has already started (or takes off by itself)"
        self._takeoff.set()
        return None

    def set_target(self, lateral_m: float | None, altitude_m: float | None) -> str | None:
        """Move smoothly (3 s) to a new lateral position and/or altitude, hold it for the mission's hover time,
        then land. None when accepted, else the reason."""
        if self.streaming != "law" or self.pos is None or self.att is None or self.frame is None or self.t0 is None:
            return "not flying under the laws"
        if self._land_traj is not None and self.phase in ("land", "touchdown"):
            return "already landing"
        assert self.mission is not None
        st = plane_state(self.frame, self.pos, self.att)
        t_m = st.t_s - self.t0
        _, lat0, up0 = self._reference(t_m)[1:]
        lat1 = lat0 if lateral_m is None else lateral_m
        up1 = up0 if altitude_m is None else altitude_m
        L0, T0 = self.mission.scaling.length_m, self.mission.scaling.time_s
        hold = self.spec.mission.hover_s
        t1, t2 = t_m + 3.0, t_m + 3.0 + hold
        t3 = t2 + max(2.0, (up1 - LAND_TARGET_M) / 0.3)
        self._land_traj = Trajectory(
            Waypoints((t_m / T0, t1 / T0), (-lat0 / L0, -lat1 / L0)),
            Waypoints((t_m / T0, t1 / T0, t2 / T0, t3 / T0), (up0 / L0, up1 / L0, up1 / L0, LAND_TARGET_M / L0)),
        )
        self._land_end_s = t3
        self._target_until = t2
        if sum(n.startswith("new target") for n in self.report.notes) < 10:  # a stream of targets is counted
            self.report.notes.append(f"new target lateral {lat1:.2f} m, altitude {up1:.2f} m at t={t_m:.2f}s")
        return None

    def abort_to_hold(self) -> None:
        """Stop streaming and hand the vehicle to the autopilot's hold mode."""
        self.streaming = None
        self.report.notes.append("aborted to the autopilot's hold mode")
        if self.dialect is not None and self._hold_task is None:
            self._hold_task = asyncio.get_running_loop().create_task(self._hold(), name="hold")
            self._tasks.append(self._hold_task)
        self._set_phase("aborted")
        if not self.status.armed:
            self._stop_reason = self._stop_reason or "on an abort"
            self._cancel_sequence()

    def _cancel_sequence(self) -> None:
        """Cancel the sequence wherever it waits, again every 50 ms until it has ended: asyncio's ``wait_for``
        (Python 3.11) drops a cancellation that comes as its answer does, which on a busy link is often."""
        task = self._seq_task
        if task is not None and not task.done():
            task.cancel()
            asyncio.get_running_loop().call_later(0.05, self._cancel_sequence)

    def _not_stopped(self) -> None:
        """Before each step towards arming: a stop already asked for ends the sequence here."""
        if self._stop_reason is not None:
            raise asyncio.CancelledError()

    async def _hold(self) -> None:
        assert self.dialect is not None
        try:
            await self.dialect.hold(patient(self.link, self.clock, self.log, 10.0))
        except (LinkError, CommandRejectedError) as exc:
            self.report.notes.append(f"the autopilot's hold mode: {exc}")

    # ---- the sequence ---------------------------------------------------------------------------------------
    async def _wait(self, cond: Callable[[], bool], timeout_vehicle_s: float, what: str,
                    any_phase: bool = False) -> None:  # fmt: skip
        """Until ``cond()``, looked at on each message; a failsafe, an abort or a stop ends the wait, unless
        ``any_phase`` (the waits that follow them)."""
        deadline = self.clock.deadline(timeout_vehicle_s)
        while not cond():
            if not any_phase and self.phase in ("failsafe", "aborted"):
                raise _StoppedError()
            if not any_phase and self._stop_reason is not None and self.streaming not in ("spool", "law"):
                raise asyncio.CancelledError()
            if deadline.expired():
                raise LinkError(f"timed out waiting for {what}")
            await self._next_message(0.01)

    async def _next_message(self, at_most_s: float) -> None:
        """Until the vehicle says something (or ``at_most_s`` of wall time): the sequence's waits wake on it."""
        await self.link.next_message(at_most_s)

    async def _watchdog(self) -> None:
        fs, silence = self.spec.failsafe, self.clock.silence_s
        t_prev = time.monotonic()
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD_S)
            now = time.monotonic()
            frozen = now - t_prev > WATCHDOG_PERIOD_S + FROZEN_S
            t_prev = now
            if frozen:
                # this process did not run for a while (on a loaded machine every process stalls together): what
                # the autopilot sent meanwhile is waiting in the socket, so the receive path runs before staleness
                # is judged
                continue
            flying = self.streaming in ("law", "spool")
            # in flight only: before take-off a missing estimate is the sequence's business (it times out)
            if flying and now - self.vehicle.last_sample_wall > silence(fs.telemetry_timeout_s):
                self._failsafe("telemetry_stale", f"no LOCAL_POSITION_NED for {fs.telemetry_timeout_s:g} s",
                               land=True)  # fmt: skip
            if flying and now - self.vehicle.last_heard_wall > silence(fs.heartbeat_timeout_s):
                self._failsafe("heartbeat_lost", f"nothing from the autopilot for {fs.heartbeat_timeout_s:g} s",
                               land=False)  # fmt: skip

    async def _heartbeats(self) -> None:
        while True:
            self.link.heartbeat()
            await asyncio.sleep(1.0)

    async def _timesyncs(self) -> None:
        """A TIMESYNC request twice a second once the autopilot is known: the link's round trip (linkstats.py)."""
        while True:
            await asyncio.sleep(0.5)
            if self.dialect is not None:
                self.link.send(self.link.mav.timesync_encode(0, self.linkstats.request(time.monotonic())))

    async def run(self) -> Report:
        unsubscribe = self.link.subscribe(self.on_message)
        if self._own_heartbeats:
            self._spawn(self._heartbeats(), "heartbeat")
        self._spawn(self._timesyncs(), "timesync")
        self._seq_task = asyncio.ensure_future(self._sequence())
        try:
            await self._seq_task
        except asyncio.CancelledError:
            if self._stop_reason is None:
                raise
            await self._stopped_before_arming()
        except _StoppedError:
            await self._after_failsafe()
        except (LinkError, CommandRejectedError) as exc:
            self.report.reason = str(exc)
            self.log.error("flight stopped: %s", exc)
            self.streaming = None
        finally:
            self.streaming = None
            for t in self._tasks:
                t.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            unsubscribe()
        self._finish()
        return self.report

    async def _connect(self) -> None:
        hb = await self.link.wait_for("HEARTBEAT", is_autopilot_heartbeat, timeout_s=15.0)
        if self.dialect is None:
            self._adopt(hb)
        self._set_phase("connected")

    def _adopt(self, hb: Any) -> None:
        """The autopilot whose HEARTBEAT came first: its system, its dialect, its messages from now on."""
        self.link.target_system = hb.get_srcSystem()
        self.dialect = dialect_for(hb.autopilot if self.autopilot_choice == "auto" else self.autopilot_choice)
        self.link.bytewise_ints = self.dialect.bytewise_ints
        rs = self.spec.readiness
        self.vehicle.attach(
            self.link.target_system,
            self.link.target_component,
            Readiness(self.dialect.estimator_message, rs.settle_s, rs.require_prearm, rs.require_estimator),
        )
        self.report.autopilot = self.dialect.name

    async def _wait_ready(self, deadline_wall: float) -> None:
        """Until the autopilot's own verdict (readiness.py) holds; its reasons go to the log as they change."""
        readiness = self.vehicle.readiness
        assert readiness is not None
        t_connect, last_reason = self.vehicle.t_s, ""
        while True:
            verdict = readiness.update(self.vehicle.t_s)
            if verdict.ready:
                break
            if verdict.reason != last_reason and not verdict.reason.startswith("settling"):
                last_reason = verdict.reason
                self.log.info("waiting for the vehicle: %s", verdict.reason)
                if self.observer is not None:
                    self.observer.status(readiness=verdict.reason)
            if self.phase in ("failsafe", "aborted"):
                raise _StoppedError()
            if time.monotonic() > deadline_wall:
                said = self.vehicle.last_text()
                why = (last_reason or verdict.reason) + (f" (autopilot: {said})" if said else "")
                raise LinkError(f"the vehicle was not ready within {self.spec.readiness.timeout_s:g} s: {why}")
            await self._next_message(0.02)
        self.report.ready_after_s = self.vehicle.t_s - t_connect

    def _anchor(self) -> None:
        """The plane's origin at the vehicle, across its heading."""
        assert self.pos is not None and self.att is not None
        heading = self.att.yaw_rad if self.frame is None else self.frame.heading_rad
        self.frame = PlaneFrame(self.pos.north_m, self.pos.east_m, self.pos.down_m, heading)

    async def _sequence(self) -> None:
        await self._connect()
        assert self.dialect is not None
        k = self.clock.wall_scale
        deadline = time.monotonic() + self.spec.readiness.timeout_s / k + 5.0
        # idle setpoints from now on: PX4 wants a stream before OFFBOARD, ArduPilot ignores them until GUIDED, and
        # a simulator in lockstep steps with them, so that the set-up's requests and retries are in vehicle time
        self.streaming = "idle"
        setup = await set_up(self.link, self.dialect, self.spec, self.log, self.clock)
        self.report.notes += setup.notes
        for note in setup.notes:
            if note.startswith("PX4's conditional range aid"):
                self.log.warning("before arming: %s", note)
        self._stick_reader = StickReader(setup.sticks) if setup.sticks is not None else None
        await self._wait(lambda: self.status.base_mode != 0, HEARTBEAT_WAIT_S, "the vehicle's mode in HEARTBEAT")
        left = await leave_landing_mode(patient(self.link, self.clock, self.log), self.dialect, self.status)
        if left:
            self.report.notes.append(left)
            self.log.warning("%s", left)
        self.report.inner_loop = {**setup.inner_params, "att_p_used": setup.inner.att_p,
                                  "rate_bandwidth_used": setup.inner.rate_bandwidth}  # fmt: skip
        dialect = self.dialect
        climb_mode = dialect.name == "ardupilot" and not dialect.tilt_compensated_by_autopilot
        self.controller = Controller(
            self.spec, setup.hover, level_thrust=dialect.tilt_compensated_by_autopilot,
            climb_to_thrust=(lambda c: dialect.thrust_field(0.0, c)) if climb_mode else None, inner=setup.inner,
            thrust_linear=dialect.name == "ardupilot" and dialect.tilt_compensated_by_autopilot,
        )  # fmt: skip
        self.mission = Mission(self.spec.mission, self.controller.scaling)
        self._shaper.enabled = not climb_mode
        self.vehicle.last_sample_wall = time.monotonic()
        if self._answers is None:
            self._tick()  # the controller's first idle setpoint now (on the vehicle's clock: the next frame's)
        self._spawn(self._watchdog(), "watchdog")
        await self._wait_ready(deadline)
        self._anchor()
        self._set_phase("estimate")
        t_stream = self.vehicle.t_s
        await self._wait(lambda: self.vehicle.t_s - t_stream >= 1.0, 10.0, "a second of streaming")
        self._set_phase("streaming")
        if not self._takeoff.is_set():
            self._set_phase("waiting for take-off")
            await self._wait(self._takeoff.is_set, 3600.0, "a take-off command")
            deadline = max(deadline, time.monotonic() + 60.0 / k + 5.0)
        await self._consent()
        self._not_stopped()
        await self.dialect.enter_offboard(patient(self.link, self.clock, self.log))
        await self._wait(lambda: self.dialect is not None and self.dialect.is_offboard(self.status), HEARTBEAT_WAIT_S,
                         "the offboard mode in HEARTBEAT")  # fmt: skip
        self._set_phase("offboard")
        t_refusal = self.vehicle.t_s
        arming_link = patient(self.link, self.clock, self.log, max(5.0, (deadline - time.monotonic()) * k))
        self._not_stopped()
        await arm_with_retries(
            arming_link, self.dialect, deadline_wall=deadline, retry_wall_s=self.spec.readiness.arm_retry_s / k,
            reason=lambda: self.vehicle.last_text(t_refusal - 1.0), refused=self.report.arming_refusals.append,
            log=self.log,
        )  # fmt: skip
        await self._wait(lambda: self.status.armed, HEARTBEAT_WAIT_S, "armed in HEARTBEAT")
        self._set_phase("armed")
        await self._takeoff_and_mission()

    async def _consent(self) -> None:
        """A real vehicle is armed only on purpose: ``arm`` given, or confirmed; never by default."""
        where = self.link.remote_vehicle()
        if where is None and self._confirm_loopback:
            where = f"this machine's {self.link.peer_host or 'loopback'} (link.confirm_arm = always)"
        if where is None or self._arm_remote:
            if where is not None:
                self.report.notes.append(f"a vehicle on {where}: armed as --arm says")
            return
        if self._confirm_arm is not None and await self._confirm_arm(where):
            self.report.notes.append(f"a vehicle on {where}: arming confirmed on the terminal")
            return
        raise LinkError(f"the vehicle is on {where}, not this machine: a real vehicle is armed only with --arm "
                        "(or a typed confirmation on a terminal)")  # fmt: skip

    async def _takeoff_and_mission(self) -> None:
        assert self.controller is not None and self.mission is not None
        self._anchor()  # the take-off point: where the vehicle stands armed
        self._t_arm = self.vehicle.t_s
        self._liftoff = Liftoff(self.spec.takeoff.liftoff_height_m)
        self.controller.reset()
        self.controller.airborne = False
        self.streaming = "spool"
        self._set_phase("liftoff")
        tk = self.spec.takeoff
        await self._wait(lambda: self.t0 is not None or bool(self._liftoff_failed), tk.liftoff_timeout_s + 5.0,
                         "lift-off")  # fmt: skip
        if self._liftoff_failed:
            self.report.reason = self._liftoff_failed
            await self._disarm()
            self.streaming = None
            return
        mission_end = self.mission.phases[-1].end_s

        def ended() -> bool:
            if self._liftoff_failed:
                return True
            return self.t0 is not None and self.streaming == "law" and \
                self.vehicle.t_s - self.t0 >= min(mission_end, self._land_end_s)  # fmt: skip

        await self._wait(ended, 3600.0, "the end of the mission")
        if not self._liftoff_failed:
            await self._wait(self._touched_down, 30.0, "touchdown")
            self._set_phase("touchdown")
            await self._settle()
            if self._refuted is not None:
                await self._landed_by_autopilot()
                return
        self.streaming = "idle"
        t_td = self.vehicle.t_s
        await self._wait(lambda: self.vehicle.t_s - t_td >= 0.5, 10.0, "idle after touchdown")
        await self._disarm()
        self.streaming = None

    async def _settle(self) -> None:
        """A touchdown the estimate saw and the autopilot has not confirmed (thrust meaning): the collective goes
        down to the minimum over ``SETTLE_S`` instead of at once. On the ground nothing moves and the land
        detector says so; a vehicle still in the air (an estimate that sank below the truth: PX4 SIH's range aid
        put a '1 m' hover at 1.3-2.6 m) falls, and ``_settle_tick`` hands it to the autopilot's LAND."""
        assert self.controller is not None
        if self.controller.climb_to_thrust is not None or self.status.landed_state == LANDED_ON_GROUND:
            return  # a climb rate: the autopilot's own altitude loop lands it; or the autopilot says so already
        self._settle_t0 = self.vehicle.t_s
        self._settle_from = self._last_collective
        self.streaming = "settle"
        await self._wait(lambda: self._refuted is not None or self.status.landed_state == LANDED_ON_GROUND or
                         self.vehicle.t_s - self._settle_t0 >= SETTLE_S + 0.5, 10.0, "the settle on the ground")

    def _settle_tick(self, st: PlaneState) -> None:
        assert self.controller is not None
        if st.v_up_m_s < -FALL_M_S:
            # in the air after all: level at the hover thrust at once, and the autopilot's LAND (which lands on its
            # land detector, not on the height) flies the rest down
            self._refuted = (st.t_s, st.up_m)
            self._send(self.controller.neutral_at(st.yaw_rad))
            self.streaming = None
            self._event("touchdown_refuted", f"falling at {-st.v_up_m_s:.2f} m/s as the thrust went down after a "
                        f"touchdown seen at {st.up_m:.2f} m on the estimate: in the air, the autopilot's LAND lands it")
            self._spawn(self._command_land(), "land-after-refuted-touchdown")
            return
        self._send(self.controller.settle(st, st.t_s - self._settle_t0, self._settle_from))

    async def _landed_by_autopilot(self) -> None:
        """After a refuted touchdown: the autopilot's LAND lands and disarms; how far it still went down (on the
        estimate, whose offset does not change in those seconds) is how far above the ground the estimate said
        'on the ground'."""
        assert self._refuted is not None
        await self._wait(lambda: self.status.landed_state == LANDED_ON_GROUND or not self.status.armed, 60.0,
                         "the autopilot's landing", any_phase=True)  # fmt: skip
        up0 = self._refuted[1]
        self._refuted_drop_m = max(0.0, up0 - self.frame.up_m(self.pos.down_m)) if self.frame and self.pos else 0.0
        await self._wait(lambda: not self.status.armed, 60.0, "disarmed by the autopilot after its landing",
                         any_phase=True)  # fmt: skip
        self._set_phase("disarmed")

    def _touched_down(self) -> bool:
        if self.status.landed_state == LANDED_ON_GROUND:
            return True
        if self.pos is None or self.frame is None:
            return False
        low = self.frame.up_m(self.pos.down_m) < 0.05 and abs(self.pos.vd_m_s) < 0.1
        t = self.pos.t_boot_s
        if not low:
            self._landed_since = None
            return False
        if self._landed_since is None:
            self._landed_since = t
        return t - self._landed_since >= 0.5

    async def _disarm(self) -> None:
        """Disarm on the ground. An autopilot that refuses ("not landed": its land detector disagrees with the
        touchdown seen here) is never forced — a forced disarm of a vehicle still in the air drops it: the
        setpoints stop, its LAND mode takes it down, and its own land detector disarms it."""
        assert self.dialect is not None
        link = patient(self.link, self.clock, self.log, 10.0)
        try:
            await self.dialect.disarm(link)
        except CommandRejectedError as exc:
            said = self.vehicle.last_text()
            note = (f"the autopilot refused to disarm (MAV_RESULT {exc.result}{': ' + said if said else ''}): "
                    "its LAND mode lands and disarms the vehicle")  # fmt: skip
            self.log.warning("%s", note)
            self.report.notes.append(note)
            self.streaming = None
            await self.dialect.land(link)
            await self._wait(lambda: not self.status.armed, 60.0, "disarmed by the autopilot after its landing")
            self._set_phase("disarmed")
            return
        await self._wait(lambda: not self.status.armed, HEARTBEAT_WAIT_S, "disarmed in HEARTBEAT")
        self._set_phase("disarmed")
        # the land detector may say "on the ground" a moment after the disarm (PX4 does)
        deadline = time.monotonic() + 3.0 / self.clock.wall_scale
        while self.status.landed_state != LANDED_ON_GROUND and time.monotonic() < deadline:
            await asyncio.sleep(0.02)

    async def _after_failsafe(self) -> None:
        """After a failsafe the autopilot flies: watch it land and disarm (up to a minute of vehicle time). After
        a mode change the pilot (or a ground station) has the vehicle: nothing to wait for."""
        self.streaming = None
        if any(f.kind == "mode_change" for f in self.report.failsafes):
            return
        if self.phase == "aborted" or self._hold_task is not None:
            await self._aborted()
            return
        deadline = time.monotonic() + 60.0 / self.clock.wall_scale + 5.0
        while time.monotonic() < deadline and self.status.armed:
            await asyncio.sleep(0.05)

    async def _aborted(self) -> None:
        """After an abort (or a failsafe that asked for the hold): until the autopilot shows its hold mode
        (``HEARTBEAT_WAIT_S``), then the flight ends with the vehicle the autopilot's, and the report says where
        it was left."""
        assert self.dialect is not None
        if self._hold_task is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(self._hold_task), self.clock.silence_s(HEARTBEAT_WAIT_S))
        dialect = self.dialect
        with contextlib.suppress(LinkError):
            await self._wait(lambda: not dialect.is_offboard(self.status), HEARTBEAT_WAIT_S, "the hold mode",
                             any_phase=True)  # fmt: skip
        mode, armed = dialect.mode_name(self.status), self.status.armed
        held = not dialect.is_offboard(self.status)
        where = "in the air" if armed and self.status.landed_state != LANDED_ON_GROUND else "on the ground"
        why = f"failsafe {self.report.failsafes[0].kind}" if self.phase != "aborted" and self.report.failsafes else \
            "aborted"  # fmt: skip
        self.report.reason = (
            f"{why}: the vehicle is in the autopilot's {mode} mode, {'armed' if armed else 'disarmed'} {where}"
            + (" (landing it is the pilot's or the ground station's)" if armed else "")
            if held else f"{why}: the autopilot did not confirm its hold mode (mode {mode})"
        )  # fmt: skip
        self.log.warning("%s", self.report.reason)

    async def _stopped_before_arming(self) -> None:
        """The sequence was cancelled by a stop before the vehicle flew under the laws: no setpoint more; an arming
        that may have gone out is undone at once (a second, at most)."""
        self.streaming = None
        self.report.reason = f"stopped before arming ({self._stop_reason}, phase {self.phase})"
        self.log.warning("%s", self.report.reason)
        if self.dialect is not None and (self.status.armed or self.phase in ("offboard", "armed")):
            try:
                await asyncio.wait_for(self.dialect.disarm(self.link), 1.0)
                self.report.notes.append("an arming under way when the stop came was undone (disarmed)")
            except (TimeoutError, LinkError, CommandRejectedError) as exc:
                self.report.notes.append(f"disarm after the stop: {exc or 'no answer within 1 s'}")
        self._set_phase("stopped")

    def _finish(self) -> None:
        r = self.report
        c = self.controller
        if c is not None:
            if c.estimate_hover:
                r.notes.append(f"hover thrust estimated in flight: {c.hover_estimate:.3f}")
            r.trim = {"enabled": float(self.spec.trim.enabled), "roll_deg": math.degrees(c.trim.roll_rad),
                      "thrust_scale": c.trim.thrust_scale, "climb_m_s": c.trim.climb_m_s}  # fmt: skip
        if self._consistency is not None:
            r.velocity_drift_m = self._consistency.worst_m
        r.link = self.linkstats.summary()
        if r.link.get("rtt_ms_p95", 0.0) > LINK_RTT_SHOWN_MS or r.link.get("telemetry_loss", 0.0) > LINK_LOSS_SHOWN:
            r.notes.append(f"the link: round trip p95 {r.link.get('rtt_ms_p95', math.nan):.0f} ms, telemetry loss "
                           f"{100 * r.link.get('telemetry_loss', math.nan):.0f} %: beyond the fault campaign's range "
                           f"(round trip {LINK_RTT_SHOWN_MS:.0f} ms, loss {100 * LINK_LOSS_SHOWN:.0f} %), where the "
                           "gains are not shown to hold")  # fmt: skip
        est = self.spec.control.estimator
        r.estimator = r.estimator or ("the autopilot's velocities" if est in ("auto", "autopilot") else est)
        r.landed = self.status.landed_state == LANDED_ON_GROUND
        r.disarmed = not self.status.armed
        r.counters = dict(self.link.counters)
        far = ""
        if self.mission is not None:
            phases = [Window(p.name, p.start_s, p.end_s) for p in self.mission.phases]
            summarize(r, self.records, phases, self.spec.mission.takeoff_alt_m)
            shares = off_reference_shares(self.records, self.spec.mission.takeoff_alt_m)
            far = far_from_reference(shares, self.spec.mission.takeoff_alt_m) \
                or end_short_of_target(r, self.records, self.spec.mission.takeoff_alt_m)  # fmt: skip
            r.off_reference_share = max(shares)
        if self._refuted is not None:
            off = self._refuted_drop_m
            r.notes.append(f"touchdown seen on the estimate at t={self._refuted[0]:.2f}s, {off:.2f} m above the "
                           "ground (the vehicle fell as the thrust went down; the autopilot's LAND flew the rest)")
            if off > altitude_tolerance_m(self.spec.mission.takeoff_alt_m):
                far = far or (f"the height estimate said 'on the ground' {off:.2f} m above it: the flight's altitudes "
                              "are the estimate's, not the vehicle's")  # fmt: skip
        expected = ["takeoff", "hover", "land", "touchdown", "disarmed"]
        r.ok = all(p in r.phases for p in expected) and r.landed and r.disarmed and not r.failsafes \
            and not r.ground_contacts and not far and not self._liftoff_failed  # fmt: skip
        if not r.ok and not r.reason:
            missing = [p for p in expected if p not in r.phases]
            r.reason = "; ".join(
                ([f"failsafe {r.failsafes[0].kind}"] if r.failsafes else [])
                + ([self._liftoff_failed] if self._liftoff_failed else [])
                + ([f"on the ground {r.ground_contacts} time(s) in flight"] if r.ground_contacts else [])
                + ([far] if far else [])
                + ([f"phases not reached: {', '.join(missing)}"] if missing else [])
                + ([] if r.landed else ["not landed"])
                + ([] if r.disarmed else ["not disarmed"])
            )


class _StoppedError(Exception):
    """The sequence was interrupted by a failsafe or an abort."""


__all__ = ["Flight", "SetpointError"]
