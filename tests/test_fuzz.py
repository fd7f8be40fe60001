"""Fuzzing both MAVLink inputs during a flight, the service's on the autopilot's own route (reduced size in CI:
10,000 packets each at 2,000/s;
`pvtol-mav fuzz` runs 100,000). Nothing crashes, no non-finite or out-of-limit setpoint is sent, the flight keeps
its accuracy, and the rejected input is counted at both ends."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pvtol_mav.batch.fuzz import fuzz_flight
from pvtol_mav.logs import read_log
from pvtol_mav.offboard.setpoint import Limits
from tests.offboard.harness import TELEMETRY_TIMEOUT_S

pytestmark = pytest.mark.integration


def test_fuzzed_flight(tmp_path: Path) -> None:
    # the flight is judged, not the machine: the staleness watchdog as long as the other flight tests' (harness)
    r = fuzz_flight(
        10_000, seed=3, speedup=2.0, log_dir=tmp_path, failsafe={"telemetry_timeout_s": TELEMETRY_TIMEOUT_S}
    )
    assert r.packets_to_service >= 10_000 and r.packets_to_sitl >= 10_000
    assert r.replaced > 50 and r.from_elsewhere > 3000
    rep, sitl = r.report, r.sitl["counters"]
    assert rep["ok"], rep["reason"]  # it flew, landed and disarmed: nothing crashed
    assert rep["hover_rms_lateral_m"] <= 0.02 and rep["hover_rms_altitude_m"] <= 0.02
    # every setpoint the law sent, from the log: finite and inside the limits
    log, lim = read_log(tmp_path), Limits()
    for key in ("sp_roll_rad", "sp_pitch_rad", "sp_yaw_rad", "sp_thrust", "u1", "u2"):
        assert all(math.isfinite(v) for v in log[key]), key
    assert all(lim.thrust_min <= v <= lim.thrust_max for v in log["sp_thrust"])
    assert max(abs(v) for v in log["sp_roll_rad"]) <= lim.tilt_max_rad
    # counted at both ends
    assert rep["rejected_samples"] > 500 and rep["counters"]["bad_data"] > 500
    # the noise from elsewhere never reached the parser (but what came before the autopilot's first HEARTBEAT or
    # after the link closed, or overflowed the socket); the route's, one stream with the autopilot's, raised no alarm
    assert rep["counters"]["foreign_datagrams"] >= 0.8 * r.from_elsewhere
    assert "sequence_conflicts" not in rep["counters"]
    assert sitl["link_bad_data"] > 500 and sitl["autopilot_attitude_target_rejected"] > 500
    assert sitl["rx_wrong_target"] > 500 and sitl.get("rx_handler_errors", 0) == 0
    assert r.sitl["landed"] and not r.sitl["armed"]
