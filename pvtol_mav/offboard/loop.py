"""The control loop: on each state sample, compute, check, send — synchronously, with no await between the sample
and its setpoint and no timer that re-sends an old one. When it stops streaming (a failsafe, an exception, the
end), nothing more is sent and the autopilot's own offboard-loss failsafe acts.

What it streams is a ``Streaming`` state: nothing, ``IDLE`` (level, minimum thrust), ``SPOOL`` (armed on the
ground, the collective ramping until lift-off), ``LAW`` (the chapter's laws along the ``Plan``), ``SETTLE`` (after
a touchdown the estimate saw, the collective down to the minimum over a second, watching for a fall). The
sequence (``sequence.py``) moves it from one to the next; the failsafes (``failsafes.py``) stop it.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import replace

from pvtol_mav.link.connection import LinkBase
from pvtol_mav.link.dialects.sticks import StickReader
from pvtol_mav.link.messages import Message
from pvtol_mav.offboard.consistency import VelocityConsistency
from pvtol_mav.offboard.controller import FALL_M_S, Controller, level_idle
from pvtol_mav.offboard.events import FlightEvents
from pvtol_mav.offboard.frames import PlaneFrame, PlaneState, plane_state
from pvtol_mav.offboard.liftoff import LANDED_ON_GROUND, GroundContact, GroundWander, Liftoff, Touchdown
from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.mission import Mission
from pvtol_mav.offboard.output import SetpointOut
from pvtol_mav.offboard.plan import Plan
from pvtol_mav.offboard.report import Failsafe, Record, Report
from pvtol_mav.offboard.resets import ResetEvent
from pvtol_mav.offboard.response import ResponseDelay
from pvtol_mav.offboard.schedule import GainScheduler
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import FLOWN, LANDING, LEARN_HOVER, UNDER_LAWS, Phase, Streaming
from pvtol_mav.offboard.takeoff import TakeoffShaper
from pvtol_mav.offboard.vehicle import Vehicle

PROGRESS_EVERY = 25  # law setpoints between two progress calls

Trip = Callable[[str, str, bool], None]  # a failsafe: (kind, detail, command the autopilot's LAND)


class ControlLoop:
    def __init__(self, link: LinkBase, spec: FlightSpec, vehicle: Vehicle, report: Report, events: FlightEvents,
                 log: logging.Logger, linkstats: LinkStats | None = None) -> None:  # fmt: skip
        self.spec = spec
        self.vehicle = vehicle
        self.report = report
        self.events = events
        self.log = log
        self.out = SetpointOut(link, lambda: vehicle.t_s, self.tick, spec.vehicle_clock)
        self.streaming = Streaming.OFF
        self.controller: Controller | None = None
        self.plan: Plan | None = None
        self.frame: PlaneFrame | None = None
        self.records: list[Record] = []
        self.stick_reader: StickReader | None = None  # ``sticks`` mode: the autopilot's stick map, from the set-up
        self.trip: Trip = lambda kind, detail, land: None  # the failsafes' (failsafes.py), once they exist
        self.on_refuted: Callable[[], None] = lambda: None  # a touchdown refuted in the air: the autopilot's LAND
        self.liftoff_failed = ""
        self.refuted: tuple[float, float] | None = None  # a touchdown the settle refuted: when, at what height
        self.refuted_drop_m = 0.0  # ... and how far the autopilot's LAND then went down [m]
        tk = spec.takeoff
        self._liftoff = Liftoff(tk.liftoff_height_m)
        self._ground = GroundContact(spec.failsafe.ground_contact_s)
        self._touchdown = Touchdown()
        self.ground_wander = GroundWander()  # the height estimate on the ground before arming
        self._relifts_left = tk.relifts
        self._shaper = TakeoffShaper(tk.replan_dv_m_s, tk.replan_decel_m_s2, brake_max_m_s2=tk.brake_decel_m_s2)
        # estimator "auto": do the autopilot's velocities agree with its positions? (consistency.py)
        self.consistency = VelocityConsistency() if spec.control.estimator == "auto" else None
        self.schedule: GainScheduler | None = None  # the gains for the link measured (schedule.py), when on
        self.linkstats = linkstats or LinkStats()
        self.response: ResponseDelay | None = None  # the attitude's answer to the setpoints (response.py)
        self._last_tick_t = -math.inf
        self._law_setpoints = 0
        self._t_arm = 0.0
        self._ramp_ahead_s = 0.0  # [s] the spool-up's ramp starts this far along (a lift-off again: at the hover's)
        # ArduCopter holds the throttle at zero until its motors have spooled up and its landed state leaves
        # ON_GROUND (docs/guide/flight.md, "Lift-off"): the ramp's clock starts then (None: not yet)
        self.ramp_on_landed_state = False
        self._ramp_t0: float | None = None
        self.liftoff_climb_m_s = 0.0
        self._settle_t0, self._settle_from = 0.0, 0.0  # the settle after touchdown: since [vehicle s], from what

    @property
    def t0(self) -> float | None:
        """Vehicle time of mission time 0 (set at lift-off)."""
        return self.events.mission_t0

    def fly_with(self, controller: Controller, mission: Mission, shape_takeoff: bool,
                 ramp_on_landed_state: bool = False, liftoff_climb_m_s: float = 0.0) -> None:  # fmt: skip
        """The set-up is done: the laws and the mission to fly (``shape_takeoff``: the take-off's replans;
        ``ramp_on_landed_state``: the spool-up's ramp starts when the autopilot's landed state leaves ON_GROUND;
        ``liftoff_climb_m_s``: a lift-off climbs at least this fast too)."""
        self.controller = controller
        self.response = ResponseDelay(controller.inner)
        self.ramp_on_landed_state = ramp_on_landed_state
        self.liftoff_climb_m_s = liftoff_climb_m_s
        self.plan = Plan(mission, self.spec.mission.hover_s)
        self._shaper.enabled = shape_takeoff

    def anchor(self) -> None:
        """The plane's origin at the vehicle, across its heading (the first anchor's heading is kept)."""
        pos, att = self.vehicle.pos, self.vehicle.att
        assert pos is not None and att is not None
        heading = att.yaw_rad if self.frame is None else self.frame.heading_rad
        self.frame = PlaneFrame(pos.north_m, pos.east_m, pos.down_m, heading)

    def state(self) -> PlaneState | None:
        """The vehicle in the plane now (None before the plane is anchored)."""
        pos, att = self.vehicle.pos, self.vehicle.att
        if self.frame is None or pos is None or att is None:
            return None
        return plane_state(self.frame, pos, att)

    # ---- the tick -------------------------------------------------------------------------------------------
    def tick(self) -> None:
        att, pos = self.vehicle.att, self.vehicle.pos
        if pos is not None and not self.vehicle.status.armed and self.streaming is not Streaming.OFF:
            ready = self.vehicle.readiness
            self.ground_wander.watch(pos, ready is not None and ready.instant().ready)
        if self.streaming is Streaming.OFF or att is None:
            if self.streaming is Streaming.OFF:
                self.out.stopped()  # on the vehicle's clock, a lockstep simulator steps on all the same
            return
        if self.controller is None:  # during the set-up: level, minimum thrust, at the current heading
            thrust_min = self.spec.vehicle.limits.thrust_min
            self.out.send(level_idle(att.yaw_rad, thrust_min, thrust_min))
            return
        if self.frame is None:  # before the estimate: level, minimum thrust, at the current heading
            self.out.send(self.controller.idle_at(att.yaw_rad))
            return
        pos = self.vehicle.pos
        assert pos is not None
        period = self.spec.control.period_s
        if pos.t_boot_s - self._last_tick_t < 0.5 * period:
            return  # faster telemetry than the control period: decimate
        dt = min(pos.t_boot_s - self._last_tick_t, 4 * period)
        self._last_tick_t = pos.t_boot_s
        try:
            st = plane_state(self.frame, pos, att)
            if self.streaming is Streaming.IDLE:
                self.out.send(self.controller.idle(st))
            elif self.streaming is Streaming.SETTLE:
                self._settle_tick(st)
            elif self.streaming is Streaming.SPOOL:
                self._spool_tick(st, dt)
            else:
                self._law_tick(st, dt)
        except Exception as exc:  # the controller failed: no more setpoints, the autopilot's failsafe takes over
            self.log.exception("control tick failed; setpoints stop")
            self.trip("controller_exception", repr(exc), False)

    def _spool_tick(self, st: PlaneState, dt: float) -> None:
        assert self.controller is not None
        if self._liftoff.update(st.t_s, st.up_m, self.vehicle.status.landed_state, st.v_up_m_s):
            self._lifted(st)
            self._law_tick(st, dt)
            return
        if st.t_s - self._t_arm > self.spec.takeoff.liftoff_timeout_s:
            self.liftoff_failed = (f"no lift-off within {self.spec.takeoff.liftoff_timeout_s:g} s of arming "
                                   f"(height {st.up_m:.3f} m)")  # fmt: skip
            self.streaming = Streaming.IDLE
            self.out.send(self.controller.idle(st))
            return
        on_ground = self.vehicle.status.landed_state == LANDED_ON_GROUND  # the autopilot's verdict: not integrating
        self.out.send(self.controller.spool(st, self._ramp_s(st.t_s, on_ground), dt, integrating=not on_ground))

    def _ramp_s(self, t_s: float, on_ground: bool) -> float:
        """How far along the spool-up's ramp is [s]: from arming, or (``ramp_on_landed_state``) from when the
        autopilot's landed state left ON_GROUND; plus the ramp's head start."""
        if not self.ramp_on_landed_state:
            return t_s - self._t_arm + self._ramp_ahead_s
        if self._ramp_t0 is None and not on_ground:
            self._ramp_t0 = t_s
        return (0.0 if self._ramp_t0 is None else t_s - self._ramp_t0) + self._ramp_ahead_s

    def _lifted(self, st: PlaneState) -> None:
        """Lift-off: the mission clock starts where the take-off ramp is as high as the vehicle now is."""
        assert self.controller is not None and self.plan is not None
        tau = self.plan.mission.time_at_height(st.up_m)
        first = self.t0 is None
        self.events.mission_t0 = st.t_s - tau
        self.plan.restart()
        if first:
            self.report.liftoff_delay_s = st.t_s - self._t_arm
        else:
            self.records.clear()  # the figures describe the flight after the last lift-off
        self.log.info("lift-off at t=%.2fs (%.3f m, %.2f s after arming)", st.t_s, st.up_m, st.t_s - self._t_arm)
        self.controller.lifted_off(self._ramp_s(st.t_s, self.vehicle.status.landed_state == LANDED_ON_GROUND),
                                   st.up_m)
        self._ground.reset()
        self.streaming = Streaming.LAW

    def _law_tick(self, st: PlaneState, dt: float) -> None:
        assert self.controller is not None and self.plan is not None and self.t0 is not None
        t_m = st.t_s - self.t0
        phase, ff, ref_lat, ref_up = self.plan.reference(t_m)
        if (phase is Phase.TAKEOFF or self._shaper.braking) and not self.plan.replanned:  # a brake ends as begun
            self._shaper.round_trip_s = self.linkstats.round_trip_s(st.t_s)
            if self._shaper.reshape(self.plan.mission, t_m, st, ff):
                phase, ff, ref_lat, ref_up = self.plan.reference(t_m)
            self.report.takeoff_replans = self._shaper.replans
        else:
            self._shaper.brake_m_s2 = None
        braking = self._shaper.brake_m_s2 is not None
        if phase != self.events.phase and phase in UNDER_LAWS:
            self.events.set_phase(phase)
        outside = self.spec.failsafe.outside_fence(st.lat_m, st.along_m, st.up_m)
        if outside:
            self.trip("geofence", outside, True)
            return
        if phase in FLOWN and self._ground.update(st.t_s, st.up_m, ref_up, self.vehicle.status.landed_state):
            self._ground_contact(st, ref_up)
            return
        self._check_velocities(st, phase)
        self.controller.for_phase(integrate=phase in FLOWN, learn_hover=phase in LEARN_HOVER and not braking,
                                  brake_m_s2=self._shaper.brake_m_s2, takeoff=phase is Phase.TAKEOFF)  # fmt: skip
        if self.schedule is not None:
            self.schedule.step(self.controller, st, phase, ref_lat, ref_up)
        tick = self.controller.tick(st, ff, ref_lat, ref_up, dt)
        self.out.send(tick.setpoint)
        if self.response is not None:
            self.response.sent(st.t_s, tick.setpoint.roll_rad, self.linkstats)
        self._law_setpoints += 1
        sp = tick.setpoint
        self.records.append(Record(time.perf_counter(), t_m, phase, st.lat_m, st.up_m, ref_lat, ref_up, st.roll_rad,
                                   sp.roll_rad))  # fmt: skip
        self.events.tick(tick, phase)
        if self._law_setpoints % PROGRESS_EVERY == 0:
            self.events.flying(phase, st)

    def _check_velocities(self, st: PlaneState, phase: Phase) -> None:
        """Estimator "auto": once the autopilot's velocities drift from its positions' rate, the law's derivatives
        come from the positions for the rest of the flight. Watched from the hover on: a take-off's lift-off is
        no steady flight (ArduCopter's SITL holds the vehicle on the ground while its estimate climbs)."""
        c, cc = self.controller, self.consistency
        if cc is None or c is None or phase not in FLOWN or c.estimator is not None:
            return
        if not cc.watch(st, self.vehicle.raw_pos, self.vehicle.pos):
            c.use_position_rates(st)
            self.report.estimator = f"positions (filtered) from t={st.t_s:.2f}s"
            detail = cc.verdict(st.t_s)
            self.report.notes.append(detail)
            self.events.event("estimator", detail)

    def _ground_contact(self, st: PlaneState, ref_up: float) -> None:
        """On the ground while the reference is up: lift off again (``takeoff.relifts`` times), then land. The
        heights of the lift-off again are from where the vehicle sits now, as at arming: the estimate's height on
        the ground is its error then (a GPS-grade height's 0.2-0.6 m), and a hover referenced to the old origin
        would hold the vehicle on the ground, its estimate reading the reference already."""
        assert self.controller is not None
        self.report.ground_contacts += 1
        detail = f"on the ground at t={st.t_s:.2f}s ({st.up_m:.3f} m up, reference {ref_up:.2f} m)"
        if self._relifts_left > 0:
            self._relifts_left -= 1
            self.events.event("ground_contact", f"{detail}: lifting off again")
            self.report.notes.append(f"{detail}: lifted off again, its heights from where it sat")
            self.controller.on_ground()
            self.controller.reset()  # the estimator's last sample is in the old origin's heights
            assert self.frame is not None
            self.frame = replace(self.frame, down0_m=self.frame.down0_m - st.up_m)
            st = replace(st, up_m=0.0)
            # the vehicle flew at about the hover's collective until it sat down: the ramp goes on from there, not
            # from the arming's start below it (PX4 disarms 2 s after its land detector's verdict)
            self._spool_from(st.t_s, self.spec.takeoff.ramp_to_hover_s, gated=True)
            self.events.set_phase(Phase.LIFTOFF)
            self.out.send(self.controller.spool(st, self._ramp_ahead_s, 0.0))
            return
        self.report.failsafes.append(Failsafe("ground_contact", st.t_s, detail))
        self.events.event("ground_contact", f"{detail}: landing")
        self.request_land("ground_contact")
        self._ground.reset()

    # ---- what the sequence sets going -----------------------------------------------------------------------
    def spool_up(self) -> None:
        """Armed where the vehicle stands (the take-off point): ramp the collective up until lift-off."""
        assert self.controller is not None
        self.anchor()
        self.controller.reset()
        self.controller.on_ground()
        if self.schedule is not None:
            self.schedule.at_arming(self.controller, self.vehicle.t_s)
        self._spool_from(self.vehicle.t_s, 0.0, gated=False)

    def _spool_from(self, t_s: float, ramp_ahead_s: float, gated: bool) -> None:
        """The spool-up from ``t_s``, its ramp ``ramp_ahead_s`` along, the lift-off watched for (``gated``: by the
        autopilot's landed state too)."""
        self._t_arm, self._ramp_ahead_s, self._ramp_t0 = t_s, ramp_ahead_s, None
        self._liftoff = Liftoff(self.spec.takeoff.liftoff_height_m, gated=gated, min_climb_m_s=self.liftoff_climb_m_s)
        self.streaming = Streaming.SPOOL

    def mission_ended(self) -> bool:
        """The references have ended under the laws (or the lift-off has failed)."""
        if self.liftoff_failed:
            return True
        return self.t0 is not None and self.plan is not None and self.streaming is Streaming.LAW and \
            self.plan.ended(self.vehicle.t_s - self.t0)  # fmt: skip

    def touched_down(self) -> bool:
        """After the landing's reference has ended (``liftoff.Touchdown``)."""
        landed, pos = self.vehicle.status.landed_state, self.vehicle.pos
        if landed == LANDED_ON_GROUND:
            return True
        return pos is not None and self.frame is not None and \
            self._touchdown.update(pos.t_boot_s, self.frame.up_m(pos.down_m), pos.vd_m_s, landed)  # fmt: skip

    def settle(self) -> bool:
        """A touchdown the estimate saw and the autopilot has not confirmed (thrust meaning): the collective goes
        down to the minimum over ``controller.SETTLE_S`` instead of at once; False when there is nothing to settle
        (a climb rate: the autopilot's own altitude loop lands it; or the autopilot says so already)."""
        assert self.controller is not None
        if self.controller.climb_to_thrust is not None or self.vehicle.status.landed_state == LANDED_ON_GROUND:
            return False
        self._settle_t0, self._settle_from = self.vehicle.t_s, self.out.last_collective
        self.streaming = Streaming.SETTLE
        return True

    def settled_for_s(self) -> float:
        return self.vehicle.t_s - self._settle_t0

    def _settle_tick(self, st: PlaneState) -> None:
        assert self.controller is not None
        if st.v_up_m_s < -FALL_M_S:
            # in the air after all: level at the hover thrust at once, and the autopilot's LAND (which lands on its
            # land detector, not on the height) flies the rest down. A vehicle still in the air: an estimate that
            # sank below the truth (PX4 SIH's range aid put a '1 m' hover at 1.3-2.6 m)
            self.refuted = (st.t_s, st.up_m)
            self.out.send(self.controller.neutral_at(st.yaw_rad))
            self.streaming = Streaming.OFF
            self.events.event("touchdown_refuted", f"falling at {-st.v_up_m_s:.2f} m/s as the thrust went down after "
                              f"a touchdown seen at {st.up_m:.2f} m on the estimate: in the air, the autopilot's LAND "
                              "lands it")  # fmt: skip
            self.on_refuted()
            return
        self.out.send(self.controller.settle(st, st.t_s - self._settle_t0, self._settle_from))

    # ---- what comes from outside ----------------------------------------------------------------------------
    def request_land(self, reason: str = "requested") -> None:
        """Land from where the vehicle is: a smooth descent, holding the lateral position. Still on the ground
        (spooling up): stop there and disarm."""
        if self.streaming is Streaming.SPOOL:
            self.liftoff_failed = f"landing {reason} before lift-off"
            self.streaming = Streaming.IDLE
            return
        st = self.state()
        if self.streaming is not Streaming.LAW or st is None or self.t0 is None or self.plan is None:
            return
        t_m = st.t_s - self.t0
        dur = self.plan.land_from(t_m, st.lat_m, st.up_m)
        self.report.notes.append(f"landing {reason} at t={t_m:.2f}s")
        self.log.info("landing (%s) from %.2f m over %.1f s", reason, st.up_m, dur)

    def set_target(self, lateral_m: float | None, altitude_m: float | None) -> str | None:
        """Move smoothly to a new lateral position and/or altitude, hold it for the mission's hover time, then
        land (``plan.Plan.target``). None when accepted, else the reason."""
        st = self.state()
        if self.streaming is not Streaming.LAW or st is None or self.t0 is None or self.plan is None:
            return "not flying under the laws"
        if self.plan.replanned and self.events.phase in LANDING:
            return "already landing"
        t_m = st.t_s - self.t0
        lat1, up1 = self.plan.target(t_m, lateral_m, altitude_m)
        if sum(n.startswith("new target") for n in self.report.notes) < 10:  # a stream of targets is counted
            self.report.notes.append(f"new target lateral {lat1:.2f} m, altitude {up1:.2f} m at t={t_m:.2f}s")
        return None

    def sticks(self, msg: Message) -> None:
        """The pilot's sticks as the autopilot reads them: its channel map and calibration, read at the set-up."""
        if self.stick_reader is None or self.controller is None:
            return
        reading = self.stick_reader.read(msg)
        self.controller.set_sticks(reading.pitch, reading.yaw, self.vehicle.t_s)

    def on_reset(self, ev: ResetEvent) -> None:
        """An estimator reset. On the ground: re-anchor the plane on the vehicle. In flight: shift the plane by
        the jump (the vehicle did not move; its estimate did), so that nothing lunges, and land from there."""
        self.report.estimate_resets += 1
        self.ground_wander.clear()
        if self.consistency is not None:
            self.consistency.restart()
        pos = self.vehicle.pos
        if self.frame is None or pos is None:
            return  # not anchored yet: the readiness wait starts again (vehicle.py)
        f = self.frame
        detail = f"position estimate stepped {ev.size_m:.2f} m (N {ev.dn_m:.2f}, E {ev.de_m:.2f}, D {ev.dd_m:.2f})"
        if self.streaming is Streaming.LAW and self.controller is not None and self.controller.airborne:
            self.frame = PlaneFrame(f.north0_m + ev.dn_m, f.east0_m + ev.de_m, f.down0_m + ev.dd_m, f.heading_rad)
            self.report.failsafes.append(Failsafe("estimate_reset", ev.t_s, detail))
            self.events.event("estimate_reset", f"{detail} in flight: frame shifted by the jump, landing")
            self.request_land("estimate_reset")
            return
        self.frame = PlaneFrame(pos.north_m, pos.east_m, pos.down_m, f.heading_rad)
        self._liftoff.ground_up_m = 0.0
        self.report.notes.append(f"estimate reset on the ground at t={ev.t_s:.2f}s: {detail}; plane re-anchored")
        self.events.event("estimate_reset", f"{detail} on the ground: plane re-anchored")
