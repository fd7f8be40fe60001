"""The scripted probe of issue 10 item 2, flown the same way on any autopilot that speaks MAVLink: the built-in
SITL's flavours and the real ArduCopter and PX4 SIH SITLs. It uses the service's own link
(``pvtol_mav.link.connection``) and judges by the vehicle's clock (``time_boot_ms``), never by wall time.

The script, from power-on:

1. stream level attitude setpoints at 50 Hz (ArduPilot: thrust 0.5, "hold"; PX4: thrust 0); every 0.5 s of vehicle
   time ask for the offboard mode (GUIDED_NOGPS / OFFBOARD) and arming, and keep every refusal (COMMAND_ACK result
   and the STATUSTEXT with it) until arming is accepted: ``boot_to_ready_s``;
2. the first climb demand, thrust 0.7 level: ``liftoff_delay_s`` is the time until the estimate (VFR_HUD: the
   only height ArduCopter reports before it uses GPS) is 0.2 m above the arming height (``in_air_delay_s``:
   until EXTENDED_SYS_STATE says in air); ``climb_rate_m_s`` is the mean climb rate over [0.5, 1.5] s after that;
3. hover 6 s (ArduPilot: thrust 0.5, its own altitude hold; PX4: a PI altitude loop of the probe on the raw
   collective): ``hover_collective`` is the mean VFR_HUD throttle over its last 3 s;
4. a 10° roll step held 2 s, then level again: ``roll_rise_s`` (10 % to 90 % of the step, from ATTITUDE at
   100 Hz) and ``roll_overshoot_pct``;
5. land (LAND / AUTO.LAND), and wait for the first LOCAL_POSITION_NED if none came yet.

Along the way: the estimator flags (EKF_STATUS_REPORT / ESTIMATOR_STATUS) each time they change, the first
LOCAL_POSITION_NED, estimator resets (the position stepping by more than 1 m between two samples), and what the
autopilot says about the estimator, GPS and arming: STATUSTEXT, and PX4's events (EVENT, read with the metadata
``events`` names, else the subset bundled with the service).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

from pvtol_mav.link.connection import CommandRejectedError, LinkError, MavlinkConnection
from pvtol_mav.link.px4_events import event_catalog, event_message
from pvtol_mav.link.urls import parse_url

log = logging.getLogger(__name__)

SETPOINT_HZ = 50.0
RETRY_S = 0.5  # [vehicle s] between arming attempts
CLIMB_THRUST = 0.7
LIFTOFF_M = 0.2
CLIMB_WINDOW_S = (0.5, 1.5)  # [s after lift-off]
HOVER_S = 6.0
HOVER_AVERAGE_S = 3.0
ROLL_STEP_DEG = 10.0
ROLL_HOLD_S = 2.0
RESET_JUMP_M = 1.0
TYPE_MASK_ATTITUDE_THRUST = 7  # body rates ignored
STREAMS_HZ = {
    30: 100.0,  # ATTITUDE
    32: 50.0,  # LOCAL_POSITION_NED
    74: 50.0,  # VFR_HUD
    245: 5.0,  # EXTENDED_SYS_STATE
    1: 2.0,  # SYS_STATUS
    193: 5.0,  # EKF_STATUS_REPORT (ArduPilot)
    230: 5.0,  # ESTIMATOR_STATUS (PX4)
}
NOTEWORTHY = ("ekf", "gps", "arm", "origin", "preflight", "estimat", "navigation", "takeoff", "land")


class ProbeError(Exception):
    """The probe could not go on; the message says where it stopped."""


@dataclass
class ProbeResult:
    """What the probe saw [vehicle s from boot unless said otherwise]; None where it did not get that far."""

    autopilot: str
    boot_to_ready_s: float | None = None
    first_local_position_s: float | None = None
    flags: list[tuple[float, int]] = field(default_factory=list)
    refusals: list[tuple[float, str]] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    resets: list[tuple[float, float]] = field(default_factory=list)  # (t, jump [m])
    liftoff_delay_s: float | None = None
    in_air_delay_s: float | None = None
    climb_rate_m_s: float | None = None
    hover_collective: float | None = None
    roll_rise_s: float | None = None
    roll_overshoot_pct: float | None = None
    stopped: str = ""


@dataclass
class _State:
    clock_s: float = 0.0
    heartbeat: bool = False
    armed: bool = False
    custom_mode: int = -1
    landed_state: int = 0
    pos: tuple[float, float, float] | None = None
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pos_t: float = -1.0
    roll: list[tuple[float, float]] = field(default_factory=list)
    throttle: list[tuple[float, float]] = field(default_factory=list)
    climb: list[tuple[float, float, float]] = field(default_factory=list)  # (t, alt [m], climb rate [m/s])
    flags: int | None = None
    in_air_t: float | None = None


class Probe:
    """One probe over one link; ``await run()`` returns the :class:`ProbeResult`."""

    def __init__(self, connect: str, autopilot: str, speedup: float = 1.0, boot_timeout_s: float = 150.0,
                 events: str = "") -> None:  # fmt: skip
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup!r}")
        self.url = parse_url(connect)
        self.ardupilot = autopilot == "ardupilot"
        self.speedup = speedup
        self.boot_timeout_s = boot_timeout_s
        self.res = ProbeResult(autopilot)
        self.events = event_catalog(events)
        self.st = _State()
        self.link = MavlinkConnection(self.url, sysid=245, compid=190)
        self.roll_sp = 0.0
        self.thrust = 0.5 if self.ardupilot else 0.0
        self._up0 = 0.0

    # ---- receiving ---------------------------------------------------------------------------------------------
    def _on_message(self, m: Any) -> None:
        kind = m.get_type()
        em = event_message(m) if kind == "UNKNOWN_410" else None  # pymavlink leaves its header unset
        if (em.source if em is not None else (m.get_srcSystem(), m.get_srcComponent())) != (1, 1):
            return
        st = self.st
        t_ms = getattr(m, "time_boot_ms", None)
        if t_ms is not None and kind in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYSTEM_TIME"):
            st.clock_s = max(st.clock_s, t_ms / 1e3)
        if kind == "HEARTBEAT" and m.type != 6:
            st.heartbeat = True
            st.armed = bool(m.base_mode & 128)
            st.custom_mode = m.custom_mode
        elif kind == "ATTITUDE":
            st.roll.append((m.time_boot_ms / 1e3, math.degrees(m.roll)))
        elif kind == "LOCAL_POSITION_NED":
            t = m.time_boot_ms / 1e3
            if self.res.first_local_position_s is None:
                self.res.first_local_position_s = t
            pos = (m.x, m.y, m.z)
            if st.pos is not None and 0 < t - st.pos_t < 0.2:
                jump = math.dist(pos, st.pos)
                if jump > RESET_JUMP_M:
                    self.res.resets.append((t, round(jump, 2)))
            st.pos, st.vel, st.pos_t = pos, (m.vx, m.vy, m.vz), t
        elif kind == "VFR_HUD":
            # height and climb rate from VFR_HUD: ArduCopter sends no LOCAL_POSITION_NED before it uses GPS
            st.throttle.append((st.clock_s, m.throttle / 100.0))
            st.climb.append((st.clock_s, m.alt, m.climb))
        elif kind == "EXTENDED_SYS_STATE":
            st.landed_state = m.landed_state
            if m.landed_state == 2 and st.in_air_t is None and st.armed:
                st.in_air_t = st.clock_s
        elif kind in ("EKF_STATUS_REPORT", "ESTIMATOR_STATUS"):
            if m.flags != st.flags:
                st.flags = m.flags
                self.res.flags.append((st.clock_s, int(m.flags)))
        elif kind in ("STATUSTEXT", "UNKNOWN_410"):
            if em is not None:
                ev = self.events.decode(em.event_id, em.log_levels, em.arguments)
                text = ev.text if ev.severity <= 6 else ""  # not the protocol's own (the reports' summaries)
            else:
                text = m.text.rstrip("\x00") if kind == "STATUSTEXT" else ""
            if any(w in text.lower() for w in NOTEWORTHY) and (not self.res.texts or self.res.texts[-1][1] != text):
                self.res.texts.append((st.clock_s, text))

    # ---- sending -----------------------------------------------------------------------------------------------
    async def _stream(self) -> None:
        mav = self.link.mav
        while True:
            roll = math.radians(self.roll_sp)
            q = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
            ms = int(self.st.clock_s * 1e3) & 0xFFFFFFFF
            self.link.send(mav.set_attitude_target_encode(ms, 1, 1, TYPE_MASK_ATTITUDE_THRUST, q, 0, 0, 0, self.thrust))
            if int(time.monotonic()) != getattr(self, "_hb_s", None):
                self._hb_s = int(time.monotonic())
                self.link.heartbeat()
            await asyncio.sleep(1.0 / (SETPOINT_HZ * self.speedup))

    async def _command(self, cmd: int, *params: float) -> int | None:
        try:
            await self.link.command(cmd, *params, timeout_s=max(0.5, 1.0 / self.speedup), retries=3)
            return 0
        except CommandRejectedError as exc:
            return exc.result
        except LinkError:
            return None

    async def _until(self, what: str, cond: Any, vehicle_s: float) -> None:
        """Wait (10 ms wall steps) until ``cond()``; ProbeError after ``vehicle_s`` of vehicle time (and wall slack)."""
        t_end = self.st.clock_s + vehicle_s
        wall_end = time.monotonic() + vehicle_s / self.speedup * 2.0 + 10.0
        while not cond():
            if (self.st.clock_s >= t_end and self.st.clock_s > 0) or time.monotonic() > wall_end:
                raise ProbeError(f"{what}: not within {vehicle_s:g} s")
            await asyncio.sleep(0.01)

    async def _wait(self, vehicle_s: float) -> None:
        t_end = self.st.clock_s + vehicle_s
        await self._until("wait", lambda: self.st.clock_s >= t_end, vehicle_s + 1.0)

    # ---- the script --------------------------------------------------------------------------------------------
    async def run(self) -> ProbeResult:
        await self.link.open(timeout_s=30.0)
        unsubscribe = self.link.subscribe(self._on_message)
        streamer = asyncio.create_task(self._stream(), name="probe-setpoints")
        try:
            await self._script()
        except ProbeError as exc:
            self.res.stopped = str(exc)
            log.warning("probe stopped: %s", exc)
        finally:
            streamer.cancel()
            unsubscribe()
            self.link.close()
        return self.res

    async def _script(self) -> None:
        await self._until("HEARTBEAT", lambda: self.st.heartbeat, 60.0)
        for msg_id, hz in STREAMS_HZ.items():
            await self._command(511, msg_id, 1e6 / hz)
        await self._arm()
        await self._climb()
        await self._hover()
        await self._roll_step()
        await self._command(176, 1, 9) if self.ardupilot else await self._command(176, 1, 4, 6)
        # ArduCopter sends LOCAL_POSITION_NED only once its EKF uses GPS, which may come after all this
        await self._until("LOCAL_POSITION_NED", lambda: self.res.first_local_position_s is not None, 40.0)

    async def _arm(self) -> None:
        offboard = (1, 20) if self.ardupilot else (1, 6, 0)
        t_end = self.st.clock_s + self.boot_timeout_s
        while self.st.clock_s < t_end:
            if not self._in_offboard():
                result = await self._command(176, *offboard)
                if result:
                    self.res.refusals.append((self.st.clock_s, f"mode: MAV_RESULT {result} {self._last_text()}"))
            if self._in_offboard():
                result = await self._command(400, 1)
                if result == 0:
                    self.res.boot_to_ready_s = self.st.clock_s
                    self._up0 = self.st.climb[-1][1] if self.st.climb else 0.0
                    return
                self.res.refusals.append((self.st.clock_s, f"arm: MAV_RESULT {result} {self._last_text()}"))
            await self._wait(RETRY_S)
        raise ProbeError(f"not armed within {self.boot_timeout_s:g} s of boot")

    def _in_offboard(self) -> bool:
        mode = self.st.custom_mode
        return mode == 20 if self.ardupilot else (mode >> 16) & 0xFF == 6

    def _last_text(self) -> str:
        return f"({self.res.texts[-1][1]})" if self.res.texts else ""

    async def _climb(self) -> None:
        t0 = self.st.clock_s
        self.thrust = CLIMB_THRUST
        await self._until("lift-off", lambda: self._up() >= LIFTOFF_M, 20.0)
        t_lift = self.st.climb[-1][0]
        self.res.liftoff_delay_s = round(t_lift - t0, 2)
        a, b = CLIMB_WINDOW_S
        await self._until("climb", lambda: self.st.clock_s >= t_lift + b, b + 2.0)
        rates = [c for t, _, c in self.st.climb if t_lift + a <= t <= t_lift + b]
        self.res.climb_rate_m_s = round(sum(rates) / len(rates), 3) if rates else None
        if self.st.in_air_t is not None:
            self.res.in_air_delay_s = round(self.st.in_air_t - t0, 2)

    def _up(self) -> float:
        return self.st.climb[-1][1] - self._up0 if self.st.climb else 0.0

    def _climb_rate(self) -> float:
        return self.st.climb[-1][2] if self.st.climb else 0.0

    async def _hover(self) -> None:
        """ArduPilot: thrust 0.5 (zero climb rate). PX4: a PI loop on the raw collective (hover guess from
        MPC_THR_HOVER) holding the height reached, with tilt compensation."""
        t_end = self.st.clock_s + HOVER_S
        if self.ardupilot:
            self.thrust = 0.5
            await self._wait(HOVER_S)
        else:
            try:
                hover = await self.link.read_param("MPC_THR_HOVER")
            except LinkError:
                hover = 0.5
            self._pi = _AltitudePi(hover, self._up())
            self._pi_task = asyncio.create_task(self._hold_altitude(), name="probe-altitude")
            await self._wait(HOVER_S)
        window = [th for t, th in self.st.throttle if t_end - HOVER_AVERAGE_S <= t <= t_end]
        self.res.hover_collective = round(sum(window) / len(window), 3) if window else None

    async def _hold_altitude(self) -> None:
        last = self.st.clock_s
        while True:
            await asyncio.sleep(1.0 / (SETPOINT_HZ * self.speedup))
            now = self.st.clock_s
            if now > last:
                self.thrust = self._pi.update(now - last, self._up(), self._climb_rate(), self.roll_sp)
                last = now

    async def _roll_step(self) -> None:
        t0 = self.st.clock_s
        before = [r for t, r in self.st.roll if t0 - 1.0 <= t <= t0]
        r0 = sum(before) / len(before) if before else 0.0
        self.roll_sp = ROLL_STEP_DEG
        await self._wait(ROLL_HOLD_S)
        self.roll_sp = 0.0
        rise = step_response([(t - t0, r - r0) for t, r in self.st.roll if t >= t0], ROLL_STEP_DEG)
        self.res.roll_rise_s, self.res.roll_overshoot_pct = rise
        await self._wait(ROLL_HOLD_S)
        if not self.ardupilot:
            self._pi_task.cancel()


@dataclass
class _AltitudePi:
    """Raw-collective altitude hold for PX4's OFFBOARD attitude mode: ``u = h + kp e + kd e' `` with ``h`` the
    integrated hover estimate, divided by cos(roll)."""

    hover: float
    target_up_m: float
    kp: float = 0.08  # [1/m]
    kd: float = 0.08  # [s/m]
    ki: float = 0.04  # [1/(m s)]

    def update(self, dt_s: float, up_m: float, climb_m_s: float, roll_deg: float) -> float:
        e = self.target_up_m - up_m
        self.hover = min(0.9, max(0.1, self.hover + self.ki * e * dt_s))
        u = (self.hover + self.kp * e - self.kd * climb_m_s) / math.cos(math.radians(roll_deg))
        return min(1.0, max(0.0, u))


def step_response(samples: list[tuple[float, float]], step: float) -> tuple[float | None, float | None]:
    """Rise time 10 % -> 90 % of ``step`` [s] and overshoot [% of ``step``] of ``(t, y)`` samples from the step."""
    t10 = next((t for t, y in samples if y >= 0.1 * step), None)
    t90 = next((t for t, y in samples if y >= 0.9 * step), None)
    if t10 is None or t90 is None:
        return None, None
    peak = max(y for _, y in samples)
    return round(t90 - t10, 3), round(max(0.0, peak - step) / step * 100.0, 1)
