"""The flight: connect, wait for an estimate, stream, enter offboard, arm, take off, hover, follow the trajectory,
land, disarm — and the failsafes around it.

The control tick runs inside the link's receive callback, on each LOCAL_POSITION_NED: compute, check, send — no
await between the sample and its setpoint, and no timer that re-sends an old setpoint. When the tick stops (a
failsafe, an exception, a stale link), nothing more is sent and the autopilot's own offboard-loss failsafe acts.
Logging goes to a sink the caller provides (a queue to a writer thread), never to the disk from here.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.control.reference import Constant, Trajectory, Waypoints
from pvtol_mav.link.connection import CommandRejectedError, LinkBase, LinkError
from pvtol_mav.link.dialects import Dialect, dialect_for
from pvtol_mav.link.dialects.base import (
    IGNORE_BODY_RATES,
    MSG_ATTITUDE,
    MSG_EKF_STATUS_REPORT,
    MSG_EXTENDED_SYS_STATE,
    MSG_LOCAL_POSITION_NED,
    MSG_RC_CHANNELS,
)
from pvtol_mav.link.samples import AttitudeSample, PositionSample, SampleError, VehicleStatus
from pvtol_mav.offboard.controller import Controller, Tick
from pvtol_mav.offboard.frames import PlaneFrame, PlaneState, plane_state
from pvtol_mav.offboard.hooks import FlightObserver
from pvtol_mav.offboard.mission import LAND_TARGET_M, Mission, reference_at
from pvtol_mav.offboard.report import Failsafe, Report, rms
from pvtol_mav.offboard.setpoint import Setpoint, SetpointError
from pvtol_mav.offboard.spec import FlightSpec

MAV_AUTOPILOT_INVALID = 8
LANDED_ON_GROUND = 1
_FROM_AUTOPILOT = frozenset(
    {"LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE", "EKF_STATUS_REPORT", "RC_CHANNELS"}
)


@dataclass
class Record:
    wall_s: float
    t_s: float
    phase: str
    lat_m: float
    up_m: float
    ref_lat_m: float
    ref_up_m: float
    roll_rad: float
    roll_sp_rad: float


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
    ) -> None:
        self.link = link
        self.observer = observer
        self._takeoff = asyncio.Event()
        if spec.mission.autostart:
            self._takeoff.set()
        self.spec = spec
        self.autopilot_choice = autopilot
        self.sink = sink
        self.progress = progress
        self.log = logger or logging.getLogger(__name__)
        self.dialect: Dialect | None = None
        self.status = VehicleStatus()
        self.seen: dict[str, Any] = {}
        self.pos: PositionSample | None = None
        self.att: AttitudeSample | None = None
        self.frame: PlaneFrame | None = None
        self.controller: Controller | None = None
        self.mission: Mission | None = None
        self.streaming: str | None = None  # None, "idle" or "law"
        self.phase = "connect"
        self.report = Report()
        self.records: list[Record] = []
        self.t0: float | None = None
        self._last_tick_t = -math.inf
        self._last_sample_wall = time.monotonic()
        self._last_hb_wall = time.monotonic()
        self._land_traj: Trajectory | None = None
        self._land_end_s = math.inf
        self._target_until = -math.inf
        self._law_setpoints = 0
        self._failed = False
        self._tasks: list[asyncio.Task[Any]] = []
        self._landed_since: float | None = None

    # ---- events ---------------------------------------------------------------------------------------------
    def _set_phase(self, name: str) -> None:
        if name == self.phase:
            return
        self.phase = name
        t = self.pos.t_boot_s if self.pos else 0.0
        self.report.phases.append(name)
        self.report.phase_times_s[name] = t - (self.t0 or t) if self.t0 is not None else 0.0
        self.log.info("phase %s (t=%.2fs)", name, t)
        if self.progress:
            self.progress(name, None)
        if self.observer is not None:
            self.observer.event("phase", name)
            self.observer.status(phase=name)

    def _failsafe(self, kind: str, detail: str, land: bool) -> None:
        """Stop producing setpoints at once; optionally command the autopilot's LAND.

        The autopilot keeps flying the last setpoint until its own loss timeout (PX4: COM_OF_LOSS_T, 1 s). So that
        this is not a strong climb or a hard bank the law happened to ask for, one last level setpoint at the hover
        thrust goes out first (not after a mode change: the vehicle is no longer ours)."""
        t = self.pos.t_boot_s if self.pos else 0.0
        if self.streaming == "law" and kind != "mode_change" and self.controller is not None and self.att is not None:
            try:
                self._send(self.controller.neutral_at(self.att.yaw_rad))
            except Exception:  # the controller may be what failed; silence is then the answer
                self.log.exception("no neutral setpoint")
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
                await self.dialect.land(self.link)
                return
            except (LinkError, CommandRejectedError) as exc:
                self.log.warning("LAND command: %s", exc)
                await asyncio.sleep(0.2)

    def _spawn(self, coro: Any, name: str) -> None:
        self._tasks.append(asyncio.get_running_loop().create_task(coro, name=name))

    # ---- the receive path and the control tick --------------------------------------------------------------
    def on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind in _FROM_AUTOPILOT and (
            self.dialect is None
            or msg.get_srcSystem() != self.link.target_system
            or msg.get_srcComponent() != self.link.target_component
        ):
            self.report.rejected_samples += 1  # before our autopilot's HEARTBEAT, or another system's: not ours
            return
        if kind in _FROM_AUTOPILOT:
            # any message of our autopilot shows it is alive: on a lossy link three HEARTBEATs (1 Hz) in a row
            # go missing far more often than the autopilot does
            self._last_hb_wall = time.monotonic()
        if kind == "HEARTBEAT":
            if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != 1:
                return
            self._last_hb_wall = time.monotonic()
            old = self.status
            self.status = VehicleStatus(msg.autopilot, msg.base_mode, msg.custom_mode, self.status.landed_state)
            if (
                self.observer is not None
                and self.dialect is not None
                and (old.base_mode != msg.base_mode or old.custom_mode != msg.custom_mode)
            ):
                self.observer.status(connected=True, armed=self.status.armed, mode=self.dialect.mode_name(self.status))
            self.seen["HEARTBEAT"] = msg
            if self.streaming == "law" and self.dialect is not None and not self.dialect.is_offboard(self.status):
                # the pilot or a ground station took the vehicle: yield at once
                self._failsafe("mode_change", f"mode is now {self.dialect.mode_name(self.status)}", land=False)
        elif kind == "EXTENDED_SYS_STATE":
            self.status = VehicleStatus(self.status.autopilot, self.status.base_mode, self.status.custom_mode,
                                        msg.landed_state)  # fmt: skip
        elif kind == "EKF_STATUS_REPORT":
            self.seen[kind] = msg
        elif kind == "RC_CHANNELS" and self.controller is not None:
            self._sticks(msg)
        elif kind == "ATTITUDE":
            try:
                att = AttitudeSample(msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                                     msg.pitchspeed, msg.yawspeed)  # fmt: skip
            except SampleError:
                self.report.rejected_samples += 1
                return
            if self.att is not None and not self._plausible_time(att.t_boot_s, self.att.t_boot_s, strict=False):
                self.report.rejected_samples += 1  # out of order, or an implausible jump ahead
                return
            self.att = att
            self.seen[kind] = msg
            if self.frame is None:
                self._tick()  # before a position estimate exists, attitude paces the idle stream
        elif kind == "LOCAL_POSITION_NED":
            try:
                pos = PositionSample(msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            except SampleError:
                self.report.rejected_samples += 1
                return
            if self.pos is not None and not self._plausible_time(pos.t_boot_s, self.pos.t_boot_s):
                self.report.rejected_samples += 1
                return
            self.pos = pos
            self.seen[kind] = msg
            self._last_sample_wall = time.monotonic()
            self._tick()

    def _plausible_time(self, t: float, last: float, strict: bool = True) -> bool:
        """Newer than the last sample, and not further ahead than the wall time since could explain (twice the
        time scale, plus a second): a replayed or forged far-future stamp must not lock out the real stream."""
        if t < last or (strict and t == last):
            return False
        wall = time.monotonic() - self._last_sample_wall
        return t - last <= 2.0 * self.spec.time_scale * wall + 1.0

    def _sticks(self, msg: Any) -> None:
        p = self.spec.pilot
        assert self.controller is not None

        def norm(ch: int) -> float:
            raw = getattr(msg, f"chan{ch}_raw", 0)
            return 0.0 if not 900 <= raw <= 2100 else max(-1.0, min(1.0, (raw - 1500) / 500.0))

        self.controller.sticks.pitch = norm(p.pitch_channel)
        self.controller.sticks.yaw = norm(p.yaw_channel)

    def _tick(self) -> None:
        if self.streaming is None or self.controller is None or self.att is None:
            return
        if self.frame is None:  # before the estimate: level, minimum thrust, at the current heading
            self._send(self.controller.idle_at(self.att.yaw_rad), self.att.t_boot_s)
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
                return
            self._law_tick(st, dt)
        except Exception as exc:  # the controller failed: no more setpoints, the autopilot's failsafe takes over
            self._failed = True
            self.log.exception("control tick failed; setpoints stop")
            self._failsafe("controller_exception", repr(exc), land=False)

    def _law_tick(self, st: PlaneState, dt: float) -> None:
        assert self.controller is not None and self.mission is not None and self.t0 is not None
        t_m = st.t_s - self.t0
        phase, ff, ref_lat, ref_up = self._reference(t_m)
        if phase != self.phase and phase in ("takeoff", "hover", "trajectory", "target", "land", "touchdown"):
            self._set_phase(phase)
        fs = self.spec.failsafe
        if abs(st.lat_m) > fs.fence_lateral_m or abs(st.along_m) > fs.fence_along_m or st.up_m > fs.fence_alt_m:
            self._failsafe("geofence", f"lateral {st.lat_m:.2f} m, along {st.along_m:.2f} m, up {st.up_m:.2f} m",
                           land=True)  # fmt: skip
            return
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

    def _reference(self, t_m: float) -> tuple[str, FeedForward, float, float]:
        assert self.mission is not None
        if self._land_traj is not None:
            ff, lat, up = reference_at(self._land_traj, t_m, self.mission.scaling)
            if t_m < self._target_until:
                return "target", ff, lat, up
            return ("land" if t_m < self._land_end_s else "touchdown"), ff, lat, up
        ff, lat, up = self.mission.at(t_m)
        return self.mission.phase_at(t_m), ff, lat, up

    def _send(self, sp: Setpoint, t_s: float | None = None) -> None:
        t = t_s if t_s is not None else (self.pos.t_boot_s if self.pos else 0.0)
        ms = int(t * 1000) & 0xFFFFFFFF
        link = self.link
        link.send(link.mav.set_attitude_target_encode(
            ms, link.target_system, link.target_component, IGNORE_BODY_RATES, list(sp.q), sp.roll_rate_rad_s, 0.0,
            0.0, sp.thrust,
        ))  # fmt: skip

    # ---- commands from outside (signals, MQTT) --------------------------------------------------------------
    def request_land(self, reason: str = "requested") -> None:
        """Land from where the vehicle is: a smooth descent, holding the lateral position."""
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
        self.report.notes.append(f"new target lateral {lat1:.2f} m, altitude {up1:.2f} m at t={t_m:.2f}s")
        return None

    def abort_to_hold(self) -> None:
        """Stop streaming and hand the vehicle to the autopilot's hold mode."""
        self.streaming = None
        self.report.notes.append("aborted to the autopilot's hold mode")
        if self.dialect is not None:
            self._spawn(self.dialect.hold(self.link), "hold")
        self._set_phase("aborted")

    # ---- the sequence ---------------------------------------------------------------------------------------
    async def _wait(self, cond: Callable[[], bool], timeout_vehicle_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_vehicle_s / self.spec.time_scale + 5.0
        while not cond():
            if self.phase in ("failsafe", "aborted"):
                raise _StoppedError()
            if time.monotonic() > deadline:
                raise LinkError(f"timed out waiting for {what}")
            await asyncio.sleep(0.01)

    def _vehicle_time(self) -> float:
        return self.pos.t_boot_s if self.pos else 0.0

    async def _watchdog(self) -> None:
        fs, k = self.spec.failsafe, self.spec.time_scale
        while True:
            await asyncio.sleep(0.02)
            now = time.monotonic()
            # in flight only: before take-off a missing estimate is the sequence's business (it times out)
            if self.streaming == "law" and now - self._last_sample_wall > fs.telemetry_timeout_s / k:
                self._failsafe("telemetry_stale", f"no LOCAL_POSITION_NED for {fs.telemetry_timeout_s:g} s",
                               land=True)  # fmt: skip
            if self.streaming == "law" and now - self._last_hb_wall > fs.heartbeat_timeout_s / k:
                self._failsafe("heartbeat_lost", f"nothing from the autopilot for {fs.heartbeat_timeout_s:g} s",
                               land=False)  # fmt: skip

    async def _heartbeats(self) -> None:
        while True:
            self.link.heartbeat()
            await asyncio.sleep(1.0)

    async def run(self) -> Report:
        unsubscribe = self.link.subscribe(self.on_message)
        self._spawn(self._heartbeats(), "heartbeat")
        try:
            await self._sequence()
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

    async def _sequence(self) -> None:
        hb = await self.link.wait_for("HEARTBEAT", lambda m: m.autopilot != MAV_AUTOPILOT_INVALID and
                                      m.get_srcComponent() == 1, timeout_s=15.0)  # fmt: skip
        self.link.target_system = hb.get_srcSystem()
        self.dialect = dialect_for(hb.autopilot if self.autopilot_choice == "auto" else self.autopilot_choice)
        self.link.bytewise_ints = self.dialect.bytewise_ints
        self.report.autopilot = self.dialect.name
        self._set_phase("connected")
        period = self.spec.control.period_s
        for msg_id, interval in ((MSG_LOCAL_POSITION_NED, period), (MSG_ATTITUDE, period),
                                 (MSG_EXTENDED_SYS_STATE, 0.2)):  # fmt: skip
            await self.link.set_message_interval(msg_id, interval)
        if self.spec.pilot.mode == "sticks":
            await self.link.set_message_interval(MSG_RC_CHANNELS, 0.05)
        if self.dialect.name == "ardupilot":
            await self.link.set_message_interval(MSG_EKF_STATUS_REPORT, 0.5)
        self.report.notes += await self.dialect.configure(self.link)
        hover_spec = self.spec.vehicle.hover_thrust
        hover = float(await self.link.read_param(self.dialect.hover_param)) if hover_spec in ("param", "estimate") \
            else float(hover_spec)  # fmt: skip
        self.report.notes.append(f"hover thrust {hover:.3f} ({hover_spec})")
        dialect = self.dialect
        climb_mode = dialect.name == "ardupilot" and not dialect.tilt_compensated_by_autopilot
        self.controller = Controller(
            self.spec, hover, level_thrust=dialect.tilt_compensated_by_autopilot,
            climb_to_thrust=(lambda c: dialect.thrust_field(0.0, c)) if climb_mode else None,
        )  # fmt: skip
        self.mission = Mission(self.spec.mission, self.controller.scaling)
        # idle setpoints from now on: PX4 wants a stream before OFFBOARD, ArduPilot ignores them until GUIDED
        self.streaming = "idle"
        self._last_sample_wall = time.monotonic()
        self._tick()
        self._spawn(self._watchdog(), "watchdog")
        await self._wait(lambda: self.dialect is not None and self.dialect.estimate_ready(self.seen), 120.0,
                         "a valid state estimate")  # fmt: skip
        assert self.pos is not None and self.att is not None
        self.frame = PlaneFrame(self.pos.north_m, self.pos.east_m, self.pos.down_m, self.att.yaw_rad)
        self._set_phase("estimate")
        t_stream = self._vehicle_time()
        await self._wait(lambda: self._vehicle_time() - t_stream >= 1.0, 10.0, "a second of streaming")
        self._set_phase("streaming")
        if not self._takeoff.is_set():
            self._set_phase("waiting for take-off")
            await self._wait(self._takeoff.is_set, 3600.0, "a take-off command")
        await self.dialect.enter_offboard(self.link)
        await self._wait(lambda: self.dialect is not None and self.dialect.is_offboard(self.status), 5.0,
                         "the offboard mode in HEARTBEAT")  # fmt: skip
        self._set_phase("offboard")
        await self.dialect.arm(self.link)
        await self._wait(lambda: self.status.armed, 5.0, "armed in HEARTBEAT")
        self._set_phase("armed")
        self.t0 = self._vehicle_time()
        self.controller.reset()
        self.streaming = "law"
        mission_end = self.mission.phases[-1].end_s
        await self._wait(lambda: self._vehicle_time() - self.t0 >= min(mission_end, self._land_end_s)
                         if self.t0 is not None else False, 3600.0, "the end of the mission")  # fmt: skip
        await self._wait(self._touched_down, 30.0, "touchdown")
        self._set_phase("touchdown")
        self.streaming = "idle"
        t_td = self._vehicle_time()
        await self._wait(lambda: self._vehicle_time() - t_td >= 0.5, 10.0, "idle after touchdown")
        await self._disarm()
        self.streaming = None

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
        assert self.dialect is not None
        try:
            await self.dialect.disarm(self.link)
        except CommandRejectedError:
            await self.dialect.disarm(self.link, force=True)
        await self._wait(lambda: not self.status.armed, 5.0, "disarmed in HEARTBEAT")
        self._set_phase("disarmed")

    async def _after_failsafe(self) -> None:
        """After a failsafe the autopilot flies: watch it land and disarm (up to a minute of vehicle time). After
        a mode change the pilot (or a ground station) has the vehicle: nothing to wait for."""
        self.streaming = None
        if any(f.kind == "mode_change" for f in self.report.failsafes):
            return
        deadline = time.monotonic() + 60.0 / self.spec.time_scale + 5.0
        while time.monotonic() < deadline and self.status.armed:
            await asyncio.sleep(0.05)

    def _finish(self) -> None:
        r = self.report
        if self.controller is not None and self.controller.estimate_hover:
            r.notes.append(f"hover thrust estimated in flight: {self.controller.hover_estimate:.3f}")
        r.landed = self.status.landed_state == LANDED_ON_GROUND
        r.disarmed = not self.status.armed
        r.counters = dict(self.link.counters)
        recs = self.records
        if self.mission is not None and recs:
            phases = {p.name: p for p in self.mission.phases}
            hv = phases["hover"]
            win = [x for x in recs if hv.start_s + 2.0 <= x.t_s < hv.end_s]
            r.hover_rms_lateral_m = rms([x.lat_m - x.ref_lat_m for x in win])
            r.hover_rms_altitude_m = rms([x.up_m - x.ref_up_m for x in win])
            last = phases.get("trajectory", hv)
            tail = [x for x in recs if last.end_s - 1.0 <= x.t_s < last.end_s]
            if tail:
                r.final_error_lateral_m = sum(abs(x.lat_m - x.ref_lat_m) for x in tail) / len(tail)
                r.final_error_altitude_m = sum(abs(x.up_m - x.ref_up_m) for x in tail) / len(tail)
            if "trajectory" in phases:
                tr = phases["trajectory"]
                seg = [x for x in recs if tr.start_s <= x.t_s < tr.end_s]
                outside = [x.t_s for x in seg if abs(x.lat_m - x.ref_lat_m) >= 0.05]
                r.step_settling_time_s = (outside[-1] - tr.start_s) if outside else 0.0
            r.max_roll_deg = math.degrees(max(abs(x.roll_rad) for x in recs))
            r.max_tilt_setpoint_deg = math.degrees(max(abs(x.roll_sp_rad) for x in recs))
            span = recs[-1].t_s - recs[0].t_s
            r.setpoint_rate_hz = (len(recs) - 1) / span if span > 0 else math.nan
            walls = sorted(b.wall_s - a.wall_s for a, b in itertools.pairwise(recs))
            if len(walls) > 10:
                med = walls[len(walls) // 2]
                dev = sorted(abs(w - med) for w in walls)
                r.setpoint_jitter_p99_ms = dev[int(0.99 * (len(dev) - 1))] * 1e3
        expected = ["takeoff", "hover", "land", "touchdown", "disarmed"]
        r.ok = all(p in r.phases for p in expected) and r.landed and r.disarmed and not r.failsafes
        if not r.ok and not r.reason:
            missing = [p for p in expected if p not in r.phases]
            r.reason = "; ".join(
                ([f"failsafe {r.failsafes[0].kind}"] if r.failsafes else [])
                + ([f"phases not reached: {', '.join(missing)}"] if missing else [])
                + ([] if r.landed else ["not landed"])
                + ([] if r.disarmed else ["not disarmed"])
            )


class _StoppedError(Exception):
    """The sequence was interrupted by a failsafe or an abort."""


__all__ = ["Flight", "SetpointError"]
