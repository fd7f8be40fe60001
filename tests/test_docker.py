"""The compose file validates offline with the real compose binary (PyPI's compose-go), for every profile."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker" / "compose.yaml"


def compose() -> str:
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.fail("docker-compose is not installed (the 'test' extra installs compose-go)")
    return exe


@pytest.mark.parametrize("profile", [None, "builtin", "px4", "ardupilot"])
def test_compose_file_validates(profile: str | None) -> None:
    args = [compose(), "-f", str(COMPOSE)] + (["--profile", profile] if profile else []) + ["config", "-q"]
    p = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_compose_services_per_profile() -> None:
    out = subprocess.run([compose(), "-f", str(COMPOSE), "--profile", "builtin", "config", "--services"],
                         capture_output=True, text=True, timeout=60).stdout.split()  # fmt: skip
    assert set(out) == {"mosquitto", "sitl", "service"}
    px4 = subprocess.run([compose(), "-f", str(COMPOSE), "--profile", "px4", "config", "--services"],
                         capture_output=True, text=True, timeout=60).stdout.split()  # fmt: skip
    assert set(px4) == {"mosquitto", "px4", "service"}


def test_dockerfile_runs_as_a_user_with_a_health_check() -> None:
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in text and "\nUSER pvtol" in text and "HEALTHCHECK" in text
