"""A small fault campaign in CI: 20 lockstep SITL flights on an embedded Dask cluster, random faults from a seed.
Every flight ends landed and disarmed, none leaves the geofence by more than 1 m, nothing crashes. (Flights not
flown are counted, not asserted away: at 30 % loss the set-up can end late enough for a fault drawn at 20-30 s to
catch the vehicle on the ground — see docs/guide/campaign.md for the campaign numbers.)"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from pvtol_mav.batch.campaign import draw_faults
from pvtol_mav.procs import run_child

ROOT = Path(__file__).resolve().parents[1]


def test_faults_are_drawn_from_the_seed_within_their_ranges() -> None:
    assert draw_faults(5) == draw_faults(5) and draw_faults(5) != draw_faults(6)
    for seed in range(200):
        f = draw_faults(seed)
        assert 0 <= f.loss <= 0.3 and 0 <= f.latency_s <= 0.1 and 0 <= f.gust_m_s <= 3.0
        assert f.outage is None or (20.0 <= f.outage[0] <= 30.0 and 0 <= f.outage[1] <= 3.0)  # in flight


@pytest.mark.integration
@pytest.mark.slow
def test_campaign_of_10_flights(tmp_path: Path) -> None:
    """Ten flights of the fault campaign (the measured ones: 2 x 40 flights, docs/guide/campaign.md)."""
    cmd = [sys.executable, "-m", "pvtol_mav", "campaign", "-n", "10", "--seed", "11"]
    p = run_child([*cmd, "--out", str(tmp_path)], 480.0, cwd=ROOT, text=True)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["flights"] == 10
    assert summary["errors"] == 0, p.stdout[-3000:]
    assert summary["not_landed_and_disarmed"] == 0, p.stdout[-3000:]
    assert summary["geofence_breaches_over_1m"] == 0
    assert p.returncode == 0
    assert (tmp_path / "campaign.md").read_text().count("\n") == 12  # header, rule, 10 rows
