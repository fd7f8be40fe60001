"""Flying the service against the built-in SITL in tests: each test its own ports."""

from __future__ import annotations

import asyncio
import contextlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pvtol_mav.config import Config, load_config
from pvtol_mav.offboard.report import Report
from pvtol_mav.procs import sitl_link
from pvtol_mav.runner import fly
from tests.sitl.harness import sitl_process

ROOT = Path(__file__).resolve().parents[2]


# On a busy machine a process can wait its turn for a good part of a second. Where a test is not about the link's
# timeouts, they are long enough for that: in lockstep the vehicle waits for the service (and runs free with the
# last setpoint only after LOCKSTEP_TIMEOUT_S of wall time without one), and the service's staleness watchdog,
# in wall time (vehicle time over the speed-up), fires after TELEMETRY_TIMEOUT_S. The tests of those timeouts
# set their own.
LOCKSTEP_TIMEOUT_S = "2"
TELEMETRY_TIMEOUT_S = 5.0


# The flavours' default estimate is their real SITL's (PX4 SIH's GPS-grade EKF2: the service hovers within 6-11 cm
# there; ArduCopter's EKF3: ~1 cm). The flights that check the laws' own figures (a hover within 2 cm, a step
# settling within 5 cm) fly a motion-capture estimate; tests/offboard/test_matching_estimate.py flies the defaults.
MOCAP = ("--sensors", "mocap")


@contextlib.contextmanager
def sitl_for(autopilot: str, *extra: str, log_path: Path | None = None, real_boot: bool = False) -> Iterator[str]:
    """A SITL process (its boot fast-forwarded unless ``real_boot``); yields the URL the service connects to."""
    if "--lockstep" in extra and "--lockstep-timeout" not in extra:
        extra = (*extra, "--lockstep-timeout", LOCKSTEP_TIMEOUT_S)
    sitl_url, connect = sitl_link(autopilot)
    with sitl_process("--autopilot", autopilot, "--connect", sitl_url, *extra, log_path=log_path, real_boot=real_boot):
        yield connect


def config(connect: str, autopilot: str, path: Path | None = None, **sections: dict[str, Any]) -> Config:
    overrides: dict[str, dict[str, Any]] = {"link": {"connect": connect, "autopilot": autopilot},
                                            "failsafe": {"telemetry_timeout_s": TELEMETRY_TIMEOUT_S}}  # fmt: skip
    for sec, values in sections.items():
        overrides.setdefault(sec, {}).update(values)
    return load_config(path, overrides)


def tlog_kinds(tlog: Path) -> dict[str, int]:
    """What ``mavlogdump.py`` (pymavlink's own reader, as users run it) reads in a tlog: message counts by type."""
    exe = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run([sys.executable, str(exe), "--types", "HEARTBEAT,LOCAL_POSITION_NED,SET_ATTITUDE_TARGET",
                          str(tlog)], capture_output=True, text=True, check=True, timeout=120).stdout  # fmt: skip
    kinds: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) > 2:
            kinds[parts[2]] = kinds.get(parts[2], 0) + 1
    return kinds


def fly_once(cfg: Config, log_dir: Path | None = None, timeout_s: float = 240.0) -> Report:
    return asyncio.run(asyncio.wait_for(fly(cfg, log_dir=log_dir), timeout_s))
