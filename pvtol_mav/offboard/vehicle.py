"""The vehicle as the service sees it: validated samples, status, the autopilot's readiness verdict, estimator
resets and the text it says. Fed by the receive path, it owns no setpoint and knows nothing of the flight: it
returns what each message was, and the flight decides what to do about it.
"""

from __future__ import annotations

import collections
import logging
import time
from dataclasses import dataclass
from typing import Literal

from pvtol_mav.link.guard import WindowCount, is_autopilot_heartbeat
from pvtol_mav.link.messages import (
    ATTITUDE,
    DISTANCE_SENSOR,
    ESTIMATOR_FLAGS,
    EXTENDED_SYS_STATE,
    HEARTBEAT,
    LOCAL_POSITION_NED,
    STATUSTEXT,
    SYS_STATUS,
    Attitude,
    Heartbeat,
    LocalPositionNed,
    Message,
)
from pvtol_mav.link.px4_events import EventCatalog, EventMessage, event_catalog, event_message
from pvtol_mav.link.samples import AttitudeSample, PositionSample, SampleError, VehicleStatus
from pvtol_mav.offboard.rangeheight import RangeHeight, RangeSample
from pvtol_mav.offboard.readiness import Readiness
from pvtol_mav.offboard.resets import ResetDetector, ResetEvent

FROM_AUTOPILOT = frozenset({
    "LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE", "EKF_STATUS_REPORT", "ESTIMATOR_STATUS", "SYS_STATUS",
    "RC_CHANNELS", "STATUSTEXT", "EVENT", "UNKNOWN_410", "DISTANCE_SENSOR",
})  # fmt: skip


SeenKind = Literal["position", "attitude", "heartbeat", "mode", "rc", "text", "other"]


@dataclass(frozen=True)
class Seen:
    """What one message was, for the flight: ``kind`` is ``position``, ``attitude``, ``heartbeat``, ``mode``
    (a HEARTBEAT whose mode or arming changed), ``rc`` (RC_CHANNELS, or the autopilot's MANUAL_CONTROL), ``text`` or
    ``other``; ``reset`` is set on a position sample that shows an estimator reset."""

    kind: SeenKind
    msg: Message | None = None
    reset: ResetEvent | None = None


class Vehicle:
    def __init__(self, time_scale: float, reset_jump_m: float, logger: logging.Logger | None = None,
                 events: EventCatalog | None = None, range_max_m: float = 0.0) -> None:  # fmt: skip
        """``events``: PX4's event metadata, to read what it says in EVENT messages (None: the subset bundled with
        the service, the events the built-in SITL sends; ``link/px4_events.py``). ``range_max_m`` > 0: below this
        height the position's height is held on the downward rangefinder (``rangeheight.py``)."""
        self.time_scale = time_scale
        self._bundled = events is None
        self.events = events if events is not None else event_catalog("")
        self.log = logger or logging.getLogger(__name__)
        self.target: tuple[int, int] | None = None  # (system, component) of our autopilot, once its HEARTBEAT came
        self.status = VehicleStatus()
        self.pos: PositionSample | None = None  # the position the flight uses (its height on the range, if one)
        self.raw_pos: PositionSample | None = None  # the autopilot's estimate as it came
        self.range = RangeHeight(range_max_m) if range_max_m > 0 else None
        self.att: AttitudeSample | None = None
        self.readiness: Readiness | None = None
        self.resets = ResetDetector(reset_jump_m)
        self.texts: collections.deque[tuple[float, int, str]] = collections.deque(maxlen=50)
        self.rejected = 0
        # position samples out of order among the last 100 (True): a second stream on another time base
        self._order = WindowCount(100)
        self.conflict: str | None = None
        self.last_gap_s = 0.0  # vehicle time [s] between the last two position samples
        self.last_sample_wall = time.monotonic()
        self.last_heard_wall = time.monotonic()

    def attach(self, system: int, component: int, readiness: Readiness) -> None:
        self.target = (system, component)
        self.readiness = readiness

    @property
    def t_s(self) -> float:
        """Vehicle time [s] of the latest position sample (0 before one)."""
        return self.pos.t_boot_s if self.pos else 0.0

    def last_text(self, since_s: float = -1.0) -> str:
        """What the autopilot said since ``since_s`` (STATUSTEXT or PX4 event) of warning severity or worse: the
        most severe, the latest of those (PX4 sends its arming-check report, warnings among it, whenever the checks
        change, so just after an arming refusal's "Arming denied: ..." too)."""
        said = [
            (severity, -i, text) for i, (t, severity, text) in enumerate(self.texts) if t >= since_s and severity <= 4
        ]
        return min(said)[2] if said else ""

    def on_message(self, msg: Message) -> Seen | None:
        """None for what is not ours (another system's, or before our autopilot's HEARTBEAT) or unusable."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            return self._heartbeat(HEARTBEAT.cast(msg))
        if kind == "MANUAL_CONTROL":  # the sticks as PX4 chose them, from our autopilot; a ground station's, routed
            ours = self.target is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == self.target
            return Seen("rc" if ours else "other", msg)
        if kind not in FROM_AUTOPILOT:
            return Seen("other", msg)
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        event = None
        if kind in ("EVENT", "UNKNOWN_410"):
            event = event_message(msg)
            if event is None:  # a corrupt EVENT (pymavlink does not check one it has no definition of)
                self.rejected += 1
                return None
            source = event.source
        if self.target is None or source != self.target:
            self.rejected += 1
            return None
        # any message of our autopilot shows it is alive: on a lossy link three HEARTBEATs in a row go missing
        # far more often than the autopilot does
        self.last_heard_wall = time.monotonic()
        if kind == "LOCAL_POSITION_NED":
            return self._position(LOCAL_POSITION_NED.cast(msg))
        if kind == "ATTITUDE":
            return self._attitude(ATTITUDE.cast(msg))
        if kind == "DISTANCE_SENSOR":
            return self._range(msg)
        if kind == "EXTENDED_SYS_STATE":
            s = self.status
            self.status = VehicleStatus(s.autopilot, s.base_mode, s.custom_mode,
                                        EXTENDED_SYS_STATE.cast(msg).landed_state)  # fmt: skip
        elif kind == "SYS_STATUS" and self.readiness is not None:
            st = SYS_STATUS.cast(msg)
            self.readiness.sys_status(st.onboard_control_sensors_present, st.onboard_control_sensors_enabled,
                                      st.onboard_control_sensors_health)  # fmt: skip
        elif kind in ("EKF_STATUS_REPORT", "ESTIMATOR_STATUS") and self.readiness is not None:
            self.readiness.estimator(ESTIMATOR_FLAGS.cast(msg).flags)
        elif kind == "STATUSTEXT":
            said = STATUSTEXT.cast(msg)
            text = str(said.text).rstrip("\x00").strip()
            self.texts.append((self.t_s, int(said.severity), text))
            self.log.info("autopilot says: %s", text)
            return Seen("text", msg)
        elif event is not None:
            return self._event(event)
        elif kind == "RC_CHANNELS":
            return Seen("rc", msg)
        return Seen("other", msg)

    def _event(self, em: EventMessage) -> Seen:
        """A PX4 event: its text from the metadata, else its id (and, with the bundled subset only, where the
        metadata would come from)."""
        ev = self.events.decode(em.event_id, em.log_levels, em.arguments)
        text, severity, known = ev.text, ev.severity, bool(ev.name)
        if not known and self._bundled:
            text = f"PX4 event {em.event_id:#010x} (set readiness.px4_events to PX4's all_events.json.xz to read it)"
        self.texts.append((self.t_s, severity, text))
        if severity <= (6 if known else 4):  # what QGroundControl shows: info and worse
            self.log.info("autopilot says: %s", text)
        return Seen("text")

    def _heartbeat(self, msg: Heartbeat) -> Seen | None:
        if not is_autopilot_heartbeat(msg):
            return None
        if self.target is not None and msg.get_srcSystem() != self.target[0]:
            self.rejected += 1
            return None
        self.last_heard_wall = time.monotonic()
        old = self.status
        self.status = VehicleStatus(msg.autopilot, msg.base_mode, msg.custom_mode, old.landed_state)
        changed = old.base_mode != msg.base_mode or old.custom_mode != msg.custom_mode
        return Seen("mode" if changed else "heartbeat", msg)

    def _attitude(self, msg: Attitude) -> Seen | None:
        try:
            att = AttitudeSample(msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                                 msg.pitchspeed, msg.yawspeed)  # fmt: skip
        except SampleError:
            self.rejected += 1
            return None
        if self.att is not None and not self._plausible_time(att.t_boot_s, self.att.t_boot_s, strict=False):
            self.rejected += 1  # out of order, or an implausible jump ahead
            return None
        self.att = att
        return Seen("attitude", msg)

    def _range(self, msg: Message) -> Seen | None:
        d = DISTANCE_SENSOR.cast(msg)
        if self.range is None:
            return Seen("other", msg)
        r = RangeSample(d.time_boot_ms / 1000.0, d.current_distance / 100.0, d.min_distance / 100.0,
                        d.max_distance / 100.0, d.orientation, getattr(d, "signal_quality", 0))  # fmt: skip
        # used only within STALE_S of the estimate's latest sample: a forged stamp moves nothing
        self.range.on_range(r, self.raw_pos, self.att, count=self.status.armed)
        return Seen("other", msg)

    def _position(self, msg: LocalPositionNed) -> Seen | None:
        try:
            pos = PositionSample(msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        except SampleError:
            self.rejected += 1
            return None
        if self.raw_pos is not None and not self._plausible_time(pos.t_boot_s, self.raw_pos.t_boot_s):
            self.rejected += 1
            self._ordered(False, pos.t_boot_s)
            return None
        self._ordered(True, pos.t_boot_s)
        self.last_gap_s = pos.t_boot_s - self.raw_pos.t_boot_s if self.raw_pos is not None else 0.0
        self.raw_pos = pos
        self.last_sample_wall = time.monotonic()
        reset = self.resets.update(pos)
        if self.range is not None and self.range.engaged:
            if reset is not None:  # the height's step is the ground's in the estimate's frame: the range holds it
                self.range.on_reset(reset.dd_m)
                reset = ResetEvent(reset.t_s, reset.dn_m, reset.de_m, 0.0)
                if reset.size_m <= self.resets.jump_m:
                    self.log.info("estimator height reset at t=%.2fs taken out on the rangefinder", reset.t_s)
                    reset = None
            pos = self.range.correct(pos)
        self.pos = pos
        if self.readiness is not None:
            self.readiness.position()
            if reset is not None:
                self.readiness.restart()
        if reset is not None:
            self.log.warning("estimator reset at t=%.2fs: the position stepped %.2f m (N %.2f, E %.2f, D %.2f)",
                             reset.t_s, reset.size_m, reset.dn_m, reset.de_m, reset.dd_m)  # fmt: skip
        return Seen("position", msg, reset)

    def _ordered(self, ok: bool, t_s: float) -> None:
        """One stream's samples come in order (a jittery route reorders one now and then); two interleaved
        streams on different clocks put one of them out of order again and again."""
        self._order.add(not ok)
        bad = self._order.yes
        if self.conflict is None and bad >= 10 and self._order.no >= 10:
            self.conflict = (f"two position streams claim to be the autopilot: {bad} of the last "
                             f"{len(self._order)} samples out of order (t={t_s:.2f}s)")  # fmt: skip

    def _plausible_time(self, t: float, last: float, strict: bool = True) -> bool:
        """Newer than the last sample, and not further ahead than the wall time since could explain (twice the
        time scale, plus a second): a replayed or forged far-future stamp must not lock out the real stream."""
        if t < last or (strict and t == last):
            return False
        wall = time.monotonic() - self.last_sample_wall
        return t - last <= 2.0 * self.time_scale * wall + 1.0
