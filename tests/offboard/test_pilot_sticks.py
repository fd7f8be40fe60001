"""Pitch and yaw from the pilot: a scripted pilot moves the sticks (MANUAL_CONTROL for pitch, RC_CHANNELS_OVERRIDE
for yaw), the built-in SITL carries them in RC_CHANNELS, and the service follows them in ``sticks`` mode while the
laws hold the plane (lateral position and altitude); in ``hold`` mode its loops hold along-track and heading and
the same sticks change nothing. In lockstep, the pilot's script in the vehicle's time (time_boot_ms)."""

from __future__ import annotations

import contextlib
import itertools
import math
import socket
import threading
from pathlib import Path

import pytest

from pvtol_mav.logs import read_log
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for
from tests.sitl.harness import Client

pytestmark = pytest.mark.integration
LOCKSTEP = ("--lockstep", "--speedup", "0")
PITCH_STICK, YAW_STICK = 0.2, 0.25  # of full deflection: 3 deg of pitch, 15 deg/s of yaw rate (the defaults' 15, 60)


class ScriptedPilot:
    """On the SITL's telemetry: from the first time the vehicle is up 0.9 m (t_h), pitch forward for 1.5 s, back
    for 1.5 s, centred; from t_h + 6 s yaw right for 2 s, centred. Keeps the RC_CHANNELS it sees."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.client = Client(sysid=255, compid=190)
        self.parser = Client().decoder
        self.parser.robust_parsing = True
        self.stop = threading.Event()
        self.rc: list[tuple[int, int, int]] = []  # (time_boot_ms, chan2_raw, chan4_raw)
        self.t_hover_ms: int | None = None
        self.thread = threading.Thread(target=self.run, name="pilot", daemon=True)

    def sticks(self, t_ms: int) -> tuple[float | None, float]:
        """(pitch for MANUAL_CONTROL or None once done, yaw) at vehicle time ``t_ms``."""
        if self.t_hover_ms is None:
            return 0.0, 0.0
        s = (t_ms - self.t_hover_ms) / 1000.0
        pitch = PITCH_STICK if 1.0 <= s < 2.5 else -PITCH_STICK if 2.5 <= s < 4.0 else 0.0
        return (pitch if s < 4.5 else None), (YAW_STICK if 6.0 <= s < 8.0 else 0.0)

    def run(self) -> None:
        mav = self.client.mav
        while not self.stop.is_set():
            try:
                data, sitl = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "RC_CHANNELS":
                    self.rc.append((m.time_boot_ms, m.chan2_raw, m.chan4_raw))
                if kind != "LOCAL_POSITION_NED":
                    continue
                if self.t_hover_ms is None and -m.z > 0.9:
                    self.t_hover_ms = m.time_boot_ms
                pitch, yaw = self.sticks(m.time_boot_ms)
                if pitch is not None:  # x pitch forward +, y roll, z thrust (500 centred), r yaw
                    self.sock.sendto(mav.manual_control_encode(1, round(1000 * pitch), 0, 500, 0, 0).pack(mav), sitl)
                rc = [0] * 18  # 0: leave the channel as it is
                rc[3] = 1500 + round(500 * yaw)
                self.sock.sendto(mav.rc_channels_override_encode(1, 1, *rc).pack(mav), sitl)

    def __enter__(self) -> ScriptedPilot:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        with contextlib.suppress(OSError):
            self.sock.close()


def _fly(mode: str, tmp_path: Path) -> tuple[object, dict[str, list[float]], ScriptedPilot]:
    with ScriptedPilot() as pilot, sitl_for("px4", *MOCAP, *LOCKSTEP, "--mavlink",
                                            f"udpout://127.0.0.1:{pilot.port}") as url:  # fmt: skip
        report = fly_once(config(url, "px4", mission={"hover_s": 14.0, "trajectory": "none"}, pilot={"mode": mode}),
                          log_dir=tmp_path)  # fmt: skip
    return report, read_log(tmp_path), pilot


def _hover(log: dict[str, list[float]], key: str) -> list[float]:
    return [v for v, p in zip(log[key], log["phase"], strict=True) if p == "hover"]


def test_sticks_mode_follows_the_pilot_while_the_laws_hold_the_plane(tmp_path: Path) -> None:
    report, log, pilot = _fly("sticks", tmp_path)
    assert report.ok, report.reason  # type: ignore[attr-defined]
    assert any(c2 == 1500 + 500 * PITCH_STICK for _, c2, _ in pilot.rc)  # the SITL carried the sticks
    assert any(c4 == 1500 + 500 * YAW_STICK for _, _, c4 in pilot.rc)
    pitch_sp = [math.degrees(v) for v in _hover(log, "sp_pitch_rad")]
    assert min(pitch_sp) == pytest.approx(-15.0 * PITCH_STICK, abs=0.1)  # forward stick: nose down
    assert max(pitch_sp) == pytest.approx(15.0 * PITCH_STICK, abs=0.1)
    along, yaw = _hover(log, "along_m"), _hover(log, "yaw_rad")
    assert max(along) > 0.3  # it went forward, where the pilot flew it
    # yaw right at 60 deg/s x 0.25 for as long as the SITL carried the stick: 2 s of the pilot's script, give or take
    # the pilot's lag at each end (its thread answers on the wall clock, a lockstep run at full speed turns that into
    # vehicle time); to 3 deg (RC_CHANNELS at 20 Hz)
    rc = sorted(pilot.rc)
    carried = sum((t1 - t0) / 1000.0 * (c4 - 1500) / 500.0 for (t0, _, c4), (t1, _, _) in itertools.pairwise(rc))
    assert YAW_STICK * 1.0 <= carried <= YAW_STICK * 3.0  # [stick x s]: at least a second of full stick
    assert math.degrees(yaw[-1] - yaw[0]) == pytest.approx(60.0 * carried, abs=3.0)
    # meanwhile the laws held the plane: lateral position and altitude
    lat_err = [a - b for a, b in zip(_hover(log, "lat_m"), _hover(log, "ref_lat_m"), strict=True)]
    up_err = [a - b for a, b in zip(_hover(log, "up_m"), _hover(log, "ref_up_m"), strict=True)]
    assert max(abs(e) for e in lat_err) < 0.1 and max(abs(e) for e in up_err) < 0.05


def test_hold_mode_holds_along_track_and_heading_whatever_the_sticks(tmp_path: Path) -> None:
    report, log, pilot = _fly("hold", tmp_path)
    assert report.ok, report.reason  # type: ignore[attr-defined]
    assert any(c2 == 1500 + 500 * PITCH_STICK for _, c2, _ in pilot.rc)  # the sticks moved
    along, yaw = _hover(log, "along_m"), _hover(log, "yaw_rad")
    assert max(abs(a) for a in along) < 0.05
    assert max(abs(math.degrees(y - yaw[0])) for y in yaw) < 1.0
    assert report.hover_rms_lateral_m <= 0.02 and report.hover_rms_altitude_m <= 0.02  # type: ignore[attr-defined]
