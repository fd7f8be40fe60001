"""``pvtol-mav install-service``: the unit with this installation's executable, its settings and a default
flight.toml that loads as the defaults; an existing flight.toml is not overwritten without --force."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pvtol_mav.cli import main
from pvtol_mav.cli.install_cmd import env_text, executable, unit_text
from pvtol_mav.config import load_config

ROOT = Path(__file__).resolve().parents[1]
UNIT = Path("etc/systemd/system/pvtol-mav.service")
ENV = Path("etc/default/pvtol-mav")
CONFIG = Path("etc/pvtol-mav/flight.toml")


def test_writes_the_three_files_with_the_real_executable(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["install-service", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    exe = Path(sys.executable).with_name("pvtol-mav")
    assert exe.exists(), "the test extra installs the pvtol-mav script beside this Python"
    assert executable() == str(exe)
    unit = (tmp_path / UNIT).read_text()
    assert f"ExecStart={exe} serve --connect ${{PVTOL_CONNECT}}" in unit
    assert "EnvironmentFile=/etc/default/pvtol-mav" in unit  # the final paths, not the staging root's
    assert "PVTOL_CONFIG=/etc/pvtol-mav/flight.toml" in (tmp_path / ENV).read_text()
    assert load_config(tmp_path / CONFIG) == load_config(None)
    assert "systemctl daemon-reload" in out and "systemctl enable --now pvtol-mav" in out


def test_refuses_to_overwrite_a_flight_toml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / CONFIG).parent.mkdir(parents=True)
    (tmp_path / CONFIG).write_text("[mission]\ntakeoff_alt_m = 2.5\n")
    assert main(["install-service", "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "flight.toml" in err and "--force" in err, err
    assert (tmp_path / CONFIG).read_text() == "[mission]\ntakeoff_alt_m = 2.5\n"
    assert not (tmp_path / UNIT).exists()  # nothing written
    assert main(["install-service", "--root", str(tmp_path), "--force"]) == 0
    assert load_config(tmp_path / CONFIG) == load_config(None)


def test_dry_run_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["install-service", "--root", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "[Service]" in out and "[takeoff]" in out and "PVTOL_CONNECT=" in out
    assert not any(tmp_path.iterdir())


def test_home_installations_keep_protect_home_read_only() -> None:
    assert "ProtectHome=read-only" in unit_text("/home/pi/venv/bin/pvtol-mav")
    assert "ProtectHome=true" in unit_text("/usr/local/bin/pvtol-mav")


def test_deploy_files_are_the_generated_ones() -> None:
    assert (ROOT / "deploy" / "pvtol-mav.service").read_text() == unit_text("/usr/local/bin/pvtol-mav")
    assert (ROOT / "deploy" / "pvtol-mav.env").read_text() == env_text()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_the_written_unit_verifies(tmp_path: Path) -> None:
    assert main(["install-service", "--root", str(tmp_path)]) == 0
    unit = tmp_path / UNIT
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    problems = [ln for ln in (out.stdout + out.stderr).splitlines() if "pvtol-mav.service" in ln]
    assert out.returncode == 0 and not problems, out.stdout + out.stderr
