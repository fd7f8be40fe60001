"""``pvtol-mav tune --from-log``: the plant identified from a flight's tlog, on flights of the built-in SITL whose
inner loop (PX4's on its SIH quad, attitude gain 6.5 1/s, the attitude lag 0), link latency and hover thrust are
known; then the tuning for it, end to end."""

from __future__ import annotations

import json
import math
import struct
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


def _fopdt(sp_t: np.ndarray, sp: np.ndarray, theta: float, tau: float, t_end: float,
           frozen_from: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """A first order plus dead time's answer to the held setpoints, on a 1 ms grid to ``t_end``: (grid, roll); from
    ``frozen_from`` on the roll holds still (a vehicle on the ground)."""
    dt = 0.001
    grid = np.arange(0.0, t_end, dt)
    u = sp[np.clip(np.searchsorted(sp_t, grid - theta, side="right") - 1, 0, None)]
    y = np.zeros_like(u)
    for i in range(1, len(u)):
        y[i] = y[i - 1] + (dt / tau * (u[i - 1] - y[i - 1]) if grid[i] < frozen_from else 0.0)
    return grid, y


def test_the_fit_recovers_a_first_order_plus_dead_time() -> None:
    rng = np.random.default_rng(1)
    sp_t = np.arange(0.0, 20.0, 0.05)
    sp = np.cumsum(rng.normal(0.0, 0.01, len(sp_t))) * 0.5
    theta, tau = 0.083, 0.061
    grid, y = _fopdt(sp_t, sp, theta, tau, 20.0)
    t = np.arange(0.5, 19.9, 0.05)
    fit = fit_roll(sp_t, sp, t, np.interp(t, grid, y) + 0.01)
    assert fit.delay_s == pytest.approx(theta, abs=0.004) and fit.tau_s == pytest.approx(tau, rel=0.08)
    assert fit.offset_rad == pytest.approx(0.01, abs=1e-3) and fit.r2 > 0.99


def test_a_roll_the_setpoints_did_not_ask_for_is_left_out_of_the_fit() -> None:
    """A take-off's leap off the ground (ArduCopter GUID_OPTIONS 0: the roll dipped 0.47 degrees while the setpoint
    went 0.2) on top of the loop's answer to the setpoints: the refit without the residuals beyond 4 MAD finds the
    loop; the plain fit is pulled off by it."""
    rng = np.random.default_rng(3)
    sp_t = np.arange(0.0, 25.0, 0.07)
    sp = np.cumsum(rng.normal(0.0, 0.0005, len(sp_t)))
    theta, tau = 0.040, 0.140
    grid, y = _fopdt(sp_t, sp, theta, tau, 25.0)
    t = np.arange(1.0, 24.9, 0.07)
    s = (t - 1.0) / 0.5
    leap = -0.008 * s * np.exp(1.0 - s)  # -0.46 degrees 0.5 s into the fit, gone within ~3 s
    roll = np.interp(t, grid, y) + leap + rng.normal(0.0, 1e-4, len(t))
    fit = fit_roll(sp_t, sp, t, roll)
    assert fit.delay_s == pytest.approx(theta, abs=0.005) and fit.tau_s == pytest.approx(tau, rel=0.05)
    assert fit.r2 > 0.99 and 0.8 * len(t) < fit.fitted.sum() < len(t)
    assert not fit.fitted[(t > 1.3) & (t < 1.8)].any()  # the leap's deepest part is out
    plain = fit_roll(sp_t, sp, t, roll, outlier_mad=None)
    assert plain.fitted.all() and abs(plain.delay_s - theta) > 0.01 and plain.r2 < 0.9


def _landing_late_flight(theta: float, tau: float, hover: float) -> FlightData:
    """A 0.2 m hover whose roll answers the setpoints (first order plus dead time) while off the ground, landed at
    28 s and then still on the ground, its roll frozen, for 2.5 s while the autopilot still says "in air" (as
    ArduCopter's landed detection does) and the setpoints go on; all sampled every 70 ms."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 31.0, 0.07)
    sp = np.cumsum(rng.normal(0.0, 0.002, len(t)))
    height = np.interp(t, [0.0, 2.0, 5.0, 25.0, 28.0, 31.0], [0.0, 0.0, 0.2, 0.2, 0.0, 0.0])
    grid, y = _fopdt(t, sp, theta, tau, 31.0, frozen_from=28.0)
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


def _write_tlog(path: Path, f: FlightData, params: dict[str, float], autopilot: int = 3) -> Path:
    """``f`` as a tlog: the vehicle's HEARTBEAT (armed from 2 s), EXTENDED_SYS_STATE, LOCAL_POSITION_NED and
    ATTITUDE, its ``params`` once after the first HEARTBEAT, the service's SET_ATTITUDE_TARGET (system 255)."""
    from pymavlink.dialects.v20 import common as mav

    from sitl.geometry import quat_from_euler

    veh, gcs = mav.MAVLink(None, srcSystem=1, srcComponent=1), mav.MAVLink(None, srcSystem=255, srcComponent=190)
    out = bytearray()

    def put(msg: mav.MAVLink_message, link: mav.MAVLink, t: float) -> None:
        out.extend(struct.pack(">Q", int(t * 1e6)) + msg.pack(link))

    for i, t in enumerate(f.pos_t):
        ms = round(float(t) * 1e3)
        air = f.airborne[0] <= t <= f.airborne[1]
        put(veh.heartbeat_encode(2, autopilot, 128 if 2.0 <= t <= f.airborne[1] + 0.2 else 0, 4, 4), veh, t)
        if i == 0:
            for k, (name, value) in enumerate(params.items()):
                put(veh.param_value_encode(name.encode(), value, 9, len(params), k), veh, t)
        put(veh.extended_sys_state_encode(0, 2 if air else 1), veh, t)
        put(veh.local_position_ned_encode(ms, *f.ned[i], *f.vel[i]), veh, t)
        put(veh.attitude_encode(ms, f.roll[i], 0.0, 0.0, 0.0, 0.0, 0.0), veh, t)
        put(gcs.set_attitude_target_encode(ms, 1, 1, 0, quat_from_euler(float(f.sp_roll[i]), 0.0, 0.0), 0.0, 0.0,
                                           0.0, float(f.sp_thrust[i])), gcs, t)  # fmt: skip
    path.write_bytes(bytes(out))
    return path


def test_arducopter_s_climb_rate_thrust_is_not_taken_for_its_hover_thrust(tmp_path: Path) -> None:
    """GUID_OPTIONS 0 (ArduCopter's default): the thrust sent is a climb rate, 0.5 holding the height, so the hover
    thrust is its MOT_THST_HOVER; with bit 3 set (8) the thrust sent is one, and the hover its median."""
    f = _landing_late_flight(0.040, 0.140, 0.367)
    f.pos_t, f.sp_t, f.att_t = f.pos_t + 1.0, f.sp_t + 1.0, f.att_t + 1.0  # time_boot_ms 0 reads as no stamp
    f.airborne = (f.airborne[0] + 1.0, f.airborne[1] + 1.0)
    thrust = f.sp_thrust.copy()
    ident8 = identify(_write_tlog(tmp_path / "guid8.tlog", f, {"GUID_OPTIONS": 8.0, "MOT_THST_HOVER": 0.39}),
                      sitl=False)  # fmt: skip
    assert ident8.hover_thrust == pytest.approx(0.367, abs=0.005) and not ident8.hover_from
    # the whole path from the file: the fit stops at the touchdown, not at the late "landed"
    assert ident8.roll.delay_s == pytest.approx(0.040, abs=0.005) and ident8.roll.tau_s == pytest.approx(0.14, rel=0.1)
    f.sp_thrust = np.where(thrust > 0.2, 0.5, 0.0)  # holding the height in the climb-rate meaning
    tlog0 = _write_tlog(tmp_path / "guid0.tlog", f, {"GUID_OPTIONS": 0.0, "MOT_THST_HOVER": 0.39})
    ident0 = identify(tlog0, sitl=False)
    assert ident0.hover_thrust == pytest.approx(0.39, abs=1e-6) and "MOT_THST_HOVER" in ident0.hover_from
    assert from_flight(ident0).hover_thrust == pytest.approx(0.39)
    unknown = identify(_write_tlog(tmp_path / "none.tlog", f, {"GUID_OPTIONS": 0.0}), sitl=False)
    assert math.isnan(unknown.hover_thrust) and "not identified" in unknown.hover_from
    assert from_flight(unknown).hover_thrust is None and unknown.summary()["hover_thrust"] is None
    # PX4 (MAV_AUTOPILOT_PX4) has no GUID_OPTIONS: its thrust is always one
    px4 = identify(_write_tlog(tmp_path / "px4.tlog", f, {"GUID_OPTIONS": 0.0}, autopilot=12), sitl=False)
    assert px4.hover_thrust == pytest.approx(0.5) and not px4.hover_from
    # and the altitude was the autopilot's loop: the tuning keeps the baseline's altitude gains for it
    assert ident0.climb_rate and unknown.climb_rate and not ident8.climb_rate and not px4.climb_rate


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
            report = fly_once(config(url, "px4", link={"vehicle_clock": True},
                                     mission={"hover_s": 8.0, "step_m": 0.5, "trajectory_s": 5.0}),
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
