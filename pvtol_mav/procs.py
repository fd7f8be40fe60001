"""Child processes (the built-in SITL beside the service, a broker in the tests): tied to their parent, so that
none outlives it even when the parent is SIGKILLed, and stopped politely, then firmly."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

_PR_SET_PDEATHSIG = 1


def _libc_prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None
    prctl: Callable[..., int] = libc.prctl
    return prctl


_PRCTL = _libc_prctl()  # resolved here, not in the forked child


def _die_with(parent_pid: int, sig: int) -> Callable[[], None]:
    def preexec() -> None:
        # runs in the child between fork and exec: nothing but the prctl call and a check
        if _PRCTL is not None:
            _PRCTL(_PR_SET_PDEATHSIG, sig, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before the prctl took effect
            os._exit(1)

    return preexec


def start_child(cmd: Sequence[str], sig: int = signal.SIGTERM, **popen_kwargs: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen(cmd, **popen_kwargs)`` with the child tied to this process: on Linux the kernel sends it
    ``sig`` when the parent dies, however it dies (``PR_SET_PDEATHSIG``). The signal follows the *thread* that
    started the child, so start children from a thread that lives as long as they should (the main thread here).
    Elsewhere the built-in SITL still exits when its parent is gone (it watches ``os.getppid()``)."""
    return subprocess.Popen(list(cmd), preexec_fn=_die_with(os.getpid(), sig), **popen_kwargs)


def start_sitl(args: Sequence[str], **popen_kwargs: Any) -> subprocess.Popen[Any]:
    """``python -m sitl ARGS`` as a child tied to this process (see ``start_child``)."""
    # -P: not the working directory first on its path (a types.py or sitl/ there would shadow the real ones)
    return start_child([sys.executable, "-P", "-m", "sitl", *args], **popen_kwargs)


def run_child(cmd: Sequence[str], timeout_s: float, **popen_kwargs: Any) -> subprocess.CompletedProcess[Any]:
    """``subprocess.run(cmd, timeout=timeout_s, capture_output=True)`` with the child tied to this process (see
    ``start_child``): stopped on the timeout or on any error, and by the kernel if this process dies."""
    proc = start_child(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **popen_kwargs)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        stop_process(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def stop_process(proc: subprocess.Popen[bytes] | subprocess.Popen[str], timeout_s: float = 5.0) -> int | None:
    """SIGTERM, wait up to ``timeout_s``, then SIGKILL; the exit code (None if it had to be killed)."""
    if proc.poll() is not None:
        return proc.returncode
    proc.terminate()
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A local port free now (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sitl_link(autopilot: str) -> tuple[str, str]:
    """URLs for a built-in SITL of ``autopilot`` on a free local port: (its ``--connect``, the service's
    ``connect``). The ArduPilot flavour serves TCP, as ArduCopter's SITL does; the PX4 flavour sends UDP to the
    service, as PX4's SITL does to 14540."""
    if autopilot == "ardupilot":
        port = free_port(socket.SOCK_STREAM)
        return f"tcpin://127.0.0.1:{port}", f"tcp://127.0.0.1:{port}"
    port = free_port(socket.SOCK_DGRAM)
    return f"udpout://127.0.0.1:{port}", f"udpin://127.0.0.1:{port}"
