"""The command line as a new user runs it: simulate (text, JSON, figure), gains check/design, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pvtol_mav.cli import main
from pvtol_mav.procs import run_child


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return run_child([sys.executable, "-m", "pvtol_mav", *args], 120.0, text=True)


def test_simulate_default_converges_and_prints_a_summary() -> None:
    p = run_cli("simulate")
    assert p.returncode == 0, p.stderr
    assert "final error x" in p.stdout and "max |u2|" in p.stdout and "settling time" in p.stdout


def test_simulate_json_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fig = tmp_path / "fig.png"
    rc = main(["simulate", "--period-ms", "71", "--estimator", "backward", "--noise", "0.002", "--duration", "150",
               "--json", "--plot", str(fig)])  # fmt: skip
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["period"] == pytest.approx(0.2223, abs=1e-4)
    assert doc["certified"] is True and doc["violations"] == []
    assert abs(doc["final_error_x"]) < 0.05 and abs(doc["final_error_y"]) < 0.02
    assert doc["max_abs_u2"] <= doc["gains"]["a"]
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"


def test_simulate_tuned_gains_say_so(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["simulate", "--a", "2", "--b", "1", "--c", "0.5", "--d", "0.25", "--duration", "30"])
    out = capsys.readouterr().out
    assert rc == 0 and "gains (tuned)" in out and "outside the chapter's proof" in out


def test_gains_design_and_check(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["gains", "design", "--c", "0.1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["certified"] and doc["gains"]["a"] == pytest.approx(0.403)
    assert main(["gains", "check", "--a", "1", "--b", "1", "--c", "1", "--d", "1"]) == 1
    out = capsys.readouterr().out
    for eq in ("2.53", "2.54", "2.55", "2.56", "2.57", "phibar<1/7"):
        assert eq in out
    assert out.count("FAIL") == 6


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["gains", "design", "--c", "0.2"], "violate phibar<1/7"),
        (
            ["gains", "check", "--a", "1", "--b", "1", "--c", "1", "--d", "0"],
            "Gains.d must be a finite number > 0",
        ),
        (["simulate", "--a", "1"], "give all of --a, --b, --d"),
        (["simulate", "--estimator", "magic"], "invalid choice"),
        (["simulate", "--duration", "-1"], "duration must be"),
        (["simulate", "--bogus"], "unrecognized arguments"),
    ],
)
def test_errors_are_one_line_and_exit_2(args: list[str], message: str) -> None:
    p = run_cli(*args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pvtol-mav") and message in lines[0]


@pytest.mark.parametrize("command", ["demo", "fly", "serve"])
def test_a_log_directory_that_cannot_be_one_is_refused_before_anything_starts(command: str, tmp_path: Path) -> None:
    """``--log /dev/null`` (or under a file): one line, exit 2, and no SITL or link opened first."""
    afile = tmp_path / "afile"
    afile.write_text("")
    for log, message in (("/dev/null", "--log /dev/null: not a directory"), (str(afile / "x"), "cannot be created")):
        p = run_cli(command, "--log", log)
        assert p.returncode == 2, p.stderr
        last = p.stderr.strip().splitlines()[-1]
        assert last.startswith(f"pvtol-mav: error: --log {log}") and message in last, p.stderr
        assert "built-in SITL" not in p.stdout and "pvtol-mav fly:" not in p.stdout, p.stdout
