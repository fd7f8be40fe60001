"""The service with the core dependencies only (pymavlink, pyserial, numpy, aiomqtt, tqdm), as a companion computer
installs it (``pip install .``): every optional package is made unimportable in the service and in the SITL it
starts, and the demo flies all the same; what needs an extra says which."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from pvtol_mav.procs import run_child

ROOT = Path(__file__).resolve().parents[1]
OPTIONAL = ("matplotlib", "dask", "distributed", "optuna", "amqtt", "mavsdk", "jsbsim", "pyulog", "scipy")

BLOCKER = f"""
import sys
class _NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {OPTIONAL!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked: the core install)", name=name)
        return None
sys.meta_path.insert(0, _NotInstalled())
"""


def _core(tmp_path: Path, *args: str) -> tuple[int, str, str]:
    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(BLOCKER)  # imported at start by every Python the test starts
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    p = run_child([sys.executable, "-m", "pvtol_mav", *args], 300.0, cwd=tmp_path, env=env, text=True)
    return p.returncode, p.stdout, p.stderr


@pytest.mark.integration
def test_the_demo_flies_with_the_core_dependencies_only(tmp_path: Path) -> None:
    rc, out, err = _core(tmp_path, "demo", "--quiet", "--log", str(tmp_path / "log"))
    assert rc == 0, out + err
    assert "result                OK" in out
    assert "no figure: a figure of the flight needs matplotlib, not installed: pip install 'pvtol-mav[plot]'" in out
    assert (tmp_path / "log" / "flight.csv").stat().st_size > 0 and (tmp_path / "log" / "flight.tlog").exists()
    assert "Traceback" not in err


BATCH, PLOT = "pip install 'pvtol-mav[batch]'", "pip install 'pvtol-mav[plot]'"


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("campaign", "--flights", "1"), f"pvtol-mav campaign needs distributed, not installed: {BATCH}"),
        (("tune", "--trials", "1"), f"pvtol-mav tune needs distributed, not installed: {BATCH}"),
        (("simulate", "--plot", "x.png"), f"simulate --plot needs matplotlib, not installed: {PLOT}"),
        (("plot", "nothing.csv"), f"needs matplotlib, not installed: {PLOT}"),
    ],
    ids=["campaign", "tune", "simulate-plot", "plot"],
)
def test_what_needs_an_extra_says_which(tmp_path: Path, args: tuple[str, ...], says: str) -> None:
    rc, out, err = _core(tmp_path, *args)
    assert rc == 2, out + err
    assert says in err and "Traceback" not in err
