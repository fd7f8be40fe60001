"""The deployment files: the systemd unit verified by systemd itself, the notify protocol spoken for real."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pvtol_mav.procs import free_port, start_child
from tests.offboard.harness import ROOT

UNIT = ROOT / "deploy" / "pvtol-mav.service"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_unit_verifies(tmp_path: Path) -> None:
    exe = shutil.which("pvtol-mav") or str(Path(sys.executable).with_name("pvtol-mav"))
    assert Path(exe).exists(), "pvtol-mav is not installed beside this Python"
    text = UNIT.read_text()
    assert "Type=notify" in text and "WatchdogSec=" in text and "Restart=on-failure" in text
    assert "EnvironmentFile=" in text and "User=pvtol" in text and "StandardOutput=journal" in text
    unit = tmp_path / "pvtol-mav.service"
    unit.write_text(text.replace("/usr/local/bin/pvtol-mav", exe))  # where this machine has it
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    problems = [ln for ln in (out.stdout + out.stderr).splitlines() if "pvtol-mav.service" in ln]
    assert out.returncode == 0 and not problems, out.stdout + out.stderr


def test_serve_tells_systemd_ready_status_and_watchdog(tmp_path: Path) -> None:
    """With NOTIFY_SOCKET and WATCHDOG_USEC set (as systemd sets them), READY=1, STATUS= and WATCHDOG=1 arrive on
    the socket — the pings from the event loop, with no autopilot there at all."""
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(1.0)
    env = dict(os.environ, NOTIFY_SOCKET=str(path), WATCHDOG_USEC="1500000")
    cmd = [sys.executable, "-m", "pvtol_mav", "serve", "--connect", f"udpin://127.0.0.1:{free_port()}", "--quiet"]
    proc = start_child(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    got: list[str] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum("WATCHDOG=1" in g for g in got) < 3:
            try:
                got.append(sock.recv(4096).decode())
            except TimeoutError:
                assert proc.poll() is None, "serve exited"
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
        while True:
            try:
                got.append(sock.recv(4096).decode())
            except (TimeoutError, OSError):
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    assert any("READY=1" in g for g in got), got
    assert any(g.startswith("STATUS=service link_lost") for g in got), got
    assert sum("WATCHDOG=1" in g for g in got) >= 3
    assert any("STOPPING=1" in g for g in got) and proc.returncode == 0
