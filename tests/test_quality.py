"""The code base stays ruff clean and mypy clean (strict) on the pure layers; the benchmarks still run."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pvtol_mav.procs import run_child

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None and not (Path(sys.prefix) / "bin" / "ruff").exists(),
                    reason="ruff is installed by the 'test' extra")  # fmt: skip
def test_ruff_clean() -> None:
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr


def test_mypy_clean_on_the_pure_layers() -> None:
    pytest.importorskip("mypy")
    p = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr


def test_benchmarks_run_quick() -> None:
    p = run_child([sys.executable, "-m", "benchmarks", "--quick"], 300.0, cwd=ROOT, text=True)
    assert p.returncode == 0, p.stderr
    assert "ratio (goal < 0.5)" in p.stdout and "speed-up per trajectory" in p.stdout
    assert "real-time factor, headless" in p.stdout
    assert "service CPU, hover (one core)" in p.stdout and "setpoint jitter p99 [ms]" in p.stdout
