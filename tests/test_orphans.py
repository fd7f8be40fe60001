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
    """The processes whose parent is ``pid``, from every process's stat (``/proc/PID/task/TID/children`` needs a
    kernel built with CONFIG_PROC_CHILDREN, which not every machine has)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid:
            found.append(int(stat.parent.name))
    return found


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
def test_sigkilled_demo_leaves_no_sitl(tmp_path: Path) -> None:
    """PR_SET_PDEATHSIG: the kernel tells the SITL when the demo dies, however it dies."""
    err = (tmp_path / "demo.err").open("w")
    demo = start_child([sys.executable, "-m", "pvtol_mav", "demo", "--realtime", "--quiet", "--log", str(tmp_path)],
                       cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)  # fmt: skip
    sitl: list[int] = []
    try:

        def seen() -> bool:
            if demo.poll() is not None:
                raise AssertionError(f"the demo exited ({demo.returncode}) before its SITL was seen: "
                                     + (tmp_path / "demo.err").read_text()[-2000:])  # fmt: skip
            sitl.extend(p for p in _children(demo.pid) if _is_sitl(p))
            return bool(sitl)

        _until(seen, "the demo's SITL")
        demo.send_signal(signal.SIGKILL)
        demo.wait(timeout=BOUND_S)
        _until(lambda: not _alive(sitl[0]), f"SITL {sitl[0]} gone after its demo was SIGKILLed")
    finally:
        stop_process(demo)
        err.close()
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
    sitl = f"[sys.executable, '-m', 'sitl', '--connect', 'udpout://127.0.0.1:{port}', '-q', '--speedup', '1']"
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
