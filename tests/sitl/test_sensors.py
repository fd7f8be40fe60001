"""sitl.sensors: the velocity's own wandering error (``SensorModel.vel_wander_std_m_s``), the range aid's sinking
height (``range_aid_above_m``, ``range_aid_sink_m_s``) and the ``px4-stock`` preset (docs/fidelity.md, "PX4 SIH's
estimate with stock parameters")."""

from __future__ import annotations

import random
import statistics

import pytest

from sitl.plants.base import RigidState
from sitl.sensors import PRESETS, SensorModel, Sensors

DT = 0.02


def _corr(x: list[float], lag: int) -> float:
    return statistics.correlation(x[:-lag], x[lag:])


def test_velocity_wander_is_its_own_gauss_markov_error_not_the_positions_rate() -> None:
    """A velocity error of 0.15 m/s (north, east), correlated e^-1 over its 3 s, the position estimate untouched by
    it: the velocity then disagrees with the rate of the position, as stock EKF2's horizontal velocity does."""
    model = SensorModel(0.0, 0.0, 0.0, 0.0, vel_wander_std_m_s=(0.15, 0.15, 0.0), vel_wander_tau_s=3.0)
    sensors = Sensors(model, random.Random(7))
    still = RigidState()
    est = [sensors.measure(still, DT * k) for k in range(100_000)]  # 2000 s
    vn = [e.vel_ned_m_s[0] for e in est]
    assert statistics.pstdev(vn) == pytest.approx(0.15, rel=0.15)
    assert _corr(vn, round(3.0 / DT)) == pytest.approx(0.37, abs=0.1)
    assert statistics.pstdev([e.vel_ned_m_s[2] for e in est]) == 0.0
    assert all(e.pos_ned_m == (0.0, 0.0, 0.0) for e in est)


def test_velocity_wander_survives_snapshot_and_restore() -> None:
    model = SensorModel(vel_wander_std_m_s=(0.1, 0.1, 0.0))
    a = Sensors(model, random.Random(3))
    still = RigidState()
    for k in range(50):
        a.measure(still, DT * k)
    snap = a.snapshot()
    first = [a.measure(still, DT * (50 + k)).vel_ned_m_s for k in range(20)]
    a.restore(snap)
    again = [a.measure(still, DT * (50 + k)).vel_ned_m_s for k in range(20)]
    assert first == again


def test_range_aid_sinks_the_height_above_its_height_and_the_error_stays_below() -> None:
    """Above ``range_aid_above_m`` the height estimate sinks at ``range_aid_sink_m_s`` (the vertical velocity
    carrying it); below, the error it made stays and no longer grows."""
    model = SensorModel(0.0, 0.0, 0.0, 0.0, range_aid_above_m=0.28, range_aid_sink_m_s=0.06)
    sensors = Sensors(model, random.Random(1))
    up = RigidState(pos_ned_m=(0.0, 0.0, -1.0))
    est = [sensors.measure(up, DT * k) for k in range(501)]  # 10 s at 1 m
    assert est[-1].pos_ned_m[2] - -1.0 == pytest.approx(0.6, abs=1e-6)  # 0.6 m lower than the truth
    assert est[-1].vel_ned_m_s[2] == pytest.approx(0.06)
    low = RigidState(pos_ned_m=(0.0, 0.0, -0.2))
    later = [sensors.measure(low, DT * (501 + k)) for k in range(500)]
    assert later[-1].pos_ned_m[2] - -0.2 == pytest.approx(0.6, abs=2e-3) and later[-1].vel_ned_m_s[2] == 0.0
    with pytest.raises(ValueError, match="range_aid"):
        SensorModel(range_aid_above_m=-1.0)


def test_velocity_wander_must_be_non_negative_with_a_positive_tau() -> None:
    with pytest.raises(ValueError, match="vel_wander"):
        SensorModel(vel_wander_std_m_s=(-0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match="vel_wander"):
        SensorModel(vel_wander_tau_s=0.0)


def test_presets_without_velocity_wander_draw_as_before() -> None:
    """A preset with no ``vel_wander_std_m_s`` draws no numbers for it: its seeds give the estimates they gave."""
    gps = PRESETS["gps"]
    assert gps.vel_wander_std_m_s == (0.0, 0.0, 0.0)
    a, b = Sensors(gps, random.Random(5)), Sensors(gps, random.Random(5))
    still = RigidState()
    assert [a.measure(still, DT * k) for k in range(100)] == [b.measure(still, DT * k) for k in range(100)]


def _flight_corr(flights: list[list[float]], lag: int) -> float:
    """The autocorrelation at ``lag`` samples within flights, each flight's own mean removed, pooled (as
    benchmarks.px4_estimate computes the real one)."""
    num = den = 0.0
    for f in flights:
        m = statistics.fmean(f)
        x = [v - m for v in f]
        num += sum(a * b for a, b in zip(x, x[lag:], strict=False)) / (len(x) - lag)
        den += sum(v * v for v in x) / len(x)
    return num / den


def _rate(x: list[float], n: int) -> list[float]:
    return [(b - a) / (n * DT) for a, b in zip(x, x[n:], strict=False)]


def test_px4_stock_preset_is_stock_ekf2_on_sih() -> None:
    """``px4-stock`` against the real figures (docs/fidelity.md, six boots): near the ground (no range aid) the height
    error smooth and slow (0.12-0.44 m std per 30 s flight about its trend; correlated 0.63-0.96 at 1 s, 0.08-0.75
    at 3 s),
    its rate in the vertical velocity; at 1 m it sinks at 0.06 m/s besides; the horizontal velocity an error of its
    own (0.11 m/s north, 0.32 m/s east), barely correlated with the position error's rate (0.1-0.41); 1000 s of a
    still vehicle at 50 Hz, in 30 s flights."""
    sensors = Sensors(PRESETS["px4-stock"], random.Random(11))
    still = RigidState()
    est = [sensors.measure(still, DT * k) for k in range(50_000)]
    down = [e.pos_ned_m[2] for e in est]
    flights = [down[k : k + 1500] for k in range(0, len(down) - 1500, 1500)]
    assert 0.12 <= statistics.median(statistics.pstdev(f) for f in flights) <= 0.44
    # the real boots' detrended range: 0.63-0.96 at 1 s, 0.08-0.75 at 3 s (medians 0.9, 0.5)
    assert 0.63 <= _flight_corr(flights, 50) <= 0.96 and 0.08 <= _flight_corr(flights, 150) <= 0.75
    # smooth, its rate in the velocity estimate
    n = round(0.5 / DT)
    vz = [e.vel_ned_m_s[2] for e in est]
    vz_mean = [statistics.fmean(vz[k : k + n]) for k in range(0, len(vz) - n, 5)]
    assert statistics.correlation(_rate(down, n)[::5][: len(vz_mean)], vz_mean) > 0.9
    assert 0.05 <= statistics.pstdev(vz) <= 0.18
    for axis, real in ((0, 0.11), (1, 0.32)):
        pos = [e.pos_ned_m[axis] for e in est]
        vel = [e.vel_ned_m_s[axis] for e in est]
        assert statistics.pstdev(vel) == pytest.approx(real, rel=0.25)
        v_mean = [statistics.fmean(vel[k : k + n]) for k in range(0, len(vel) - n, 5)]
        assert statistics.correlation(_rate(pos, n)[::5][: len(v_mean)], v_mean) < 0.6
        assert statistics.pstdev(_rate(pos, n)) < 0.12  # the position smooth: 0.05-0.1 m/s over 0.5 s
    # at 1 m the range aid is on: 30 s later the estimate reads ~1.8 m lower (the real: 0.7-3 m by a flight's end)
    up = RigidState(pos_ned_m=(0.0, 0.0, -1.0))
    t0 = DT * 50_000
    first = sensors.measure(up, t0).pos_ned_m[2]
    last = [sensors.measure(up, t0 + DT * k) for k in range(1, 1501)][-1]
    assert 0.8 <= last.pos_ned_m[2] - first <= 2.8
