"""``demo --gcs URL``: the built-in SITL serves a ground station's endpoint beside the service's, as PX4's SITL
sends to 14550 (the default ``udpout://127.0.0.1:14550``; ``--gcs none``: off). Tried as a new user would: a
ground station listening there sees the vehicle's HEARTBEAT and position while the demo flies."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pvtol_mav.cli import build_parser
from pvtol_mav.procs import free_port, start_child, stop_process
from tests.sitl.harness import observer

ROOT = Path(__file__).resolve().parents[1]


def test_gcs_defaults_to_14550_and_none_turns_it_off() -> None:
    p = build_parser()
    assert p.parse_args(["demo"]).gcs == "udpout://127.0.0.1:14550"
    assert p.parse_args(["demo", "--gcs", "none"]).gcs is None
    assert p.parse_args(["demo", "--gcs", "tcpin://127.0.0.1:5790"]).gcs == "tcpin://127.0.0.1:5790"
    with pytest.raises(SystemExit):
        p.parse_args(["demo", "--gcs", "bluetooth"])


@pytest.mark.integration
def test_a_ground_station_sees_the_demo_fly(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    gcs = observer(f"udpin:127.0.0.1:{port}")
    short = tmp_path / "short.toml"
    short.write_text('[mission]\nhover_s = 2.0\ntrajectory = "none"\ntakeoff_ramp_s = 2.0\nland_ramp_s = 2.0\n')
    # the range aid off (gps): the short mission's 2 s hover ends 0.4 m off its lateral target at times on stock
    # PX4's estimate (px4-stock, the default), its lateral velocity wrong by 0.3 m/s, as the real SIH's
    demo = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--config", str(short), "--quiet", "--log",
                        str(tmp_path / "log"), "--gcs", f"udpout://127.0.0.1:{port}", "--sitl-arg=--sensors",
                        "--sitl-arg=gps"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    seen: dict[str, int] = {}
    try:
        deadline = time.monotonic() + 240
        while demo.poll() is None and time.monotonic() < deadline:
            m = gcs.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
        out = demo.communicate(timeout=30)[0].decode(errors="replace")
    finally:
        stop_process(demo)
        gcs.close()
    assert demo.returncode == 0, out
    assert f"udpout://127.0.0.1:{port}" in out
    assert seen.get("HEARTBEAT", 0) >= 2 and seen.get("LOCAL_POSITION_NED", 0) >= 10, seen
    assert "ATTITUDE" in seen and "GLOBAL_POSITION_INT" in seen, seen
