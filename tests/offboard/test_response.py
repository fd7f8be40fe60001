"""The round trip the laws fly with, from the attitude's answer to the setpoints (response.py): the delay of a
synthetic inner loop found to a few milliseconds, nothing claimed from a still vehicle, and in flight the
injected latency both ways plus the autopilot's own part, read by the gain schedule where it is the longer."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest

from pvtol_mav.offboard.linkstats import LinkStats
from pvtol_mav.offboard.response import ResponseDelay
from pvtol_mav.offboard.setpoint import InnerLoopModel
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for


def _fly(delay_s: float, period_s: float = 0.02, att_p: float = 6.5, rate_bw: float = 20.0, cmd_deg: float = 0.6,
         seed: int = 1, seconds: float = 20.0) -> tuple[ResponseDelay, list[float]]:  # fmt: skip
    """A roll loop (attitude gain ``att_p``, rate loop ``rate_bw``) answering setpoints ``delay_s`` late, its
    attitude sampled every ``period_s`` with 0.05 deg of noise; the setpoints a law's corrections."""
    rng = random.Random(seed)
    r = ResponseDelay(InnerLoopModel())
    t, y, v, h, sp, nxt = 0.0, 0.0, 0.0, 0.0005, 0.0, 0.0
    queue: list[tuple[float, float]] = []
    found = []
    while t < seconds:
        if t >= nxt - 1e-12:
            r.attitude(t, y + rng.gauss(0.0, math.radians(0.05)))
            sp = 0.7 * sp + rng.gauss(0.0, math.radians(cmd_deg))
            r.setpoint(t, sp)
            queue.append((t + delay_s, sp))
            nxt += period_s
            if r.due(t) and (got := r.look(t)) is not None:
                found.append(got)
        while len(queue) > 1 and queue[1][0] <= t:
            queue.pop(0)
        u = queue[0][1] if queue and queue[0][0] <= t else 0.0
        v += h * rate_bw * (att_p * (u - y) - v)
        y += h * v
        t += h
    return r, found


@pytest.mark.parametrize("delay_s", [0.0, 0.03, 0.1, 0.25, 0.4])
def test_the_inner_loops_delay_is_found_to_a_few_milliseconds(delay_s: float) -> None:
    r, found = _fly(delay_s)
    assert len(found) >= 6, found
    med = r.median_s(len(found))
    assert med is not None and abs(med - delay_s) <= 0.006, found


def test_at_the_chapters_period() -> None:
    r, found = _fly(0.12, period_s=0.071)
    med = r.median_s(len(found))
    assert len(found) >= 5 and med is not None and abs(med - 0.12) <= 0.01, found


def test_an_autopilot_unlike_the_model_is_found_within_its_lag() -> None:
    """The autopilot's loop slower or faster than the model: the delay found moves by a part of the difference
    in their lags, never by the whole round trip."""
    for att_p, rate_bw in ((4.0, 12.0), (10.0, 30.0)):
        r, found = _fly(0.1, att_p=att_p, rate_bw=rate_bw)
        med = r.median_s(len(found))
        assert found and med is not None and abs(med - 0.1) <= 0.04, (att_p, found)


def test_a_still_vehicle_says_nothing() -> None:
    r, found = _fly(0.1, cmd_deg=0.02)
    assert found == [] and r.looks >= 8


def test_the_schedule_reads_the_longer_of_timesync_and_the_answer() -> None:
    s = LinkStats()
    for i in range(5):
        s.request(i, float(i))
        s.reply(int(i * 1e9), i + 0.01, i + 0.1)  # 100 ms on the vehicle's clock
        s.position(float(i), float(i))
    got = s.recent(5.0)
    assert got is not None and got[0] == pytest.approx(100.0)
    for rtt in (0.14, 0.15, 0.16, None):
        s.responded(rtt)
    got = s.recent(5.0)
    assert got is not None and got[0] == pytest.approx(150.0)
    out = s.summary()
    assert out["response_looks"] == 4 and out["response_found"] == 3
    assert out["response_rtt_ms_median"] == pytest.approx(150.0)
    for rtt in (0.6, 0.7, 0.65):  # a gust's lags: counted at most 100 ms beyond TIMESYNC's
        s.responded(rtt)
    got = s.recent(5.0)
    assert got is not None and got[0] == pytest.approx(200.0)


@pytest.mark.integration
@pytest.mark.parametrize(("latency_ms", "lo", "hi"), [(0.0, 0.0, 70.0), (100.0, 200.0, 290.0)])
def test_in_flight_the_answer_is_the_latency_both_ways_and_the_autopilots_part(latency_ms: float, lo: float,
                                                                                hi: float, tmp_path: Path) -> None:
    """The built-in PX4 in lockstep on a motion-capture estimate: the law's own corrections in the step are the
    probe (a still hover says nothing), the autopilot's part 30-45 ms."""
    faults = ("--latency-ms", str(latency_ms)) if latency_ms else ()
    with sitl_for("px4", *MOCAP, "--lockstep", "--speedup", "0", *faults) as url:
        r = fly_once(config(url, "px4", link={"vehicle_clock": True}), log_dir=tmp_path)
    assert r.ok, r.reason
    assert r.link["response_found"] >= 3, r.link
    assert lo <= r.link["response_rtt_ms_median"] <= hi, r.link
    assert r.link["response_rtt_ms_median"] >= r.link["rtt_vehicle_ms_median"], r.link
