"""``pvtol-mav tune --from-log``: the plant identified from a flight's tlog, on flights of the built-in SITL whose
inner loop (PX4's on its SIH quad, attitude gain 6.5 1/s, the attitude lag 0), link latency and hover thrust are
known; then the tuning for it, end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvtol_mav.batch.tuning.identify import (
    FlightData,
    fit_roll,
    flying_span,
    from_flight,
    identify,
    identify_flight,
    sitl_replay,
)
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for

LATENCY_MS = 25.0
ATT_P = 6.5  # the SITL's PX4 MC_ROLL_P


def test_the_fit_recovers_a_first_order_plus_dead_time() -> None:
    rng = np.random.default_rng(1)
    sp_t = np.arange(0.0, 20.0, 0.05)
    sp = np.cumsum(rng.normal(0.0, 0.01, len(sp_t))) * 0.5
    dt, theta, tau = 0.001, 0.083, 0.061
    grid = np.arange(0.0, 20.0, dt)
    u = sp[np.clip(np.searchsorted(sp_t, grid - theta, side="right") - 1, 0, None)]
    y = np.zeros_like(u)
    for i in range(1, len(u)):
        y[i] = y[i - 1] + dt / tau * (u[i - 1] - y[i - 1])
    t = np.arange(0.5, 19.9, 0.05)
    fit = fit_roll(sp_t, sp, t, np.interp(t, grid, y) + 0.01)
    assert fit.delay_s == pytest.approx(theta, abs=0.004) and fit.tau_s == pytest.approx(tau, rel=0.08)
    assert fit.offset_rad == pytest.approx(0.01, abs=1e-3) and fit.r2 > 0.99


def _landing_late_flight(theta: float, tau: float, hover: float) -> FlightData:
    """A 0.2 m hover whose roll answers the setpoints (first order plus dead time) while off the ground, landed at
    28 s and then still on the ground, its roll frozen, for 2.5 s while the autopilot still says "in air" (as
    ArduCopter's landed detection does) and the setpoints go on; all sampled every 70 ms."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 31.0, 0.07)
    sp = np.cumsum(rng.normal(0.0, 0.002, len(t)))
    height = np.interp(t, [0.0, 2.0, 5.0, 25.0, 28.0, 31.0], [0.0, 0.0, 0.2, 0.2, 0.0, 0.0])
    dt = 0.001
    grid = np.arange(0.0, 31.0, dt)
    u = sp[np.clip(np.searchsorted(t, grid - theta, side="right") - 1, 0, None)]
    y = np.zeros_like(u)
    for i in range(1, len(u)):
        flying = grid[i] < 28.0
        y[i] = y[i - 1] + (dt / tau * (u[i - 1] - y[i - 1]) if flying else 0.0)
    ned = np.zeros((len(t), 3))
    ned[:, 2] = -height
    thrust = np.where(height > 0.01, hover + rng.normal(0.0, 0.003, len(t)), 0.1)
    return FlightData(t, sp, thrust, t, np.interp(t, grid, y), t, ned, np.zeros((len(t), 3)), (2.5, 30.5))


def test_the_roll_after_touchdown_is_not_fitted_while_the_autopilot_still_says_in_air() -> None:
    theta, tau, hover = 0.040, 0.140, 0.367  # a real ArduCopter's at the chapter's 71 ms (docs/guide/tuning.md)
    f = _landing_late_flight(theta, tau, hover)
    t0, t1 = flying_span(f)
    # 25 % of the 0.2 m hover: 5 cm, on the take-off ramp at 2.75 s and the landing ramp at 27.25 s
    assert t0 == pytest.approx(2.75, abs=0.1) and t1 == pytest.approx(27.25, abs=0.1)
    ident = identify_flight(f, "synthetic", sitl=False)
    assert ident.roll.delay_s == pytest.approx(theta, abs=0.005) and ident.roll.tau_s == pytest.approx(tau, rel=0.1)
    assert ident.roll.r2 > 0.98 and ident.hover_thrust == pytest.approx(hover, abs=0.005)
    assert ident.airborne_s == pytest.approx(t1 - t0)


def test_the_sitl_hover_thrust_option_scales_the_mass() -> None:
    from sitl.config import make_plant, with_hover

    for plant in (make_plant("quad", quad="px4"), make_plant("quad", thrust_linear=True, quad="ardupilot"),
                  make_plant("pvtol")):  # fmt: skip
        assert with_hover(plant, 0.42).hover_collective() == pytest.approx(0.42, abs=1e-9)


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[float, Path]:
    """Two built-in-SITL flights (PX4, lockstep, mocap): no added latency and LATENCY_MS each way; hover, a 0.5 m
    step, land. Their flight.tlog."""
    out = {}
    for lat in (0.0, LATENCY_MS):
        log = tmp_path_factory.mktemp(f"lat{lat:g}")
        with sitl_for("px4", *MOCAP, "--lockstep", "--speedup", "0", "--latency-ms", f"{lat:g}",
                      "--px4-attitude-lag", "0") as url:  # fmt: skip
            report = fly_once(config(url, "px4", mission={"hover_s": 8.0, "step_m": 0.5, "trajectory_s": 5.0}),
                              log_dir=log)  # fmt: skip
        assert report.landed and report.disarmed, report.reason
        out[lat] = log / "flight.tlog"
    return out


@pytest.mark.integration
def test_the_delay_roll_response_and_hover_thrust_are_those_the_sitl_flew(flights: dict[float, Path]) -> None:
    from sitl.config import make_plant

    hover = make_plant("quad", quad="px4").hover_collective()
    for lat, tlog in flights.items():
        ident = identify(tlog)
        r, m = ident.roll, ident.sitl
        assert m is not None and r.r2 > 0.9 and m.r2 > 0.9
        # the truth: the SITL's configured inner loop on the same setpoints, fitted the same way
        grid, roll = sitl_replay(ATT_P, r.sp_t, r.sp)
        own = fit_roll(r.sp_t, r.sp, r.t, np.interp(r.t, grid, roll))
        assert r.tau_s == pytest.approx(own.tau_s, rel=0.2), (lat, r.tau_s, own.tau_s)
        # the delay: the inner loop's own dead time plus the link's round trip, within 15 ms
        assert r.delay_s == pytest.approx(own.delay_s + 2 * lat / 1e3, abs=0.015), (lat, r.delay_s, own.delay_s)
        # the SITL's inner loop that replays the flight: the gain within 15 %, the one-way latency within 10 ms
        assert m.att_p == pytest.approx(ATT_P, rel=0.15), (lat, m.att_p)
        assert m.latency_s == pytest.approx(lat / 1e3, abs=0.010), (lat, m.latency_s)
        assert ident.hover_thrust == pytest.approx(hover, abs=0.02)
        assert 0.0 < ident.noise_pos_m < 0.005 and math.isfinite(ident.noise_vel_m_s)
        assert ident.period_s == pytest.approx(0.02, abs=0.002)  # the configuration's control period
    cond = from_flight(identify(flights[LATENCY_MS]))
    lo, hi = cond.latency_s
    assert lo < LATENCY_MS / 1e3 + 0.01 and hi > LATENCY_MS / 1e3 - 0.01 and cond.hover_thrust == pytest.approx(
        hover, abs=0.02)  # fmt: skip


@pytest.mark.integration
def test_tune_from_log_writes_a_loadable_configuration(flights: dict[float, Path], tmp_path: Path) -> None:
    from pvtol_mav.config import load_config

    out = tmp_path / "tuned.toml"
    p = subprocess.run([sys.executable, "-m", "pvtol_mav", "tune", "--from-log", str(flights[LATENCY_MS]), "--trials",
                        "2", "--batch", "8", "--verify", "0", "--workers", "1", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    assert "roll time constant tau" in p.stdout and "hover thrust" in p.stdout
    assert "certified" in p.stdout
    cfg = load_config(out, {})
    assert cfg.flight.control.period_s == pytest.approx(0.02)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["identified"]["sitl"]["inner_att_p"] == pytest.approx(ATT_P, rel=0.15)
    assert rep["conditions"]["hover_thrust"] == pytest.approx(rep["identified"]["hover_thrust"], abs=1e-3)
    assert (tmp_path / "identify.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
