"""No orphans: a SITL started by ``demo`` (or by anything else) dies with its parent, even a SIGKILLed one."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from pvtol_mav.procs import start_child, stop_process

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[1]
BOUND_S = 60.0  # a bound for a hung process, not a measure: each wait ends on its condition


def _until(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + BOUND_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {BOUND_S}s: {what}")
        time.sleep(0.05)


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its reaping is left


def _stat(pid: int) -> str:
    """State and parent of ``pid``, for a failure's message."""
    try:
        state, ppid = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[:2]
    except OSError:
        return "gone"
    return f"state {state}, parent {ppid}"


def _is_sitl(pid: int) -> bool:
    try:
        return b"sitl" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkilled_demo_leaves_no_sitl() -> None:
    """PR_SET_PDEATHSIG: the kernel tells the SITL when the demo dies, however it dies."""
    demo = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--realtime", "--quiet", "--log", os.devnull],
                       cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    sitl: list[int] = []
    try:
        _until(lambda: bool(sitl.extend(p for p in _children(demo.pid) if _is_sitl(p)) or sitl), "the demo's SITL")
        demo.send_signal(signal.SIGKILL)
        demo.wait(timeout=BOUND_S)
        _until(lambda: not _alive(sitl[0]), f"SITL {sitl[0]} gone after its demo was SIGKILLed")
    finally:
        stop_process(demo)
        for pid in sitl:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sitl_started_by_anything_stops_when_its_parent_is_gone() -> None:
    """Without the parent-death signal (something else started it): the SITL sees its parent gone and stops."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(BOUND_S)
    port = rx.getsockname()[1]
    # a parent that is not this project's code and sets no parent-death signal: a plain Python that starts the
    # SITL, prints its pid and waits
    sitl = f"[sys.executable, '-m', 'sitl', '--mavlink', 'udpout://127.0.0.1:{port}', '-q', '--speedup', '1']"
    starter = f"import subprocess, sys; p = subprocess.Popen({sitl}); print(p.pid, flush=True); p.wait()"
    parent = subprocess.Popen([sys.executable, "-c", starter], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    pid = int(parent.stdout.readline())
    try:
        rx.recv(4096)  # it is running (and watching its parent): it sends
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=BOUND_S)
        _until(lambda: not _alive(pid), f"SITL {pid} gone after its parent was SIGKILLed ({_stat(pid)})")
    finally:
        stop_process(parent)
        rx.close()
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)
