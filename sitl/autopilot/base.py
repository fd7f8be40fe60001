"""What both emulated autopilots share: arming, modes and their behaviour, offboard setpoints and their loss,
landing detection and auto-disarm, pilot input, status text. The flavours (PX4, ArduPilot) say how modes are
encoded, which setpoints they accept and what ``thrust`` means."""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.hold import HoldController, stick_setpoint
from sitl.autopilot.vocabulary import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    SEVERITY_INFO,
    SEVERITY_WARNING,
    Behaviour,
    EventKind,
    FlavourTable,
    Param,
    Quantity,
)
from sitl.boot import BootTimeline
from sitl.geometry import euler_from_quat
from sitl.inner_loop import InnerSetpoint
from sitl.params import ParamTable
from sitl.plants.base import RigidState

log = logging.getLogger(__name__)

@dataclass
class PilotInput:
    """Sticks as the autopilot reads them (``sitl.autopilot.rc``), normalised: roll right +, pitch forward + (nose
    down), yaw right + in [-1, 1]; throttle in [0, 1]; ``t_s`` when the autopilot last took them. ``rc_us``: the RC
    input's overridden channels (1..18) [us]; the others are the receiver's at rest (``RC_REST_US``)."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.0
    t_s: float = -math.inf
    rc_us: dict[int, int] = field(default_factory=dict)


RC_REST_US = {3: 1000}  # the SITL's receiver untouched: sticks centred (1500 us), throttle low


@dataclass
class Event:
    t_s: float
    kind: EventKind
    text: str


@dataclass
class Autopilot:
    """The flavour-independent autopilot. Subclasses set ``TABLE`` (their constants) and the hooks."""

    TABLE: ClassVar[FlavourTable]
    params: ParamTable
    hover_collective: float
    armed: bool = False
    mode: str = ""
    landed_state: int = LANDED_ON_GROUND
    offboard_sp: InnerSetpoint | None = None
    offboard_sp_t: float = -math.inf
    pilot: PilotInput = field(default_factory=PilotInput)
    events: list[Event] = field(default_factory=list)
    statustext: deque[tuple[int, str]] = field(default_factory=deque)
    frames: deque[Any] = field(default_factory=deque)  # other messages for every link (PX4's EVENTs), packable
    counters: dict[str, int] = field(default_factory=dict)
    boot: BootTimeline | None = None  # None: booted (ready at once)
    _next_boot_text_s: float = 0.0
    _hold: HoldController | None = None
    _landed_since: float | None = None
    _armed_t: float = 0.0
    _took_off: bool = False
    _yaw_hold: float = 0.0
    _last_state: RigidState | None = None

    def __post_init__(self) -> None:
        self._hold = HoldController(self.hover_collective)
        self.mode = self.TABLE.initial_mode

    # ---- the flavour's constants (``TABLE``) ----------------------------------------------------------------
    def offboard_modes(self) -> tuple[str, ...]:
        return self.TABLE.offboard_modes

    def behaviour(self, mode: str) -> Behaviour:
        """What the mode ``mode`` flies."""
        return self.TABLE.behaviours[mode]

    def quantity(self, q: Quantity) -> float:
        """A table's quantity now: the constant, or its parameter's value over the divisor."""
        return self.params[q.name] / q.divisor if isinstance(q, Param) else q

    def offboard_timeout_s(self) -> float:
        return self.quantity(self.TABLE.offboard_timeout_s)

    def stick_tilt_max_rad(self) -> float:
        """Full stick's lean angle in the stick-stabilised modes [rad]."""
        return math.radians(self.quantity(self.TABLE.stick_tilt_max_deg))

    def disarm_after_landing_s(self) -> float:
        return self.quantity(self.TABLE.disarm_after_landing_s)


    # ---- flavour hooks -------------------------------------------------------------------------------------
    def custom_mode(self) -> int:
        raise NotImplementedError

    def base_mode(self) -> int:
        raise NotImplementedError

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        raise NotImplementedError

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> str | None:
        raise NotImplementedError

    def check_mode_change(self, mode: str, now_s: float) -> str | None:
        """None if the change is allowed, else the refusal (sent as STATUSTEXT)."""
        return None

    def check_arm(self, now_s: float) -> str | None:
        """None if arming is allowed now, else the reason (sent as STATUSTEXT)."""
        return None

    def boot_refusal(self, now_s: float) -> str | None:
        """The pre-arm failure of the boot stage at ``now_s`` (None: booted far enough to arm)."""
        return None if self.boot is None else self.boot.stage(now_s).arm_refusal

    def has_position(self, now_s: float) -> bool:
        """The estimator has a local position (the boot reached it)."""
        return self.boot is None or self.boot.stage(now_s).position

    def attitude_target(self, msg: Any, state: RigidState, now_s: float) -> InnerSetpoint | str:
        """An accepted SET_ATTITUDE_TARGET as an inner setpoint, or the reason it is dropped."""
        raise NotImplementedError

    def offboard_lost(self, now_s: float) -> None:
        """What the flavour does when setpoints stop in an offboard mode."""
        raise NotImplementedError

    def sticks_from_rc(self, now_s: float) -> None:
        """The RC input (``rc_pulse``) as the flavour reads it, into ``pilot`` (if it reads RC at all)."""
        raise NotImplementedError

    def manual_control(self, x: int, y: int, z: int, r: int, now_s: float) -> None:
        """A ground station's MANUAL_CONTROL (x pitch forward +, y roll right +, z throttle 0..1000, r yaw right +,
        +-1000), as the flavour takes it."""
        raise NotImplementedError

    def althold_lean_rad(self, stick: float) -> float:
        """The lean angle [rad] of a roll or pitch stick [-1, 1] in the altitude-holding stick mode: linear in the
        stick (ArduCopter's rc_input_to_roll_pitch_rad, one axis at a time)."""
        return stick * self.stick_tilt_max_rad()

    # ---- RC input ------------------------------------------------------------------------------------------
    def rc_pulse(self, channel: int, mode_channel_us: int = 1000) -> int:
        """Channel ``channel``'s input [us]: the override, else the receiver's at rest."""
        rest = {**RC_REST_US, 5: mode_channel_us}
        return self.pilot.rc_us.get(channel, rest.get(channel, 1500))

    def rc_override(self, channels: dict[int, int | None], now_s: float) -> None:
        """RC_CHANNELS_OVERRIDE's channels to override [us] (None: released to the receiver), then read."""
        for n, us in channels.items():
            if us is None:
                self.pilot.rc_us.pop(n, None)
            else:
                self.pilot.rc_us[n] = us
        self.sticks_from_rc(now_s)

    # ---- shared machinery ----------------------------------------------------------------------------------
    def count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    def event(self, now_s: float, kind: EventKind, text: str, severity: int = SEVERITY_INFO) -> None:
        self.events.append(Event(now_s, kind, text))
        log.info("t=%.2fs %s: %s", now_s, kind, text)
        if severity <= mavlink.MAV_SEVERITY_NOTICE or kind in ("mode", "arming", "failsafe", "landing"):
            self.statustext.append((severity, text))

    def refuse(self, now_s: float, text: str) -> None:
        self.events.append(Event(now_s, "refused", text))
        log.info("t=%.2fs refused: %s", now_s, text)
        self.statustext.append((SEVERITY_WARNING, text))

    def setpoint_recent(self, now_s: float, max_age_s: float) -> bool:
        """The last accepted setpoint is younger than ``max_age_s`` [s] (PX4's offboard availability)."""
        return now_s - self.offboard_sp_t < max_age_s

    def set_mode(self, mode: str, now_s: float, state: RigidState, reason: str = "") -> str | None:
        """Change mode; None on success, else the refusal."""
        if mode == self.mode:
            return None
        refusal = self.check_mode_change(mode, now_s)
        if refusal is not None:
            self.refuse(now_s, refusal)
            return refusal
        self._enter(mode, now_s, state, reason)
        return None

    def force_mode(self, mode: str, now_s: float, reason: str, state: RigidState | None = None) -> None:
        """Change mode without the user's checks (failsafes)."""
        state = state if state is not None else self._last_state
        if mode != self.mode and state is not None:
            self._enter(mode, now_s, state, reason)

    def _enter(self, mode: str, now_s: float, state: RigidState, reason: str) -> None:
        old, self.mode = self.mode, mode
        assert self._hold is not None
        self._hold.capture(state)
        self._yaw_hold = euler_from_quat(state.q)[2]
        self.event(now_s, "mode", f"mode {old} -> {mode}" + (f" ({reason})" if reason else ""))

    def arm(self, now_s: float, force: bool, state: RigidState) -> str | None:
        if self.armed:
            return None
        if not force:
            refusal = self.check_arm(now_s)
            if refusal is not None:
                self.refuse(now_s, refusal)
                return refusal
        self.armed = True
        self._armed_t = now_s
        self._took_off = False
        if self.boot is not None:
            self.boot.armed_changed(now_s, True)
        assert self._hold is not None
        self._hold.capture(state)
        self._yaw_hold = euler_from_quat(state.q)[2]
        self.event(now_s, "arming", "armed")
        return None

    def disarm(self, now_s: float, force: bool, reason: str = "") -> str | None:
        if not self.armed:
            return None
        if not force and self.landed_state == LANDED_IN_AIR:
            text = "Disarming denied: not landed"
            self.refuse(now_s, text)
            return text
        self.armed = False
        if self.boot is not None:
            self.boot.armed_changed(now_s, False)
        self.event(now_s, "arming", "disarmed" + (f" ({reason})" if reason else ""))
        return None

    def accept_attitude_target(self, msg: Any, state: RigidState, now_s: float) -> bool:
        sp = self.attitude_target(msg, state, now_s)
        if isinstance(sp, str):
            self.count("attitude_target_rejected")
            log.debug("SET_ATTITUDE_TARGET dropped: %s", sp)
            return False
        self.count("attitude_target_accepted")
        self.offboard_sp = sp
        self.offboard_sp_t = now_s
        return True

    def update_landed(self, now_s: float, state: RigidState) -> None:
        """Land detector: resting on the ground for 0.5 s is landed; airborne 0.3 m up is in air."""
        if state.on_ground:
            if self._landed_since is None:
                self._landed_since = now_s
            if self.landed_state != LANDED_ON_GROUND and now_s - self._landed_since >= 0.5:
                self.landed_state = LANDED_ON_GROUND
                if self._took_off:
                    self.event(now_s, "landing", "landed")
        else:
            self._landed_since = None
            if self.landed_state == LANDED_ON_GROUND and state.pos_ned_m[2] < -0.05:
                self.landed_state = LANDED_IN_AIR
                self.lifted_off(now_s)
            if self.behaviour(self.mode) == "land" and self.landed_state == LANDED_IN_AIR:
                self.landed_state = LANDED_LANDING
            elif self.landed_state == LANDED_LANDING and self.behaviour(self.mode) != "land":
                self.landed_state = LANDED_IN_AIR

    def lifted_off(self, now_s: float) -> None:
        """The vehicle left the ground (5 cm up): it has flown, so a landing later disarms it."""
        self._took_off = True
        self.event(now_s, "takeoff", "in air", severity=SEVERITY_INFO)

    def tick(self, now_s: float, state: RigidState) -> None:
        """Once per physics step: land detection, offboard loss, auto-disarm."""
        self._last_state = state
        if now_s >= self._next_boot_text_s and self.boot is not None:
            for text in self.boot.texts_due(now_s):
                self.statustext.append((SEVERITY_INFO, text))
                self.events.append(Event(now_s, "boot", text))
            self._next_boot_text_s = self.boot.next_text_s()
        self.update_landed(now_s, state)
        offboard = self.armed and self.behaviour(self.mode) == "offboard"
        if offboard and now_s - self.offboard_sp_t > self.offboard_timeout_s():
            self.offboard_lost(now_s)
        if self.armed and self.landed_state == LANDED_ON_GROUND:
            idle_since = self._landed_since if self._landed_since is not None else now_s
            if self._took_off and now_s - idle_since >= self.disarm_after_landing_s():
                self.disarm(now_s, force=True, reason="auto-disarm after landing")
            elif not self._took_off and now_s - self._armed_t >= self.quantity(self.TABLE.disarm_preflight_s):
                self.disarm(now_s, force=True, reason="auto-disarm: no take-off")

    def setpoint(self, dt_s: float, now_s: float, state: RigidState) -> InnerSetpoint | None:
        """The inner loop's setpoint for the current mode (None when disarmed)."""
        if not self.armed:
            return None
        assert self._hold is not None
        kind = self.behaviour(self.mode)
        if kind == "offboard":
            return self.offboard_setpoint(dt_s, now_s, state)
        if kind == "land":
            return self._hold.setpoint(dt_s, state, climb_rate_m_s=-self.quantity(self.TABLE.land_speed_m_s))
        if kind == "poshold":
            return self._hold.setpoint(dt_s, state)
        tilt = self.stick_tilt_max_rad()
        if kind == "althold":
            self._yaw_hold += self.pilot.yaw * 1.5 * dt_s
            sp = self._hold.setpoint(dt_s, state, climb_rate_m_s=(self.pilot.throttle - 0.5) * 2.0, hold_xy=False)
            roll, pitch = self.althold_lean_rad(self.pilot.roll), self.althold_lean_rad(self.pilot.pitch)
            stick = stick_setpoint(roll, pitch, 0.0, sp.collective, self._yaw_hold, 1.0)  # the angles themselves
            return InnerSetpoint(stick.q, sp.collective)
        self._yaw_hold += self.pilot.yaw * 1.5 * dt_s
        return stick_setpoint(
            self.pilot.roll, self.pilot.pitch, self.pilot.yaw, self.pilot.throttle, self._yaw_hold, tilt
        )

    def offboard_setpoint(self, dt_s: float, now_s: float, state: RigidState) -> InnerSetpoint | None:
        return self.offboard_sp
