"""The height held on the downward rangefinder (offboard/rangeheight.py): the estimate's wandering height error
taken out, continuity when the range comes and goes, an estimator reset's height step absorbed, one bad echo
bounded, and what is not a downward range in bounds left unused."""

from __future__ import annotations

import itertools
import math
import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink's first import: it picks the protocol then

from pymavlink import mavutil

from pvtol_mav.link.connection import mavlink_encoder
from pvtol_mav.link.samples import AttitudeSample, PositionSample
from pvtol_mav.offboard.rangeheight import INNOVATION_MAX_M, RangeHeight, RangeSample
from pvtol_mav.offboard.vehicle import Vehicle

DOWN = 25  # MAV_SENSOR_ROTATION_PITCH_270
T = 0.02


def _error(t: float) -> tuple[float, float]:
    """A GPS-grade height error [m, down] and its rate: 0.2 m of wander over seconds and a 0.06 m/s sink."""
    return 0.2 * math.sin(0.7 * t) + 0.06 * t, 0.14 * math.cos(0.7 * t) + 0.06


def _fly(rh: RangeHeight, t0: float, t1: float, range_on: bool = True, roll: float = 0.1) -> list[tuple[float, ...]]:
    """A vehicle at a true 0.2 m (bobbing 5 cm at 0.5 Hz), tilted ``roll`` rad; returns (t, true down, corrected
    down, true vd, corrected vd) at each sample."""
    out = []
    n = round((t1 - t0) / T)
    for i in range(n):
        t = t0 + i * T
        true_d = -0.2 - 0.05 * math.sin(math.pi * t)
        true_vd = -0.05 * math.pi * math.cos(math.pi * t)
        e, e_rate = _error(t)
        pos = PositionSample(t, 0.0, 0.0, true_d + e, 0.0, 0.0, true_vd + e_rate)
        att = AttitudeSample(t, roll, 0.0, 0.0, 0.0, 0.0, 0.0)
        if range_on:
            slant = -true_d / (math.cos(roll) * math.cos(0.0))
            rh.on_range(RangeSample(t, math.floor(slant * 100) / 100, 0.0, 100.0, DOWN, 0), pos, att)
        c = rh.correct(pos)
        out.append((t, true_d, c.down_m, true_vd, c.vd_m_s))
    return out


def test_the_estimates_wandering_height_is_taken_out_to_a_centimetre() -> None:
    rh = RangeHeight(5.0)
    rows = _fly(rh, 0.0, 30.0)
    settled = [r for r in rows if r[0] >= 3.0]
    offset = settled[0][2] - settled[0][1]  # the error at the datum stays as a constant: heights are relative
    worst = max(abs(c - d - offset) for _, d, c, _, _ in settled)
    raw = max(abs(_error(t)[0] - _error(3.0)[0]) for t, *_ in settled)
    assert raw > 1.5  # the estimate alone: metres off by the end
    assert worst <= 0.012, worst
    v_err = [cv - v for _, _, _, v, cv in settled]
    v_rms = math.sqrt(sum(e * e for e in v_err) / len(v_err))
    assert v_rms <= 0.02 and max(map(abs, v_err)) <= 0.05, v_rms  # the estimate's (0.06-0.2 m/s) out too
    assert rh.used == len(rows) and rh.refused == 0


def test_the_height_holds_when_the_range_goes_and_steps_nowhere_when_it_returns() -> None:
    rh = RangeHeight(5.0)
    rows = _fly(rh, 0.0, 10.0)
    away = _fly(rh, 10.0, 11.0, range_on=False)
    back = _fly(rh, 11.0, 14.0)
    seq = rows + away + back
    steps = [abs(b[2] - a[2]) for a, b in itertools.pairwise(seq)]
    assert max(steps) <= 0.025  # never more than the vehicle's own motion and the tracker's slew in one sample
    off0 = rows[-1][2] - rows[-1][1]
    # away for 1 s the correction is held: the estimate's own drift over that second shows (<= 0.2 m)
    drift = abs((away[-1][2] - away[-1][1]) - off0)
    assert 0.005 < drift <= 0.2
    assert abs((back[-1][2] - back[-1][1]) - off0) <= 0.012  # back on the range's height


def test_one_bad_echo_moves_the_height_by_at_most_one_slew_step() -> None:
    rh = RangeHeight(5.0)
    _fly(rh, 0.0, 5.0, roll=0.0)
    t = 5.0
    e, er = _error(t)
    pos = PositionSample(t, 0.0, 0.0, -0.2 + e, 0.0, 0.0, er)
    att = AttitudeSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    before = rh.correct(pos).down_m
    assert rh.on_range(RangeSample(t, 3.0, 0.0, 100.0, DOWN, 0), pos, att)  # an echo 2.8 m off
    after = rh.correct(pos).down_m
    gain = 2.0 * 0.8 * 2.0 * math.pi * T
    assert abs(after - before) <= INNOVATION_MAX_M * gain * 1.5 + 1e-3, after - before


def test_what_is_not_a_downward_range_in_bounds_is_not_used() -> None:
    rh = RangeHeight(2.0)
    pos = PositionSample(1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
    att = AttitudeSample(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    refused = [
        RangeSample(1.0, 1.0, 0.0, 100.0, 0, 0),  # forward-facing
        RangeSample(1.0, 1.0, 0.0, 100.0, DOWN, 1),  # marked invalid
        RangeSample(1.0, 655.35, 0.0, 100.0, DOWN, 0),  # out of its range (PX4: UINT16_MAX cm)
        RangeSample(1.0, 0.1, 0.2, 100.0, DOWN, 0),  # under its minimum
        RangeSample(1.0, 3.0, 0.0, 100.0, DOWN, 0),  # above range_height_m
        RangeSample(1.0, math.nan, 0.0, 100.0, DOWN, 0),
        RangeSample(9.0, 1.0, 0.0, 100.0, DOWN, 0),  # stamped far from the estimate's sample
    ]
    for r in refused:
        assert not rh.on_range(r, pos, att), r
    assert not rh.on_range(RangeSample(1.0, 1.0, 0.0, 100.0, DOWN, 0), pos, None)
    assert not rh.engaged and rh.correct(pos) == pos and rh.refused == len(refused)


def _wire(enc: Any, msg: Any) -> Any:
    return mavutil.mavlink.MAVLink(None).parse_buffer(bytes(msg.pack(enc)))[0]


def test_the_vehicle_flies_the_range_height_and_absorbs_an_estimator_height_reset() -> None:
    enc = mavlink_encoder(1, 1)
    v = Vehicle(1.0, 0.5, range_max_m=5.0)
    v.target = (1, 1)
    resets = []
    for i in range(200):
        ms = 1000 + 20 * i
        jump = 0.6 if i >= 150 else 0.0  # the estimate's height resets by 0.6 m at sample 150
        v.on_message(_wire(enc, enc.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
        seen = v.on_message(_wire(enc, enc.local_position_ned_encode(ms, 0.0, 0.0, -0.5 + jump, 0.0, 0.0, 0.0)))
        assert seen is not None and seen.kind == "position"
        resets.append(seen.reset)
        v.on_message(_wire(enc, enc.distance_sensor_encode(ms, 0, 10000, 50, 0, 0, DOWN, 0)))
    assert v.raw_pos is not None and v.pos is not None
    assert abs(v.raw_pos.down_m - 0.1) < 1e-6  # the estimate as it came, stepped
    assert abs(v.pos.down_m - (-0.5)) <= 0.01  # the height flown did not step
    assert resets == [None] * 200 and v.resets.count == 1
    # another system's range is not ours
    other = mavlink_encoder(2, 1)
    assert v.on_message(_wire(other, other.distance_sensor_encode(5000, 0, 10000, 300, 0, 0, DOWN, 0))) is None


def test_without_range_height_the_estimate_is_flown_as_it_came() -> None:
    enc = mavlink_encoder(1, 1)
    v = Vehicle(1.0, 0.5)
    v.target = (1, 1)
    v.on_message(_wire(enc, enc.attitude_encode(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    v.on_message(_wire(enc, enc.local_position_ned_encode(1000, 0.0, 0.0, -0.5, 0.0, 0.0, 0.0)))
    v.on_message(_wire(enc, enc.distance_sensor_encode(1000, 0, 10000, 90, 0, 0, DOWN, 0)))
    v.on_message(_wire(enc, enc.local_position_ned_encode(1020, 0.0, 0.0, -0.5, 0.0, 0.0, 0.0)))
    assert v.pos == v.raw_pos and v.range is None
