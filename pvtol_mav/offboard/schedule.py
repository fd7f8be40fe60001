"""The gain schedule in flight: the set for the link measured, chosen at arming and changed at safe moments.

What it measures (linkstats.py): the TIMESYNC round trip on the vehicle's clock (median of the last
``RTT_WINDOW`` answers, two a second) and the telemetry's loss over the last ``LOSS_WINDOW_S``, as one effective
round trip (``control.schedule.effective_rtt_ms``). How it chooses: the band of that figure, left only beyond a
hysteresis (``HYSTERESIS`` of the edge, ``MIN_MARGIN_MS`` at least) and held for ``CONFIRM_S``, at least
``DWELL_S`` after the last change. When: at arming (on the ground, no setpoint to jump), and in flight only in
the mission's hover (never in a take-off, a step, a target's move or a landing), the vehicle within ``NEAR_M``
of its reference and slower than ``STILL_M_S``, and only if the new set's setpoint for the last tick differs from
the current one's by at most ``MAX_DU1`` of thrust and ``MAX_DROLL_DEG`` of roll (bumpless). Each change is an
event (log, MQTT) and a row of the report's ``gain_switches``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

from pvtol_mav.control.schedule import DEFAULT_SCHEDULE, GainSchedule, effective_rtt_ms
from pvtol_mav.errors import ParameterError
from pvtol_mav.offboard.controller import Controller
from pvtol_mav.offboard.events import FlightEvents
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.spec import ControlSpec
from pvtol_mav.offboard.states import Phase

RTT_WINDOW = 5  # round trips the measure is the median of
LOSS_WINDOW_S = 5.0  # [vehicle s] the loss's window
HYSTERESIS = 0.15  # a band's edge is crossed this share beyond it ...
MIN_MARGIN_MS = 15.0  # ... and this far at least [ms]
CONFIRM_S = 2.0  # [vehicle s] a new band held this long before a change
DWELL_S = 8.0  # [vehicle s] at least this long between two changes
EVERY_S = 0.25  # [vehicle s] how often the measure is looked at
NEAR_M = 0.15  # a change in flight: within this of the reference [m] ...
STILL_M_S = 0.2  # ... slower than this [m/s] ...
MAX_DU1 = 0.05  # ... and the setpoint's thrust (thrust/weight) ...
MAX_DROLL_DEG = 1.5  # ... and roll [deg] moved by at most this
SAFE_PHASES = frozenset({Phase.HOVER})


def read_schedule(path: str | Path) -> GainSchedule:
    """A schedule's TOML file (``tune --schedule``)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ParameterError(f"cannot read the gain schedule {path}: {exc.strerror or exc}") from exc
    return GainSchedule.from_toml(text)


def schedule_for(spec: ControlSpec) -> GainSchedule:
    """The schedule the configuration names (``control.gain_schedule_file``), else the shipped one."""
    return read_schedule(spec.gain_schedule_file) if spec.gain_schedule_file else DEFAULT_SCHEDULE


@dataclass(frozen=True)
class Switch:
    """One change of gain set, for the report."""

    t_s: float  # vehicle time [s]
    phase: str
    from_set: str
    to_set: str
    rtt_ms: float  # the effective round trip measured
    loss: float
    du1: float  # the setpoint's jump (thrust/weight) and ...
    droll_deg: float  # ... roll [deg] at the change


class GainScheduler:
    def __init__(self, schedule: GainSchedule, linkstats: LinkStats, events: FlightEvents, report: Report) -> None:
        self.schedule = schedule
        self.linkstats = linkstats
        self.events = events
        self.report = report
        self.band = 0
        report.gain_set = schedule.sets[0].name
        self._pending: tuple[int, float] | None = None  # a band wanted since [vehicle s]
        self._last_switch_s = -math.inf
        self._next_look_s = -math.inf
        self.measure: tuple[float, float] | None = None  # (effective round trip [ms], loss)
        self.waiting = 0  # looks at which a change was due but the moment not safe

    def _margin(self, edge_ms: float) -> float:
        return max(HYSTERESIS * edge_ms, MIN_MARGIN_MS)

    def target(self, rtt_ms: float) -> int:
        """The band for ``rtt_ms`` from the current one, with the hysteresis."""
        sets, j = self.schedule.sets, self.band
        while j + 1 < len(sets) and rtt_ms >= sets[j + 1].from_rtt_ms + self._margin(sets[j + 1].from_rtt_ms):
            j += 1
        while j > 0 and rtt_ms < sets[j].from_rtt_ms - self._margin(sets[j].from_rtt_ms):
            j -= 1
        return j

    def _measured(self, t_s: float) -> tuple[float, float] | None:
        got = self.linkstats.recent(t_s, RTT_WINDOW, LOSS_WINDOW_S)
        if got is None:
            return None
        rtt, loss, interval = got
        self.measure = (effective_rtt_ms(rtt, loss, interval if math.isfinite(interval) else 20.0), loss)
        return self.measure

    def at_arming(self, c: Controller, t_s: float) -> None:
        """On the ground: the set for the link measured so far, at once (no setpoint depends on it yet)."""
        m = self._measured(t_s)
        j = self.band if m is None else self.target(m[0])
        s = self.schedule.sets[j]
        if j != self.band or c.gains != s.gains or c.scaling.length_m != s.length_m:
            self._switch(c, j, t_s, "armed", 0.0, 0.0)

    def step(self, c: Controller, st: PlaneState, phase: Phase, ref_lat_m: float, ref_up_m: float) -> None:
        """Before a law tick: a change to the band the link wants, if it is due and the moment safe."""
        t = st.t_s
        if t < self._next_look_s:
            return
        self._next_look_s = t + EVERY_S
        m = self._measured(t)
        if m is None:
            return
        j = self.target(m[0])
        if j == self.band:
            self._pending = None
            return
        if self._pending is None or self._pending[0] != j:
            self._pending = (j, t)
        if t - self._pending[1] < CONFIRM_S or t - self._last_switch_s < DWELL_S:
            return
        near = abs(st.lat_m - ref_lat_m) <= NEAR_M and abs(st.up_m - ref_up_m) <= NEAR_M
        still = abs(st.v_lat_m_s) <= STILL_M_S and abs(st.v_up_m_s) <= STILL_M_S
        if phase not in SAFE_PHASES or not (near and still):
            self.waiting += 1
            return
        new = self.schedule.sets[j]
        du1, droll = c.jump_to(new.gains, new.length_m)
        if du1 > MAX_DU1 or math.degrees(droll) > MAX_DROLL_DEG:
            self.waiting += 1
            return
        self._switch(c, j, t, str(phase), du1, math.degrees(droll))

    def pending_note(self) -> str:
        """What was due and not done (no safe moment came), for the report's notes; "" when nothing was."""
        if self._pending is None or self._pending[0] == self.band or not self.waiting:
            return ""
        want = self.schedule.sets[self._pending[0]]
        rtt = self.measure[0] if self.measure else math.nan
        return (f"gain schedule: the link's effective round trip ({rtt:.0f} ms) asked for set {want.name} from "
                f"t={self._pending[1]:.2f}s; no safe moment came (in the hover, near the reference, bumpless), "
                f"{self.schedule.sets[self.band].name} flew on")  # fmt: skip

    def _switch(self, c: Controller, j: int, t_s: float, phase: str, du1: float, droll_deg: float) -> None:
        old, new = self.schedule.sets[self.band], self.schedule.sets[j]
        c.use_gains(new.gains, new.length_m)
        rtt, loss = self.measure or (math.nan, math.nan)
        sw = Switch(t_s, phase, old.name, new.name, rtt, loss, du1, droll_deg)
        self.report.gain_switches.append(asdict(sw))
        self.report.gain_set = new.name
        self.band, self._pending, self._last_switch_s = j, None, t_s
        how = "certified by (2.53)-(2.57)" if new.certified() else "tuned beyond (2.53)-(2.57)"
        self.events.event("gains", f"gain set {old.name} -> {new.describe()} at t={t_s:.2f}s ({phase}): the "
                          f"link's effective round trip {rtt:.0f} ms (loss {loss:.0%}) is in its band from "
                          f"{new.from_rtt_ms:g} ms; {how}; setpoint jump {du1:.3f} thrust, {droll_deg:.2f} deg "
                          "roll")  # fmt: skip
