"""The link the flight flew with, measured (linkstats.py): the TIMESYNC round trip, the telemetry's loss and
jitter, in the report and the results table."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest

from pvtol_mav.offboard.linkstats import LinkStats
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for


def test_round_trips_are_matched_to_their_requests() -> None:
    s = LinkStats()
    a = s.request(10.0)
    b = s.request(11.0)
    assert s.reply(b, 11.004) == pytest.approx(0.004)
    assert s.reply(a, 11.5) == pytest.approx(1.5)  # late, still ours
    assert s.reply(a, 11.6) is None  # answered twice: the second is not counted
    assert s.reply(12345, 11.7) is None  # someone else's request (PX4 sends its own)
    out = s.summary()
    assert out["timesync_requests"] == 2 and out["timesync_answers"] == 2
    assert out["rtt_ms_max"] == pytest.approx(1500.0)
    for i in range(40):  # more requests than are kept: the oldest unanswered are forgotten
        s.request(20.0 + i)
    assert len(s._pending) <= 16


def test_loss_and_jitter_from_the_samples_spacing() -> None:
    rng = random.Random(3)
    s = LinkStats()
    wall = 0.0
    for i in range(5000):  # 20 ms samples, 10 % lost, arrival jitter up to 3 ms
        if rng.random() < 0.1:
            continue
        wall = i * 0.02 + 0.003 * rng.random()
        s.position(i * 0.02, wall)
    out = s.summary()
    assert out["telemetry_interval_ms"] == pytest.approx(20.0)
    assert out["telemetry_loss"] == pytest.approx(0.1, abs=0.015)
    assert 1.0 < out["telemetry_jitter_p99_ms"] < 3.5
    assert "rtt_ms_median" not in out and math.isfinite(out["telemetry_loss"])


@pytest.mark.integration
def test_a_lossy_link_is_measured_in_flight(tmp_path: Path) -> None:
    with sitl_for("px4", *MOCAP, "--lockstep", "--speedup", "0", "--loss", "0.15", "--seed", "5") as url:
        r = fly_once(config(url, "px4"), log_dir=tmp_path)
    k = r.link
    assert k["timesync_requests"] >= 2 and k["timesync_answers"] >= 1  # two a second (of wall time), some lost
    assert 0.0 < k["rtt_ms_median"] < 1000.0  # loopback: the transport's own, whatever the machine's load
    assert k["telemetry_interval_ms"] == pytest.approx(20.0, abs=0.5)
    assert k["telemetry_loss"] == pytest.approx(0.15, abs=0.04)
