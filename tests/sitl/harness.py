"""Helpers for the SITL tests: free ports, a SITL process, an in-process SITL with a captured endpoint."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import contextlib
import subprocess
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from pvtol_mav.link.px4_events import event_catalog, event_message
from pvtol_mav.procs import start_sitl, stop_process
from sitl.runner import Sitl, SitlConfig

ROOT = Path(__file__).resolve().parents[2]
# the boot fast-forwarded as the suite had it before the real timeline became the default (sitl.boot): ArduPilot's
# EKF uses GPS at 2 s, PX4's at once; a test that is about the boot passes its own --boot-s
FAST_BOOT_S = {"ardupilot": 2.0, "px4": 0.0}


def fast_boot(args: Sequence[str]) -> list[str]:
    """``args`` with ``--boot-s`` for the flavour they name, unless they say it."""
    if "--boot-s" in args:
        return list(args)
    flavour = args[list(args).index("--autopilot") + 1] if "--autopilot" in args else "px4"
    return [*args, "--boot-s", f"{FAST_BOOT_S[flavour]:g}"]


@contextlib.contextmanager
def sitl_process(
    *args: str, log_path: Path | None = None, real_boot: bool = False
) -> Iterator[subprocess.Popen[bytes]]:
    """``python -m sitl ARGS`` (boot fast-forwarded unless ARGS say or ``real_boot``) as a child process,
    terminated (SIGTERM, then SIGKILL) at the end."""
    with contextlib.ExitStack() as stack:
        out: Any = stack.enter_context(open(log_path, "wb")) if log_path else subprocess.DEVNULL
        proc = start_sitl(args if real_boot else fast_boot(args), cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            stop_process(proc)


def observer(url: str) -> Any:
    """A pymavlink connection that listens (``udpin:``) or connects (``tcp:``)."""
    return mavutil.mavlink_connection(url, source_system=250, source_component=190)


def wait_for(conn: Any, kind: str | Sequence[str], timeout_s: float, cond: Any = None) -> Any:
    """The first message of ``kind`` satisfying ``cond`` within ``timeout_s`` wall seconds, else AssertionError."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    raise AssertionError(f"no {kind} within {timeout_s}s")


class CapturedEndpoint:
    """Stands in for a MAVLink endpoint in-process: keeps what the SITL sends, decoded."""

    url = "captured"

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.sent: list[Any] = []
        self.counters: dict[str, int] = {}

    def pack(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.mav))

    def send_bytes(self, buf: bytes) -> None:
        for m in self.parser.parse_buffer(buf) or []:
            self.sent.append(m)

    def poll(self) -> Iterator[Any]:
        return iter(())

    def fileno(self) -> None:
        return None

    def close(self) -> None:
        pass

    def of(self, kind: str) -> list[Any]:
        return [m for m in self.sent if m.get_type() == kind]


class Client:
    """Builds messages as a ground station or companion computer (system 245, component 190) would send them."""

    def __init__(self, sysid: int = 245, compid: int = 190) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.decoder = mavlink2.MAVLink(None)

    def msg(self, name: str, *args: Any) -> Any:
        m = getattr(self.mav, f"{name}_encode")(*args)
        return self.decoder.decode(bytearray(m.pack(self.mav)))


def px4_events(ep: CapturedEndpoint) -> list[tuple[float, str, str, int]]:
    """The PX4 EVENTs ``ep`` got, decoded with the bundled metadata: (time [s], name, text, sequence)."""
    catalog = event_catalog("")
    out = []
    for m in ep.sent:
        em = event_message(m)
        if em is not None:
            ev = catalog.decode(em.event_id, em.log_levels, em.arguments)
            out.append((em.time_boot_ms / 1e3, ev.name, ev.text, em.sequence))
    return out


def in_process(**cfg: Any) -> tuple[Sitl, CapturedEndpoint]:
    cfg.setdefault("boot_s", FAST_BOOT_S[cfg.get("autopilot", "px4")])
    sitl = Sitl(SitlConfig(**cfg))
    ep = CapturedEndpoint()
    sitl.endpoints.append(ep)  # type: ignore[arg-type]
    return sitl, ep


def run_for(sitl: Sitl, seconds: float, each_step: Any = None) -> None:
    for _ in range(round(seconds / sitl.dt_s)):
        if each_step is not None:
            each_step(sitl)
        sitl.step()
