"""``pvtol-mav plot`` on what a user has after a flight: the service's log directory and CSV, the MAVLink tlog the
service writes beside it (as any ground station's), and a PX4 ULog; each drawn with its phases and its thrust."""

from __future__ import annotations

import struct
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest

from pvtol_mav.logs import log_kind, plot_flight, read_trace
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short built-in-SITL flight (PX4 flavour, lockstep) with its flight.csv and flight.tlog."""
    log = tmp_path_factory.mktemp("flight")
    with sitl_for("px4", *MOCAP, "--lockstep", "--speedup", "0") as url:
        report = fly_once(config(url, "px4", mission={"hover_s": 2.0, "step_m": 0.5, "trajectory_s": 5.0}),
                          log_dir=log)  # fmt: skip
    assert report.landed and report.disarmed, report.reason
    return log


@pytest.mark.integration
def test_the_tlog_of_a_flight_is_plotted_with_its_modes_as_phases_and_its_thrust(flown: Path) -> None:
    tlog = flown / "flight.tlog"
    assert log_kind(tlog) == ("tlog", tlog)
    trace = read_trace(tlog)
    names = [name for _, _, name in trace.phases]
    assert "OFFBOARD: in air" in names and any("disarmed" in n for n in names), names
    assert {"up", "lat", "roll_deg", "sp_roll_deg", "thrust", "autopilot_thrust"} <= set(trace.series)
    assert max(trace.series["up"].v) > 0.8  # the take-off to 1 m, from the arming point
    assert 0.2 < sum(trace.series["thrust"].v) / len(trace.series["thrust"].v) < 0.8
    assert trace.landed_s is not None  # EXTENDED_SYS_STATE: on the ground again after the flight
    p = subprocess.run([sys.executable, "-m", "pvtol_mav", "plot", str(tlog)], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert p.returncode == 0, p.stderr
    out = flown / "flight.tlog.png"
    assert p.stdout.strip() == str(out) and out.read_bytes()[:8] == PNG and out.stat().st_size > 20_000


@pytest.mark.integration
def test_the_csv_is_plotted_with_the_service_phases_and_the_autopilots_landing(flown: Path, tmp_path: Path) -> None:
    trace = read_trace(flown)
    assert trace.source == "CSV"
    assert [name for _, _, name in trace.phases][:4] == ["takeoff", "hover", "trajectory", "land"]
    # the touchdown the autopilot reports, from the tlog beside: where the altitude estimate's drift on the ground
    # shows against the landing reference's -0.15 m
    assert trace.landed_s is not None and trace.phases[0][0] < trace.landed_s <= trace.phases[-1][1] + 1.0
    out = plot_flight(flown / "flight.csv", tmp_path / "csv.png")
    assert out.read_bytes()[:8] == PNG and out.stat().st_size > 20_000


def _ulog(path: Path, topics: dict[str, tuple[Sequence[tuple[str, str]], Sequence[Sequence[float]]]]) -> None:
    """A minimal ULog (the format's header, flag bits, formats, subscriptions and data), as PX4 writes it."""
    codes = {"uint64_t": "Q", "float": "f", "uint8_t": "B", "bool": "?"}

    def msg(kind: bytes, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), kind[0]) + payload

    out = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0) + msg(b"B", bytes(40))
    for name, (fields, _) in topics.items():
        spec = "".join(f"{t} {n};" for t, n in [("uint64_t", "timestamp"), *fields])
        out += msg(b"F", f"{name}:{spec}".encode())
    for i, name in enumerate(topics):
        out += msg(b"A", struct.pack("<BH", 0, i) + name.encode())
    for i, (_name, (fields, rows)) in enumerate(topics.items()):
        fmt = "<Q" + "".join(codes[t.split("[")[0]] * (int(t.split("[")[1][:-1]) if "[" in t else 1)
                             for t, _ in fields)  # fmt: skip
        for row in rows:
            out += msg(b"D", struct.pack("<H", i) + struct.pack(fmt, int(row[0] * 1e6), *row[1:]))
    path.write_bytes(out)


def test_a_px4_ulog_is_plotted_with_its_nav_states_and_thrust(tmp_path: Path) -> None:
    """PX4's own log (its SITL is not in CI: a ULog written here in PX4's format with the topics plot reads)."""
    ts = [i * 0.1 for i in range(200)]  # 20 s: on the ground, up to 1 m in OFFBOARD, down, landed, disarmed
    up = [min(1.0, max(0.0, (t - 4.0) / 3.0)) if t < 12 else max(0.0, 1.0 - (t - 12.0) / 3.0) for t in ts]
    ulg = tmp_path / "log_1.ulg"
    _ulog(ulg, {
        "vehicle_local_position": ([("float", "x"), ("float", "y"), ("float", "z")],
                                   [(t, 0.0, 0.01 * t, -u) for t, u in zip(ts, up, strict=True)]),
        "vehicle_attitude": ([("float[4]", "q")], [(t, 1.0, 0.0, 0.0, 0.0) for t in ts]),
        "vehicle_attitude_setpoint": ([("float[4]", "q_d"), ("float[3]", "thrust_body")],
                                      [(t, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.5) for t in ts]),
        "vehicle_status": ([("uint8_t", "arming_state"), ("uint8_t", "nav_state")],
                           [(0.0, 1, 2), (3.0, 2, 14), (16.0, 2, 18), (18.5, 1, 18)]),
        "vehicle_land_detected": ([("bool", "landed")], [(0.0, True), (4.5, False), (15.2, True)]),
    })  # fmt: skip
    assert log_kind(ulg) == ("ulog", ulg)
    trace = read_trace(ulg)
    assert [name for _, _, name in trace.phases] == ["POSCTL, disarmed", "OFFBOARD", "AUTO.LAND",
                                                     "AUTO.LAND, disarmed"]  # fmt: skip
    assert trace.series["thrust"].v[0] == pytest.approx(0.5)
    assert max(trace.series["up"].v) == pytest.approx(1.0, abs=1e-6)
    assert trace.landed_s == pytest.approx(15.2)
    out = plot_flight(ulg)
    assert out == tmp_path / "log_1.ulg.png" and out.read_bytes()[:8] == PNG


def test_what_is_not_a_flight_log_is_one_line_and_exit_2(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    p = subprocess.run([sys.executable, "-m", "pvtol_mav", "plot", str(junk)], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert "neither the service's CSV, a MAVLink tlog nor a PX4 ULog" in p.stderr
