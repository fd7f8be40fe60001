"""The autopilots' OWN position controllers flying the service's mission, from a cold boot of the real SITL.

The mission is the one the offboard service flies: take-off to 1 m, hover 12 s, a 2 m lateral step to the right
of the take-off heading held 12 s, land, disarm. The figures are the service's report's, computed by its own
``pvtol_mav.offboard.report.summarize`` under its names, from LOCAL_POSITION_NED (the autopilot's estimate, as in
the service's report) relative to the take-off point and heading:

- ``lateral = -sin(h)·dN + cos(h)·dE`` and ``up = -dD`` (``h``: heading at take-off);
- the phases: take-off from the take-off command, hover from the vehicle first at 95 % of 1 m to the step command
  (12 s later), the step (the report's ``trajectory``) to the end of its hold; references 0 m lateral and 1 m up,
  then 2 m lateral;
- ``hover_rms_lateral_m``, ``hover_rms_altitude_m``, ``steady_lateral_offset_m``, ``takeoff_overshoot_m``,
  ``step_settling_time_s``, ``final_error_lateral_m``: the report's figures (``summarize``), ``step_settled`` False
  when the last sample outside the 5 cm band is the step's last one;
- ``boot_to_ready_s``: the vehicle's boot clock when it is armed.

ArduCopter: GUIDED, arm (retried while "PreArm: …"), MAV_CMD_NAV_TAKEOFF 1 m, SET_POSITION_TARGET_LOCAL_NED at
10 Hz, LAND. PX4 SIH: waits for GPS fusion (the local frame jumps when it starts), OFFBOARD position setpoints at
20 Hz (its own climb is the take-off), AUTO.LAND. Every PX4 run holds ``/tmp/px4-sitl.lock`` (one PX4 SITL per
machine). Usage: ``python -m benchmarks.native_flights ardupilot|px4 [--speedup S] [--params KEY=VALUE ...]``.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # after MAVLINK20 is set

from benchmarks.real_sitl import arducopter, px4_sih
from pvtol_mav.offboard.report import Record, Report, Window, summarize

log = logging.getLogger(__name__)

MAV = mavutil.mavlink
PX4_LOCK = Path("/tmp/px4-sitl.lock")
SOURCE_SYSTEM, SOURCE_COMPONENT = 255, 190
TARGET_SYSTEM, TARGET_COMPONENT = 1, 1

TAKEOFF_ALT_M = 1.0
HOVER_S = 12.0
STEP_M = 2.0
STEP_S = 12.0
REACHED_FRACTION = 0.95

TYPE_MASK_POSITION = 0x0DF8  # position only: velocity, acceleration, yaw and yaw rate ignored
TYPE_MASK_POSITION_YAW = 0x09F8  # position and yaw
PX4_PREARM_HEALTH = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK
PX4_ESTIMATOR_GOOD = 0x3F  # attitude, velocity horiz/vert, pos horiz rel/abs, pos vert abs
PX4_CONST_POS_MODE = 0x80
PX4_MAIN_OFFBOARD, PX4_MAIN_AUTO, PX4_SUB_LAND = 6, 4, 6
COPTER_GUIDED, COPTER_LAND = 4, 9

STREAMS_HZ = {
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    MAV.MAVLINK_MSG_ID_HEARTBEAT: 2.0,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
}
PX4_EXTRA_STREAMS_HZ = {MAV.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 5.0}


class FlightError(Exception):
    """A step of the flight failed or timed out; the message is the report's ``reason``."""


@dataclass(frozen=True)
class Sample:
    """One LOCAL_POSITION_NED: vehicle time [s] and position [m]."""

    t: float
    n: float
    e: float
    d: float


@dataclass
class Timeline:
    """Vehicle times [s] of the mission's events (None: not reached)."""

    armed: float | None = None
    takeoff: float | None = None
    hover_start: float | None = None
    step: float | None = None
    step_end: float | None = None
    land: float | None = None
    disarmed: float | None = None


@dataclass(frozen=True)
class Frame:
    """The take-off point and heading: the origin of ``lateral`` and ``up``."""

    n0: float
    e0: float
    d0: float
    heading: float

    def lateral(self, s: Sample) -> float:
        return -math.sin(self.heading) * (s.n - self.n0) + math.cos(self.heading) * (s.e - self.e0)

    def up(self, s: Sample) -> float:
        return -(s.d - self.d0)

    def target(self, lateral_m: float, up_m: float) -> tuple[float, float, float]:
        """NED position of a point ``lateral_m`` to the right and ``up_m`` above the take-off point."""
        return (
            self.n0 - math.sin(self.heading) * lateral_m,
            self.e0 + math.cos(self.heading) * lateral_m,
            self.d0 - up_m,
        )


@dataclass
class Vehicle:
    """A pymavlink link to the autopilot, its latest state, and a periodic position setpoint."""

    conn: Any
    speedup: float
    samples: list[Sample] = field(default_factory=list)
    armed: bool = False
    custom_mode: int = -1
    heartbeat_seen: bool = False
    system_status: int = MAV.MAV_STATE_UNINIT
    landed_state: int = MAV.MAV_LANDED_STATE_UNDEFINED
    yaw: float | None = None
    clock_s: float = 0.0
    health: int = 0
    estimator_flags: int = 0
    statustexts: list[str] = field(default_factory=list)
    acks: dict[int, int] = field(default_factory=dict)
    setpoint: tuple[float, float, float, float] | None = None
    setpoint_hz: float = 10.0
    setpoint_mask: int = TYPE_MASK_POSITION
    _next_setpoint: float = 0.0
    _next_heartbeat: float = 0.0

    # --- receiving -------------------------------------------------------------------------------------------

    def handle(self, m: Any) -> None:
        """Update the state from one message of the autopilot."""
        if m.get_srcSystem() != TARGET_SYSTEM:
            return
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.clock_s = max(self.clock_s, m.time_boot_ms / 1e3)
            self.samples.append(Sample(m.time_boot_ms / 1e3, m.x, m.y, m.z))
        elif kind == "ATTITUDE":
            self.clock_s = max(self.clock_s, m.time_boot_ms / 1e3)
            self.yaw = m.yaw
        elif kind == "HEARTBEAT":
            if m.get_srcComponent() == TARGET_COMPONENT and m.type != MAV.MAV_TYPE_GCS:
                self.heartbeat_seen = True
                self.armed = bool(m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
                self.custom_mode = m.custom_mode
                self.system_status = m.system_status
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif kind == "SYS_STATUS":
            self.health = m.onboard_control_sensors_health
        elif kind == "ESTIMATOR_STATUS":
            self.estimator_flags = m.flags
        elif kind == "STATUSTEXT":
            text = m.text.rstrip("\x00")
            self.statustexts.append(text)
            log.info("STATUSTEXT: %s", text)
        elif kind == "COMMAND_ACK" and m.result != MAV.MAV_RESULT_IN_PROGRESS:
            self.acks[m.command] = m.result

    def spin(self, until: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Read messages, stream setpoints and heartbeats until ``until()`` holds; FlightError after
        ``timeout_s`` of wall time."""
        deadline = time.monotonic() + timeout_s
        while not until():
            now = time.monotonic()
            if now >= deadline:
                raise FlightError(f"timeout ({timeout_s:.0f} s) waiting for {what}")
            self._tick(now)
            m = self.conn.recv_match(blocking=True, timeout=min(0.005, deadline - now))
            while m is not None:
                self.handle(m)
                m = self.conn.recv_match(blocking=False)

    def wait_vehicle_time(self, seconds: float, what: str) -> None:
        """Spin for ``seconds`` of vehicle time."""
        end = self.clock_s + seconds
        self.spin(lambda: self.clock_s >= end, seconds / self.speedup * 2.0 + 10.0, what)

    def wall(self, vehicle_s: float) -> float:
        """A wall-clock timeout for ``vehicle_s`` of vehicle time, with slack for a loaded machine."""
        return vehicle_s / self.speedup * 1.5 + 5.0

    # --- sending ---------------------------------------------------------------------------------------------

    def _tick(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            self.conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, MAV.MAV_STATE_ACTIVE)
        if self.setpoint is not None and now >= self._next_setpoint:
            self._next_setpoint = now + 1.0 / (self.setpoint_hz * self.speedup)
            n, e, d, yaw = self.setpoint
            self.conn.mav.set_position_target_local_ned_send(
                int(self.clock_s * 1e3) & 0xFFFFFFFF, TARGET_SYSTEM, TARGET_COMPONENT, MAV.MAV_FRAME_LOCAL_NED,
                self.setpoint_mask, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0,
            )  # fmt: skip

    def command(self, cmd: int, *params: float, tries: int = 3, ack_timeout_s: float = 1.5) -> int | None:
        """COMMAND_LONG ``cmd``; its COMMAND_ACK result, None when none came after ``tries`` sends."""
        p = [*params, *([0.0] * (7 - len(params)))]
        for attempt in range(tries):
            self.acks.pop(cmd, None)
            self.conn.mav.command_long_send(TARGET_SYSTEM, TARGET_COMPONENT, cmd, attempt, *p)
            with contextlib.suppress(FlightError):
                self.spin(lambda: cmd in self.acks, ack_timeout_s, f"COMMAND_ACK {cmd}")
                return self.acks[cmd]
        return None

    def request_streams(self, rates_hz: dict[int, float]) -> None:
        """SET_MESSAGE_INTERVAL (511) for each message id."""
        for msg_id, hz in rates_hz.items():
            result = self.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
            log.debug("message %d at %.0f Hz: ack %s", msg_id, hz, result)

    def arm(self, retry_s: float, every_s: float = 2.0, ready: Callable[[], bool] | None = None) -> float:
        """Arm, retrying every ``every_s`` (vehicle time) while refused, for ``retry_s`` of vehicle time. A round
        where ``ready()`` is False (it may act, e.g. set the mode) sends no arming command. Returns the vehicle
        time of the accepted command."""
        t_end = self.clock_s + retry_s
        deadline = time.monotonic() + self.wall(retry_s)
        result: int | None = None
        while True:
            if ready is None or ready():
                result = self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if result == MAV.MAV_RESULT_ACCEPTED:
                    t_armed = self.clock_s
                    with contextlib.suppress(FlightError):
                        self.spin(lambda: self.armed, self.wall(3.0), "armed in HEARTBEAT")
                        return t_armed
            if self.clock_s >= t_end or time.monotonic() >= deadline:
                raise FlightError(f"arming refused (last ack {result}; {self.last_refusal()})")
            self.wait_vehicle_time(every_s, "arming retry")

    def last_refusal(self) -> str:
        """The latest pre-arm complaint of the autopilot, if any."""
        for text in reversed(self.statustexts):
            if "prearm" in text.lower() or "preflight" in text.lower() or "arm" in text.lower():
                return text
        return "no pre-arm message"

    def wait_disarmed(self, vehicle_s: float) -> None:
        """Wait until HEARTBEAT says disarmed."""
        self.spin(lambda: not self.armed, self.wall(vehicle_s), "disarm after landing")

    def position(self) -> Sample:
        if not self.samples:
            raise FlightError("no LOCAL_POSITION_NED")
        return self.samples[-1]

    def take_off_frame(self) -> Frame:
        """The current position and heading as the mission's frame."""
        s = self.position()
        if self.yaw is None:
            raise FlightError("no ATTITUDE")
        return Frame(s.n, s.e, s.d, self.yaw)


# --- the mission ----------------------------------------------------------------------------------------------


def _set_target(v: Vehicle, frame: Frame, lateral_m: float, up_m: float) -> None:
    n, e, d = frame.target(lateral_m, up_m)
    v.setpoint = (n, e, d, frame.heading)


def _climb_and_hold(v: Vehicle, frame: Frame, tl: Timeline) -> None:
    """Wait for the climb to 95 % of the take-off altitude, then hover and hold the step (position targets)."""
    v.spin(
        lambda: bool(v.samples) and frame.up(v.samples[-1]) >= REACHED_FRACTION * TAKEOFF_ALT_M,
        v.wall(30.0),
        "take-off altitude",
    )
    tl.hover_start = v.samples[-1].t
    log.info("at %.2f m: hover", frame.up(v.samples[-1]))
    _set_target(v, frame, 0.0, TAKEOFF_ALT_M)
    v.wait_vehicle_time(HOVER_S, "hover")
    tl.step = v.clock_s
    log.info("step %.1f m to the right", STEP_M)
    _set_target(v, frame, STEP_M, TAKEOFF_ALT_M)
    v.wait_vehicle_time(STEP_S, "step")
    tl.step_end = v.clock_s


def _finish_landing(v: Vehicle, tl: Timeline) -> None:
    """Wait for the autopilot's landing to end in a disarm, then for a fresh EXTENDED_SYS_STATE."""
    v.wait_disarmed(60.0)
    tl.disarmed = v.clock_s
    log.info("disarmed")
    with contextlib.suppress(FlightError):
        v.wait_vehicle_time(0.5, "landed state")


def _copter_takeoff(v: Vehicle, retry_s: float = 5.0) -> None:
    """MAV_CMD_NAV_TAKEOFF to 1 m, retried every 0.5 s (vehicle time) while refused."""
    t_end = v.clock_s + retry_s
    while True:
        result = v.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, TAKEOFF_ALT_M)
        if result == MAV.MAV_RESULT_ACCEPTED:
            return
        log.info("NAV_TAKEOFF refused (ack %s)", result)
        if v.clock_s >= t_end:
            raise FlightError(f"NAV_TAKEOFF refused (ack {result}; {v.last_refusal()})")
        v.wait_vehicle_time(0.5, "take-off retry")


def _copter_guided_with_position(v: Vehicle) -> bool:
    """True when in GUIDED with a position estimate; otherwise asks for GUIDED (the end of ArduCopter's boot
    resets the mode, and GUIDED is refused until the EKF has a position)."""
    if v.custom_mode != COPTER_GUIDED:
        result = v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_GUIDED)
        with contextlib.suppress(FlightError):
            v.spin(lambda: v.custom_mode == COPTER_GUIDED, v.wall(1.0), "GUIDED in HEARTBEAT")
        log.info("GUIDED requested (ack %s): mode %d", result, v.custom_mode)
    return v.custom_mode == COPTER_GUIDED and bool(v.samples) and v.yaw is not None


def _fly_arducopter_mission(v: Vehicle, tl: Timeline) -> Frame:
    """GUIDED, arm, NAV_TAKEOFF, position targets, LAND. Returns the take-off frame."""
    v.spin(lambda: v.system_status >= MAV.MAV_STATE_STANDBY, 60.0, "HEARTBEAT in standby (boot finished)")
    v.request_streams(STREAMS_HZ)
    tl.armed = v.arm(120.0, ready=lambda: _copter_guided_with_position(v))
    if v.custom_mode != COPTER_GUIDED:
        v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        raise FlightError(f"armed in mode {v.custom_mode}, not GUIDED: disarmed")
    frame = v.take_off_frame()
    log.info("armed at %.1f s, heading %.1f deg", tl.armed, math.degrees(frame.heading))
    _copter_takeoff(v)
    tl.takeoff = v.clock_s
    _climb_and_hold(v, frame, tl)
    v.setpoint = None
    result = v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_LAND)
    if result != MAV.MAV_RESULT_ACCEPTED:
        raise FlightError(f"LAND refused (ack {result})")
    tl.land = v.clock_s
    log.info("LAND")
    _finish_landing(v, tl)
    return frame


def _px4_ready(v: Vehicle) -> bool:
    return (
        v.estimator_flags & PX4_ESTIMATOR_GOOD == PX4_ESTIMATOR_GOOD
        and not v.estimator_flags & PX4_CONST_POS_MODE
        and bool(v.health & PX4_PREARM_HEALTH)
    )


def _wait_px4_ready(v: Vehicle, hold_s: float = 3.0, timeout_s: float = 150.0) -> None:
    """Wait until GPS is fused (ESTIMATOR_STATUS) and pre-arm checks pass (SYS_STATUS), both for ``hold_s``."""
    since: list[float] = []  # vehicle time since when the conditions hold (empty: they do not)

    def held() -> bool:
        if not _px4_ready(v):
            since.clear()
            return False
        if not since:
            since.append(v.clock_s)
        return v.clock_s - since[0] >= hold_s

    v.spin(held, v.wall(timeout_s), "PX4 estimator (GPS fusion) and pre-arm checks")


def _px4_main_mode(v: Vehicle) -> int:
    return (v.custom_mode >> 16) & 0xFF


def _fly_px4_mission(v: Vehicle, tl: Timeline) -> Frame:
    """Wait for GPS fusion, OFFBOARD with position setpoints (its climb is the take-off), AUTO.LAND."""
    v.setpoint_hz, v.setpoint_mask = 20.0, TYPE_MASK_POSITION_YAW
    v.spin(lambda: v.heartbeat_seen, 30.0, "HEARTBEAT")
    v.request_streams(STREAMS_HZ | PX4_EXTRA_STREAMS_HZ)
    _wait_px4_ready(v)
    frame = v.take_off_frame()
    log.info("ready at %.1f s, heading %.1f deg", v.clock_s, math.degrees(frame.heading))
    _set_target(v, frame, 0.0, 0.0)
    v.wait_vehicle_time(1.0, "setpoint stream before OFFBOARD")
    result = v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD)
    if result != MAV.MAV_RESULT_ACCEPTED:
        raise FlightError(f"OFFBOARD refused (ack {result}; {v.last_refusal()})")
    v.spin(lambda: _px4_main_mode(v) == PX4_MAIN_OFFBOARD, v.wall(3.0), "OFFBOARD in HEARTBEAT")
    tl.armed = v.arm(30.0)
    log.info("armed at %.1f s: take-off", tl.armed)
    _set_target(v, frame, 0.0, TAKEOFF_ALT_M)
    tl.takeoff = v.clock_s
    _climb_and_hold(v, frame, tl)
    result = v.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_AUTO, PX4_SUB_LAND)
    if result != MAV.MAV_RESULT_ACCEPTED:
        raise FlightError(f"AUTO.LAND refused (ack {result})")
    tl.land = v.clock_s
    v.setpoint = None
    log.info("AUTO.LAND")
    _finish_landing(v, tl)
    return frame


# --- figures --------------------------------------------------------------------------------------------------


# the report's figures that the native flights have (the rest need the service's own ticks)
FIGURES = ("hover_rms_lateral_m", "hover_rms_altitude_m", "takeoff_overshoot_m", "step_settling_time_s",
           "steady_lateral_offset_m", "final_error_lateral_m")  # fmt: skip


def _records(samples: list[Sample], frame: Frame, tl: Timeline) -> list[Record]:
    """The samples from the take-off command to the step's end as the report's records (phase and reference)."""
    assert tl.hover_start is not None and tl.step is not None
    start = tl.hover_start if tl.takeoff is None else tl.takeoff
    end = tl.step if tl.step_end is None else tl.step_end
    out = []
    for s in samples:
        if not start <= s.t < end:
            continue
        phase = "takeoff" if s.t < tl.hover_start else "hover" if s.t < tl.step else "trajectory"
        ref_lat = STEP_M if phase == "trajectory" else 0.0
        out.append(Record(s.t, s.t, phase, frame.lateral(s), frame.up(s), ref_lat, TAKEOFF_ALT_M, 0.0, 0.0))
    return out


def figures(samples: list[Sample], frame: Frame | None, tl: Timeline) -> dict[str, Any]:
    """The report's figures (``summarize``, its names) from the estimate's samples, the take-off frame and the
    mission's event times; None where not measured."""
    out: dict[str, Any] = dict.fromkeys((*FIGURES, "step_settled"))
    if frame is None or tl.hover_start is None or tl.step is None:
        return out
    recs = _records(samples, frame, tl)
    step = [x for x in recs if x.phase == "trajectory"]
    phases = [Window("hover", tl.hover_start, tl.step)]
    if step and tl.step_end is not None:
        phases.append(Window("trajectory", tl.step, tl.step_end))
    r = Report()
    summarize(r, recs, phases, TAKEOFF_ALT_M)
    for key in FIGURES:
        if len(phases) == 1 and key in ("step_settling_time_s", "final_error_lateral_m"):
            continue  # summarize's final error would be the hover's
        v = getattr(r, key)
        out[key] = None if v != v else v  # NaN: not measured
    if len(phases) == 2:
        out["step_settled"] = r.step_settling_time_s < step[-1].t_s - tl.step
    return out


def _report(autopilot: str, v: Vehicle | None, frame: Frame | None, tl: Timeline, reason: str) -> dict[str, Any]:
    samples = v.samples if v is not None else []
    landed = v is not None and v.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    disarmed = v is not None and v.heartbeat_seen and not v.armed
    span = samples[-1].t - samples[0].t if len(samples) > 1 else 0.0
    rep: dict[str, Any] = {
        "autopilot": autopilot,
        "completed": not reason and tl.disarmed is not None and landed and disarmed,
        "reason": reason,
        **figures(samples, frame, tl),
        "boot_to_ready_s": tl.armed,
        "landed": landed,
        "disarmed": disarmed,
        "local_position_hz": (len(samples) - 1) / span if span > 0 else None,
        "events_s": {k: getattr(tl, k) for k in ("armed", "takeoff", "hover_start", "step", "step_end", "land",
                                                 "disarmed")},
    }  # fmt: skip
    if not rep["completed"] and not reason:
        rep["reason"] = (
            "; ".join(([] if landed else ["not landed"]) + ([] if disarmed else ["not disarmed"])) or "incomplete"
        )
    return rep


def _pymavlink_url(connect: str) -> str:
    """``tcp://host:port`` / ``udpin://host:port`` → pymavlink's ``tcp:host:port`` / ``udpin:host:port``."""
    return connect.replace("://", ":", 1)


def _open(url: str, timeout_s: float = 30.0) -> Any:
    """A pymavlink connection, retried while the SITL is still starting (TCP refused)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return mavutil.mavlink_connection(
                url, source_system=SOURCE_SYSTEM, source_component=SOURCE_COMPONENT, retries=0, autoreconnect=False
            )
        except OSError as exc:
            if time.monotonic() >= deadline:
                raise FlightError(f"cannot connect to {url}: {exc}") from exc
            time.sleep(0.5)


def _run(
    autopilot: str,
    sitl: contextlib.AbstractContextManager[Any],
    mission: Callable[[Vehicle, Timeline], Frame],
    speedup: float,
) -> dict[str, Any]:
    """Start the SITL, fly ``mission`` on it, always stop it; the report dict (never raises FlightError)."""
    tl = Timeline()
    v: Vehicle | None = None
    frame: Frame | None = None
    reason = ""
    t0 = time.monotonic()
    try:
        with sitl as s:
            conn = _open(_pymavlink_url(s.connect))
            try:
                v = Vehicle(conn, speedup)
                frame = mission(v, tl)
            except FlightError as exc:
                reason = str(exc)
                frame = frame or _frame_if_armed(v, tl)
            finally:
                conn.close()
    except Exception as exc:  # a report, not a traceback: the SITL is stopped by now
        log.exception("%s flight aborted", autopilot)
        reason = reason or f"{type(exc).__name__}: {exc}"
    rep = _report(autopilot, v, frame, tl, reason)
    rep["wall_s"] = round(time.monotonic() - t0, 1)
    rep["speedup"] = speedup
    if reason:
        log.warning("%s flight failed: %s", autopilot, reason)
    return rep


def _frame_if_armed(v: Vehicle | None, tl: Timeline) -> Frame | None:
    """The take-off frame from the samples at arming, for partial figures after a failure in flight."""
    if v is None or tl.armed is None or v.yaw is None:
        return None
    before = [s for s in v.samples if s.t <= tl.armed]
    return Frame(before[-1].n, before[-1].e, before[-1].d, v.yaw) if before else None


@contextlib.contextmanager
def px4_lock(path: Path = PX4_LOCK) -> Iterator[None]:
    """Exclusive (blocking) lock for the machine's single PX4 SITL."""
    with open(path, "a") as fh:
        log.info("waiting for %s", path)
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def fly_arducopter(
    speedup: float = 1.0, params: dict[str, float] | None = None, instance: int = 7, *, sitl_log: Path | None = None
) -> dict[str, Any]:
    """ArduCopter's own GUIDED position control flying the mission from a cold boot (SITL instance ``instance``)."""
    rep = _run("ardupilot", arducopter(speedup, instance, params, sitl_log), _fly_arducopter_mission, speedup)
    rep["params"] = dict(params or {})
    return rep


def fly_px4(speedup: float = 1.0, *, sitl_log: Path | None = None) -> dict[str, Any]:
    """PX4's own OFFBOARD position control on SIH flying the mission from a cold boot (holds the PX4 lock)."""
    with px4_lock():
        return _run("px4", px4_sih(speedup, sitl_log), _fly_px4_mission, speedup)


def _parse_params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {item!r}")
        out[key.strip()] = float(value)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="The autopilot's own position controller flying the service's mission.")
    ap.add_argument("autopilot", choices=["ardupilot", "px4"])
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--params", nargs="*", default=[], metavar="KEY=VALUE", help="ArduCopter parameters")
    ap.add_argument("--instance", type=int, default=7, help="ArduCopter SITL instance (TCP 5760 + 10 N)")
    ap.add_argument("--sitl-log", type=Path, help="write the SITL's console output here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(asctime)s %(message)s")
    if args.autopilot == "ardupilot":
        rep = fly_arducopter(args.speedup, _parse_params(args.params), args.instance, sitl_log=args.sitl_log)
    else:
        if args.params:
            ap.error("--params applies to ArduCopter only")
        rep = fly_px4(args.speedup, sitl_log=args.sitl_log)
    print(json.dumps(rep, indent=2))


if __name__ == "__main__":
    main()
