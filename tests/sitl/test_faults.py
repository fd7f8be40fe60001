"""Faults are reproducible from a seed: link loss, latency, outages, sensor dropouts, gusts, pilot mode switches,
and fault files with clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl.faults import FaultConfigError, Faults, LinkFaults, WindModel, load_faults
from tests.sitl.harness import in_process, run_for


def _count(faults: Faults, seed: int = 0, seconds: float = 5.0) -> tuple[int, list[int]]:
    sitl, ep = in_process(autopilot="px4", faults=faults, seed=seed)
    run_for(sitl, seconds)
    sitl.flush()
    return len(ep.of("LOCAL_POSITION_NED")), [m.time_boot_ms for m in ep.of("LOCAL_POSITION_NED")]


def test_loss_is_its_probability_and_reproducible() -> None:
    # 20 s at 50 Hz: 1000 samples, so that +-0.05 is 3.5 standard deviations of the drawn loss ratio
    clean, _ = _count(Faults(), seconds=20.0)
    lossy, times_a = _count(Faults(downlink=LinkFaults(loss=0.3)), seed=5, seconds=20.0)
    _, times_b = _count(Faults(downlink=LinkFaults(loss=0.3)), seed=5, seconds=20.0)
    _, times_c = _count(Faults(downlink=LinkFaults(loss=0.3)), seed=6, seconds=20.0)
    assert lossy / clean == pytest.approx(0.7, abs=0.05)
    assert times_a == times_b and times_a != times_c


def test_latency_and_outage() -> None:
    sitl, ep = in_process(autopilot="px4", faults=Faults(downlink=LinkFaults(latency_s=0.1, outages=((2.0, 1.0),))))
    run_for(sitl, 4.0)
    stamps = [m.time_boot_ms for m in ep.of("LOCAL_POSITION_NED")]
    # delivered 0.1 s late: at t = 4 s the newest delivered sample is from t = 3.9 s
    assert max(stamps) == pytest.approx(3900, abs=21)
    assert not [t for t in stamps if 2000 <= t < 3000]  # the outage window
    assert sitl.downlink.dropped > 0


def test_a_latency_that_steps_in_flight() -> None:
    f = LinkFaults(latency_s=0.02, latency_steps=((3.0, 0.2),))
    assert f.latency_at(2.99) == 0.02 and f.latency_at(3.0) == 0.2 and f.latency_at(100.0) == 0.2
    sitl, ep = in_process(autopilot="px4", faults=Faults(downlink=f))
    run_for(sitl, 5.0)
    stamps = [m.time_boot_ms for m in ep.of("LOCAL_POSITION_NED")]
    assert max(stamps) == pytest.approx(4800, abs=21)  # 0.2 s late from t = 3 s on
    with pytest.raises(FaultConfigError, match="latency_steps"):
        LinkFaults(latency_steps=((1.0, -0.1),))


def test_sensor_dropout_stops_the_position_estimate() -> None:
    sitl, ep = in_process(autopilot="px4", faults=Faults(sensor_dropouts=((1.0, 0.5),)))
    run_for(sitl, 2.0)
    stamps = [m.time_boot_ms for m in ep.of("LOCAL_POSITION_NED")]
    assert not [t for t in stamps if 1000 <= t < 1500] and [t for t in stamps if t >= 1500]
    assert len(ep.of("ATTITUDE")) > 95  # attitude keeps flowing


def test_gusts_push_a_hovering_vehicle() -> None:
    from sitl.plants.base import RigidState

    wind = WindModel(gust_peak_m_s=6.0, gust_duration_s=2.0, gust_rate_hz=1.0)
    sitl, _ = in_process(autopilot="px4", faults=Faults(wind=wind), seed=2)
    sitl.plant.state = RigidState(pos_ned_m=(0.0, 0.0, -5.0), on_ground=False)
    assert any(abs(sitl.wind.at(t / 10)[0]) + abs(sitl.wind.at(t / 10)[1]) > 1.0 for t in range(50))
    # unpowered and disarmed it just falls; with the gusts the fall drifts sideways
    run_for(sitl, 0.9)
    n, e, _ = sitl.plant.state.pos_ned_m
    assert abs(n) + abs(e) > 0.01


def test_scripted_pilot_mode_switch() -> None:
    sitl, _ = in_process(autopilot="px4", faults=Faults(pilot_mode_switch=((1.0, "STABILIZED"),)))
    run_for(sitl, 1.5)
    assert sitl.autopilot.mode == "STABILIZED"
    assert any("pilot mode switch" in e.text for e in sitl.autopilot.events)


def test_fault_file(tmp_path: Path) -> None:
    f = tmp_path / "faults.toml"
    f.write_text(
        "sensor_dropouts = [[10.0, 0.5]]\npilot_mode_switch = [[30.0, 'POSCTL']]\n"
        "[uplink]\nloss = 0.1\nlatency_s = 0.02\noutages = [[5.0, 1.5]]\n[wind]\ngust_peak_m_s = 3.0\n"
    )
    faults = load_faults(f)
    assert faults.uplink.loss == 0.1 and faults.uplink.outages == ((5.0, 1.5),)
    assert faults.wind.gust_peak_m_s == 3.0 and faults.sensor_dropouts == ((10.0, 0.5),)
    f.write_text("[uplink]\nlos = 0.1\n")
    with pytest.raises(FaultConfigError, match=r"unknown key.*los"):
        load_faults(f)
    f.write_text("[uplink]\nloss = 3\n")
    with pytest.raises(FaultConfigError, match="loss must be in"):
        load_faults(f)
    f.write_text("not toml [")
    with pytest.raises(FaultConfigError, match="cannot read fault file"):
        load_faults(f)
