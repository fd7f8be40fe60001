"""Child processes (the built-in SITL beside the service): stop them politely, then firmly."""

from __future__ import annotations

import subprocess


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
