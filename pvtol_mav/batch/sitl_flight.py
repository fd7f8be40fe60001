"""One flight of the service against a built-in SITL child process, in this process: what campaigns and tuning
fly. In lockstep the SITL waits at t = 0 for the service's first setpoint (the idle stream starts at the
connection, so the set-up is flown in lockstep too), then steps frame by frame (a second of the service's silence —
a process descheduled on a loaded machine — before it runs free), and flat out once the service has stopped; the
service runs on vehicle time."""

from __future__ import annotations

import asyncio
import json
import logging
import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pvtol_mav.offboard.report import Report
from pvtol_mav.procs import free_port, start_sitl, stop_process

LOCKSTEP_TIMEOUT_S = 1.0  # [wall s] without a setpoint before a lockstep SITL runs free


@dataclass
class SitlFlight:
    """The service's report (None if it crashed: ``error``) and the SITL's truth (its ``--summary``)."""

    report: Report | None
    truth: dict[str, Any] | None
    error: str = ""


def _watch_landing(port: int, vehicle_s: float, wall_s: float) -> None:
    """After the service yielded (to the pilot, or to the autopilot's failsafe) and closed its link: listen where
    the SITL sends until the vehicle is disarmed or ``vehicle_s`` of vehicle time have passed (``wall_s`` at
    most)."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    try:
        t_first: float | None = None
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            m = conn.recv_match(type=["HEARTBEAT", "ATTITUDE"], blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT":
                if m.get_srcComponent() == 1 and not m.base_mode & 128:
                    return
                continue
            t_first = m.time_boot_ms / 1e3 if t_first is None else t_first
            if m.time_boot_ms / 1e3 - t_first > vehicle_s:
                return
    finally:
        conn.close()


def fly_in_sitl(
    overrides: dict[str, dict[str, Any]],
    *,
    seed: int,
    sitl_args: Sequence[str] = (),
    lockstep: bool = True,
    speedup: float = 3.0,
    timeout_s: float = 240.0,
) -> SitlFlight:
    """Fly the configuration ``overrides`` (``load_config``'s, without ``link.connect``) against ``python -m sitl
    SITL_ARGS --seed SEED``; after a flight the service did not end disarmed, give the vehicle 20 s of vehicle
    time to land by itself (a pilot, a failsafe)."""
    from pvtol_mav.config import load_config
    from pvtol_mav.runner import fly

    logging.getLogger("pvtol_mav").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        port = free_port()
        clock = ["--lockstep", "--lockstep-timeout", str(LOCKSTEP_TIMEOUT_S), "--speedup", "0"] if lockstep \
            else ["--speedup", str(speedup)]  # fmt: skip
        sitl = start_sitl(
            ["--connect", f"udpout://127.0.0.1:{port}", *clock, "--seed", str(seed), "--boot-s", "0", *sitl_args,
             "--summary", str(summary), "-q"],  # boot fast-forwarded
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        link: dict[str, Any] = {"autopilot": "px4", **overrides.get("link", {}), "connect": f"udpin://127.0.0.1:{port}"}
        link.update({"vehicle_clock": True} if lockstep else {"time_scale": speedup})
        report, error = None, ""
        try:
            report = asyncio.run(asyncio.wait_for(fly(load_config(None, {**overrides, "link": link})), timeout_s))
            if not report.disarmed:
                _watch_landing(port, 20.0, 60.0 if lockstep else 20.0 / speedup + 10.0)
        except Exception as exc:  # a crash of the service is an outcome to report, not to hide
            error = repr(exc)
        finally:
            stop_process(sitl, 10.0)
        truth = json.loads(summary.read_text()) if summary.exists() else None
    return SitlFlight(report, truth, error)
