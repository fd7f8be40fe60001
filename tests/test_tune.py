"""``pvtol-mav tune`` end to end with a tiny budget: Optuna trials on an embedded Dask cluster, the best flown in
the built-in SITL beside the baseline, a configuration that ``fly --config`` loads, a Pareto plot, a report of
the chapter's constraints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pvtol_mav.batch.tuning.objective import Candidate, Conditions, ConditionsError, evaluate
from pvtol_mav.batch.tuning.search import baseline_candidate
from pvtol_mav.config import load_config
from pvtol_mav.control import Gains

ROOT = Path(__file__).resolve().parents[1]


def test_the_objective_scores_the_chapter_gains_and_penalises_a_diverging_set() -> None:
    cond = Conditions(hover_s=6.0)
    good = evaluate(Candidate(Gains(a=1.2, b=0.6, c=0.3, d=0.15, a1=1.6, a2=0.64), 1.0), cond, n=16)
    assert 0.0 < good.hover_rms_lateral_m < 0.05 and good.objective < 1.0  # a few mm of noise, not metres
    wild = evaluate(Candidate(Gains(a=4.0, b=3.8, c=3.6, d=3.4, a1=5.0, a2=5.0), 0.3), cond, n=16)
    assert wild.objective > good.objective
    with pytest.raises(ConditionsError, match="latency_s"):
        Conditions(latency_s=(0.05, 0.01))


def test_the_default_baseline_is_the_chapter_71ms_example() -> None:
    """Built in code (an installed ``tune`` has no examples/ directory), equal to the example's gains and L0."""
    example = baseline_candidate(ROOT / "examples" / "chapter-71ms.toml")
    assert baseline_candidate() == example
    assert baseline_candidate().gains == Gains(a=1.2, b=0.6, c=0.3, d=0.15, a1=1.6, a2=0.64)


def test_altitude_gains_held_by_the_conditions_are_those_of_every_trial() -> None:
    """A flight whose altitude was the autopilot's own climb-rate loop (ArduCopter GUID_OPTIONS 0): a1 and a2 stay
    the baseline's in every trial and in the best, the lateral gains and L0 are searched."""
    from pvtol_mav.batch.cluster import connect
    from pvtol_mav.batch.tuning.search import candidate, search

    with pytest.raises(ConditionsError, match="altitude_gains"):
        Conditions(altitude_gains=(0.0, 0.64))
    cond = Conditions(noise_m=0.001, hover_s=2.0, step_m=0.2, altitude_gains=(1.6, 0.64))
    with connect(None, 1) as client:
        res = search(cond, baseline_candidate(), trials=4, n=8, client=client)
    assert len(res.trials) == 4 and res.baseline.number == 0
    for t in [*res.trials, res.best]:
        g = candidate(t.params).gains
        assert (g.a1, g.a2) == (1.6, 0.64), t.params
    assert len({t.params["a"] for t in res.trials}) == 4 and len({t.params["L0"] for t in res.trials}) == 4


@pytest.mark.integration
def test_tune_with_a_tiny_budget_from_another_directory(tmp_path: Path) -> None:
    """Run where a user would after ``pip install``: no repository around, so no examples/ to read."""
    cmd = [sys.executable, "-m", "pvtol_mav", "tune", "--trials", "4", "--batch", "16", "--verify", "1",
           "--workers", "2", "--out", "out"]  # fmt: skip
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-3000:]
    # piped: no progress bar, and neither Dask's nor Optuna's INFO lines, nor a traceback at shutdown
    assert "Traceback" not in p.stderr and " INFO " not in p.stderr, p.stderr[-3000:]
    tmp_path = tmp_path / "out"
    cfg = load_config(tmp_path / "tuned.toml", {})
    assert cfg.flight.control.period_s == pytest.approx(0.071) and cfg.flight.control.estimator == "backward"
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["trials"] == 4
    assert set(rep["constraints"]) == {"2.53", "2.54", "2.55", "2.56", "2.57", "phibar<1/7"}
    assert rep["baseline"]["sitl_hover_rms_lateral_m"] is not None  # the baseline flew in the SITL
    assert (tmp_path / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
