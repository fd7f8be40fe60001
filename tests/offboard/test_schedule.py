"""The gain schedule (control/schedule.py, offboard/schedule.py): its sets and their claims, the choice of a set
from the link measured (hysteresis, dwell, not on noise), the bumpless change, and what the report says."""

from __future__ import annotations

import logging
import math
import random
from pathlib import Path

import pytest

from pvtol_mav.config import ConfigError, load_config
from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.control.schedule import DEFAULT_SCHEDULE, GainSchedule, GainSet, effective_rtt_ms
from pvtol_mav.offboard import schedule as sched
from pvtol_mav.offboard.controller import Controller
from pvtol_mav.offboard.events import FlightEvents
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.spec import ControlSpec, FlightSpec
from pvtol_mav.offboard.states import Phase
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for

CLOCK = {"vehicle_clock": True}  # the campaign's lockstep: the service on the vehicle's clock
MISSION = {"hover_s": 6.0, "step_m": 1.5, "trajectory_s": 8.0}  # the campaign's, shorter
HOVER_FF = FeedForward(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)  # a hover at 1 m (L0 = 1 m)


def test_the_shipped_sets_hold_what_they_claim() -> None:
    s = DEFAULT_SCHEDULE
    # a good link flies exactly the service's default set
    assert s.sets[0].from_rtt_ms == 0.0 and s.sets[0].gains == ControlSpec().gains and s.sets[0].length_m == 1.0
    for k, g in enumerate(s.sets):
        # certified: (2.53)-(2.57) and phibar < 1/7 hold; else tuned, and flown over its whole band
        assert g.certified() == (not g.gains.violations(1e-3))
        if not g.certified():
            upper = s.upper_ms(k)
            assert g.verified_rtt_ms >= (upper if math.isfinite(upper) else g.from_rtt_ms), g.name
    assert GainSchedule.from_toml(s.to_toml()) == s  # shippable as data: the file round-trips


def test_a_certified_set_is_said_so() -> None:
    from pvtol_mav.control.gains import Gains

    g = GainSet("cert", 0.0, Gains.design(0.13, 1e-3), 1.0)
    assert g.certified() and not g.violations()
    assert not DEFAULT_SCHEDULE.sets[1].certified() and "2.56" in DEFAULT_SCHEDULE.sets[1].violations()


def test_a_bad_schedule_is_refused() -> None:
    g = DEFAULT_SCHEDULE.sets[0]
    with pytest.raises(ValueError, match="from 0 ms"):
        GainSchedule((GainSet("x", 10.0, g.gains, 1.0),))
    with pytest.raises(ValueError, match="increase"):
        GainSchedule((g, GainSet("y", 300.0, g.gains, 2.0), GainSet("z", 300.0, g.gains, 3.0)))
    with pytest.raises(ValueError, match="unknown keys"):
        GainSchedule.from_toml('[[set]]\nfrom_rtt_ms = 0\nlength_m = 1\na = 2\nb = 1\nc = 0.5\nd = 0.25\nkp = 3\n')


def test_loss_counts_as_the_age_it_adds() -> None:
    assert effective_rtt_ms(200.0, 0.0, 20.0) == 200.0
    assert effective_rtt_ms(200.0, 0.5, 20.0) == pytest.approx(220.0)  # a sample lost half the time: 20 ms older


def test_auto_leaves_a_users_own_gains_alone(tmp_path: Path) -> None:
    assert load_config(None, {}).flight.control.scheduled  # the service's own gains: the schedule flies
    assert not load_config(None, {"gains": {"a1": 1.5}}).flight.control.scheduled
    assert load_config(None, {"gains": {"a1": 2.0}, "vehicle": {"length_scale_m": 1.0}}).flight.control.scheduled
    assert not load_config(None, {"vehicle": {"length_scale_m": 2.0}}).flight.control.scheduled
    asked = {"vehicle": {"length_scale_m": 2.0}, "control": {"gain_schedule": "on"}}
    assert load_config(None, asked).flight.control.scheduled  # asked for: the schedule's sets replace them
    assert not load_config(None, {"control": {"gain_schedule": "off"}}).flight.control.scheduled
    with pytest.raises(ConfigError, match="gain_schedule"):
        load_config(None, {"control": {"gain_schedule": "yes"}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[[set]]\nfrom_rtt_ms = 50\nlength_m = 1\na = 2\nb = 1\nc = 0.5\nd = 0.25\n")
    with pytest.raises(ConfigError, match=r"gain_schedule_file.*from 0 ms"):
        load_config(None, {"control": {"gain_schedule_file": str(bad)}})
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(None, {"control": {"gain_schedule_file": str(tmp_path / "none.toml")}})
    good = tmp_path / "good.toml"
    good.write_text(DEFAULT_SCHEDULE.to_toml())
    spec = load_config(None, {"control": {"gain_schedule_file": str(good)}}).flight.control
    assert sched.schedule_for(spec) == DEFAULT_SCHEDULE


class _Observer:
    """What MQTT would publish on ``events``."""

    def __init__(self) -> None:
        self.events: list[tuple[str, str]] = []

    def tick(self, tick: object, phase: str) -> None:
        pass

    def event(self, kind: str, detail: str) -> None:
        self.events.append((kind, detail))

    def status(self, **fields: object) -> None:
        pass


class _Feed:
    """A hovering vehicle at 50 Hz and TIMESYNC answers twice a second with the round trip ``rtt_ms(t)``."""

    def __init__(self, seed: int = 1) -> None:
        self.rng = random.Random(seed)
        self.stats = LinkStats()
        self.report = Report()
        self.observer = _Observer()
        self.events = FlightEvents(self.report, lambda: self.t, logging.getLogger("test"), observer=self.observer)
        self.c = Controller(FlightSpec(), hover=0.5, level_thrust=False)
        self.s = sched.GainScheduler(DEFAULT_SCHEDULE, self.stats, self.events, self.report)
        self.t = 0.0

    def run(self, seconds: float, rtt_ms: object, phase: Phase = Phase.HOVER, lat_m: float = 0.0) -> None:
        end = self.t + seconds
        while self.t < end:
            self.t = round(self.t + 0.02, 6)
            self.stats.position(self.t, self.t)
            if round(self.t * 50) % 25 == 0:  # a request every 0.5 s, answered after the round trip
                rtt = rtt_ms(self.t) / 1e3
                ts1 = self.stats.request(self.t, self.t)
                self.stats.reply(ts1, self.t + rtt, self.t + rtt)
            st = PlaneState(self.t, lat_m, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            self.s.step(self.c, st, phase, 0.0, 1.0)
            self.c.tick(st, HOVER_FF, 0.0, 1.0, 0.02)


def test_the_set_changes_when_the_delay_crosses_a_band_and_not_on_its_noise() -> None:
    f = _Feed()
    edge = DEFAULT_SCHEDULE.sets[1].from_rtt_ms  # 300 ms
    # 60 s of a round trip whose noise (+-40 ms, the telemetry's 20 ms quantisation and more) crosses the edge
    f.run(60.0, lambda t: edge - 20.0 + f.rng.uniform(-40.0, 40.0))
    assert f.s.band == 0 and not f.report.gain_switches
    # the link degrades: 420 ms; the change comes within the measure's window, the confirmation and a look
    t0 = f.t
    f.run(10.0, lambda t: 420.0)
    assert f.s.band == 1 and len(f.report.gain_switches) == 1
    sw = f.report.gain_switches[0]
    assert sw["to_set"] == "link-poor" and sw["phase"] == "hover" and sw["rtt_ms"] == pytest.approx(420.0, abs=1.0)
    assert float(sw["t_s"]) - t0 <= 3 * 0.5 + sched.CONFIRM_S + 2 * sched.EVERY_S + 1e-6
    assert f.c.scaling.length_m == 2.0 and f.report.gain_set == "link-poor"
    kind, detail = f.observer.events[-1]  # on MQTT's events and the console (a warning), as the other events
    assert kind == "gains" and "link-good -> link-poor" in detail and "420 ms" in detail and "hover" in detail
    # noise around the edge inside the hysteresis, for a minute: no change back and forth
    f.run(60.0, lambda t: edge + f.rng.uniform(-40.0, 40.0))
    assert f.s.band == 1 and len(f.report.gain_switches) == 1
    # the link recovers: back to the default set, not before the dwell
    f.run(15.0, lambda t: 150.0)
    assert f.s.band == 0 and len(f.report.gain_switches) == 2 and f.c.scaling.length_m == 1.0
    gap = float(f.report.gain_switches[1]["t_s"]) - float(f.report.gain_switches[0]["t_s"])
    assert gap >= sched.DWELL_S


def test_no_change_in_a_step_nor_far_from_the_reference() -> None:
    f = _Feed()
    f.run(20.0, lambda t: 450.0, phase=Phase.TRAJECTORY)  # a step: never
    assert f.s.band == 0 and f.s.waiting > 0
    f.run(20.0, lambda t: 450.0, lat_m=0.5)  # in the hover, half a metre off: not yet
    assert f.s.band == 0
    assert "asked for set link-poor" in f.s.pending_note() and "no safe moment" in f.s.pending_note()
    f.run(5.0, lambda t: 450.0)  # back near it: now
    assert f.s.band == 1 and f.s.pending_note() == ""


def test_the_change_is_bumpless() -> None:
    """The setpoint of the tick before and after a change differ by no more than the bounds (and by what
    ``jump_to`` said), on a vehicle near its reference, slightly moving."""
    for lat, v, roll, rate in ((0.1, 0.1, 0.02, 0.05), (-0.12, -0.15, -0.03, 0.1), (0.0, 0.0, 0.0, 0.0)):
        c = Controller(FlightSpec(), hover=0.5, level_thrust=False)
        st = PlaneState(5.0, lat, v, 1.05, 0.05, roll, rate, 0.0, 0.0, 0.0, 0.0)
        before = c.tick(st, HOVER_FF, 0.0, 1.0, 0.02).setpoint
        new = DEFAULT_SCHEDULE.sets[1]
        du1, droll = c.jump_to(new.gains, new.length_m)
        c.use_gains(new.gains, new.length_m)
        c._last_t = None if c.estimator is not None else c._last_t
        after = c.tick(st, HOVER_FF, 0.0, 1.0, 0.0).setpoint
        assert abs(math.degrees(after.roll_rad - before.roll_rad)) <= sched.MAX_DROLL_DEG
        assert abs(math.degrees(after.roll_rad - before.roll_rad)) == pytest.approx(math.degrees(droll), abs=0.05)
        assert abs(after.collective - before.collective) <= sched.MAX_DU1
    # far from the reference the bound says no
    c = Controller(FlightSpec(), hover=0.5, level_thrust=False)
    c.tick(PlaneState(5.0, 1.5, 0.8, 1.0, 0.0, 0.2, 0.5, 0.0, 0.0, 0.0, 0.0), HOVER_FF, 0.0, 1.0, 0.02)
    du1, droll = c.jump_to(DEFAULT_SCHEDULE.sets[1].gains, 2.0)
    assert math.degrees(droll) > sched.MAX_DROLL_DEG or du1 > sched.MAX_DU1


@pytest.mark.integration
def test_a_slow_link_flies_the_set_for_it_better_than_the_fixed_gains_and_the_report_says_so() -> None:
    """200 ms each way (lockstep): the default set limit-cycles in altitude (70 cm RMS in benchmarks.gain_schedule),
    the schedule's set for a 400 ms round trip holds. Its hover's altitude RMS was 1.4 cm; with the lift-off's hover
    bound the right way round (an early lift-off lowers the hover thrust, a late one no longer does) the take-off
    overshot ~20 cm at this delay, the take-off's brake (takeoff.py) holding the thrust floor as the vehicle caught
    up with the ramp near its end: 10.4-11.4 cm (seeds 1-3). No brake over a 100 ms round trip: 2.8-3.0 cm,
    overshoot 6.4-6.7 cm; the fixed set 14-16 cm, its overshoot 23-26 cm, its altitude 0.6 m off at the end."""
    flown = {}
    for mode in ("on", "off"):
        with sitl_for("px4", *MOCAP, "--lockstep", "--speedup", "0", "--latency-ms", "200", "--seed", "3") as url:
            flown[mode] = fly_once(config(url, "px4", mission=MISSION, link=CLOCK, control={"gain_schedule": mode}))
    r, fixed = flown["on"], flown["off"]
    assert r.ok, r.reason
    assert r.link["rtt_vehicle_ms_median"] == pytest.approx(400.0, abs=25.0)  # twice 200 ms, on the vehicle's clock
    assert r.gain_set == "link-poor" and [s["to_set"] for s in r.gain_switches] == ["link-poor"]
    assert r.gain_switches[0]["phase"] == "armed"
    assert '"gain_switches"' in r.to_json()
    assert r.hover_rms_altitude_m < 0.05 and r.hover_rms_lateral_m < 0.02 and r.takeoff_overshoot_m < 0.1
    assert fixed.gain_set == "" and not fixed.gain_switches  # off: the configured gains, whatever the link
    assert fixed.hover_rms_altitude_m > 3 * r.hover_rms_altitude_m and not fixed.ok


def test_the_vehicle_clock_round_trip_and_the_recent_loss() -> None:
    s = LinkStats()
    for i in range(500):  # 10 s of 20 ms samples, every 5th lost in the last 5 s
        t = i * 0.02
        if not (t >= 5.0 and i % 5 == 0):
            s.position(t, t)
    for k in range(6):  # answers 400 ms later on the vehicle's clock, 2 ms on the wall's (a lockstep SITL)
        ts1 = s.request(100.0 + k, 1.0 + k)
        s.reply(ts1, 100.002 + k, 1.4 + k)
    got = s.recent(10.0)
    assert got is not None
    rtt, loss, interval = got
    assert rtt == pytest.approx(400.0) and interval == pytest.approx(20.0) and loss == pytest.approx(0.2, abs=0.01)
    out = s.summary()
    assert out["rtt_vehicle_ms_median"] == pytest.approx(400.0) and out["rtt_ms_median"] == pytest.approx(2.0)


def test_the_results_table_says_which_set_flew_and_why() -> None:
    from pvtol_mav.cli.fly_cmd import _table

    r = Report(gain_set="link-poor", gain_switches=[{"t_s": 8.0, "phase": "armed", "from_set": "link-good",
                                                     "to_set": "link-poor", "rtt_ms": 402.0, "loss": 0.0}])
    assert "schedule: link-poor; link-good -> link-poor at 8.00s (armed, 402 ms)" in _table(r)
    assert "as configured (no gain schedule)" in _table(Report())


@pytest.mark.integration
def test_tune_schedule_builds_the_shipped_choice_from_sitl_flights(tmp_path: Path) -> None:
    """``tune --schedule 300 --schedule-l0 1 2``: below 300 ms L0 = 1 m flies best, at 375 ms only L0 = 2 m holds."""
    from pvtol_mav.cli import main

    out = tmp_path / "schedule.toml"
    assert main(["tune", "--schedule", "300", "--schedule-l0", "1", "2", "--out", str(out)]) == 0
    s = sched.read_schedule(out)
    assert [(g.from_rtt_ms, g.length_m, g.verified_rtt_ms) for g in s.sets] == [(0.0, 1.0, 300.0), (300.0, 2.0, 375.0)]
    assert all(g.gains == ControlSpec().gains for g in s.sets)
