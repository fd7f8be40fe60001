"""PX4 SIH's estimate with stock parameters against SIH's truth, from the ulogs of the service's flights
(docs/fidelity.md, "PX4 SIH's estimate with stock parameters"; needs ``pip install pyulog``).

    python -m benchmarks.px4_estimate fly DIR [--boots 3] [--config examples/chapter-71ms.toml]  # keep the ulogs
    python -m benchmarks.px4_estimate analyse DIR/*.ulg

``fly``: cold boots of stock PX4 SIH (``real_sitl.px4_sih``, no parameter set; the PX4 lock held per boot), the
service's mission (the default one, or ``--config``'s), each boot's ulog copied out of its rootfs to DIR.

``analyse``, per ulog and pooled, airborne (from 1 s after SIH's truth first rises above ``--airborne-m`` to 0.5 s
before it is last above it; a ground contact inside that, the truth below 2 cm, left out and listed): per axis
(north, east, down) the error of EKF2's position (``vehicle_local_position`` at its ``timestamp_sample``, against
``vehicle_local_position_groundtruth``) — its std, its autocorrelation at 1, 2 and 3 s; the velocity error's std;
the std of the position error's rate (its change over 0.5 s, per second) and of what the velocity error holds beyond
that rate (a smooth estimate's velocity error is the rate of its position error: the residual small, the correlation
near 1; independent, the residual as large as the velocity error); the height error binned by the true height (below
0.5 m, 0.5-0.8 m, around 1 m, above), its rate while the range aid is on and off and on the ground, its linear trend
and what wanders about it; SIH's truth checked the same way (its velocity against its position's rate); the last
touchdown's speed; the attitude error (roll, pitch: std); the height sources fused (``estimator_status_flags``
cs_rng_hgt, cs_baro_hgt, cs_gps_hgt: the airborne share) and ``distance_sensor``'s reading against the true height;
the resets (``xy_reset_counter``, ``z_reset_counter``, ``vxy``/``vz``) over the log.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

GRID_S = 0.02
GROUND_M = 0.02  # SIH's truth this low: on the ground
LAGS_S = (1.0, 2.0, 3.0)
VEL_LAGS_S = (0.5, 1.0, 2.0)
RATE_S = 0.5
HEIGHT_BINS_M = ((0.0, 0.5), (0.5, 0.8), (0.8, 1.3), (1.3, 9.9))
AXES = ("north", "east", "down")

log = logging.getLogger(__name__)


# -- flying ---------------------------------------------------------------------------------------------------------


def fly_boots(out: Path, boots: int, config: Path | None, speedup: float = 1.0) -> list[dict[str, Any]]:
    """``boots`` cold boots of stock PX4 SIH, the service flying ``config`` (None: the defaults); each boot's ulog
    copied to ``out`` as ``<stem>-<n>.ulg``."""
    from benchmarks import native_flights, real_sitl
    from pvtol_mav.config import load_config
    from pvtol_mav.runner import fly

    out.mkdir(parents=True, exist_ok=True)
    stem = config.stem if config else "default"
    results = []
    for n in range(1, boots + 1):
        with native_flights.px4_lock(), real_sitl.px4_sih(speedup, log=out / f"{stem}-{n}.console") as s:
            with tempfile.TemporaryDirectory() as tmp:
                cfg = load_config(config, s.overrides())
                t0 = time.monotonic()
                r = asyncio.run(asyncio.wait_for(fly(cfg, log_dir=Path(tmp), report_path=out / f"{stem}-{n}.json"),
                                                 600.0))  # fmt: skip
            time.sleep(3.0 / speedup)  # the logger closes its file on disarm
            ulogs = sorted(s.workdir.rglob("*.ulg"), key=lambda p: p.stat().st_mtime)
            for k, src in enumerate(ulogs):
                dst = out / (f"{stem}-{n}.ulg" if k == len(ulogs) - 1 else f"{stem}-{n}-{k}.ulg")
                shutil.copyfile(src, dst)
            res = {"boot": n, "config": str(config), "ok": r.ok, "reason": r.reason, "ulogs": len(ulogs),
                   "estimate_resets": r.estimate_resets, "wall_s": round(time.monotonic() - t0, 1)}  # fmt: skip
            log.info("%s", res)
            results.append(res)
    (out / f"{stem}-flights.json").write_text(json.dumps(results, indent=1, default=str))
    return results


# -- analysis -------------------------------------------------------------------------------------------------------


def _euler(d: dict[str, Any]) -> np.ndarray:
    """Roll, pitch, yaw [deg] of the quaternions ``q[0..3]`` (rows)."""
    q0, q1, q2, q3 = (d[f"q[{i}]"].astype(float) for i in range(4))
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return np.degrees(np.vstack([roll, pitch, yaw]))


def _autocorr(e: np.ndarray, lag_s: float, keep: np.ndarray | None = None) -> float:
    """The autocorrelation of ``e`` at ``lag_s`` over the pairs both of whose samples ``keep`` holds."""
    n = round(lag_s / GRID_S)
    keep = np.ones(len(e), dtype=bool) if keep is None else keep
    pairs = keep[:-n] & keep[n:] if len(e) > n else keep[:0]
    if pairs.sum() < 10:
        return float("nan")
    x = e - e[keep].mean()
    return float(np.mean(x[:-n][pairs] * x[n:][pairs]) / np.mean(x[keep] ** 2))


def _r(x: float, nd: int = 3) -> float:
    return round(float(x), nd)


def boot(path: str, airborne_m: float = 0.1) -> dict[str, Any]:
    """One ulog's figures (see the module's text) and its airborne error series on a ``GRID_S`` grid."""
    from pyulog import ULog

    ulog = ULog(path)

    def topic(name: str) -> dict[str, Any]:
        return ulog.get_dataset(name).data  # type: ignore[no-any-return]

    est, gt = topic("vehicle_local_position"), topic("vehicle_local_position_groundtruth")
    t_est, t_gt = est["timestamp_sample"].astype(np.int64) / 1e6, gt["timestamp"].astype(np.int64) / 1e6
    height_gt = -gt["z"].astype(float)
    up = np.nonzero(height_gt > airborne_m)[0]
    if len(up) < 2:
        return {"ulog": path, "airborne_s": 0.0}
    t0, t1 = t_gt[up[0]] + 1.0, t_gt[up[-1]] - 0.5
    grid = np.arange(max(t0, t_est[0]), min(t1, t_est[-1]), GRID_S)
    h = np.interp(grid, t_gt, height_gt)
    keep = h > GROUND_M  # a ground contact inside the flight drops out (listed below)
    # the truth back on the ground between the lift-off and the last touchdown: start [s], duration [s], the
    # estimate's height then [m]
    ground = np.concatenate([[False], h < GROUND_M, [False]])
    edges = np.nonzero(np.diff(ground.astype(int)))[0]
    est_h = -np.interp(grid, t_est, est["z"])
    contacts = [(_r(grid[a], 1), _r((b - a) * GRID_S, 1), _r(est_h[a:b].mean(), 2))
                for a, b in zip(edges[::2], edges[1::2], strict=True) if (b - a) * GRID_S >= 0.2]  # fmt: skip
    out: dict[str, Any] = {"ulog": path, "airborne_s": _r(len(grid) * GRID_S, 1), "axes": {}}
    series: dict[str, np.ndarray] = {"t": grid, "height": h}
    n_half = round(RATE_S / 2 / GRID_S)
    for axis, (p, v) in zip(AXES, (("x", "vx"), ("y", "vy"), ("z", "vz")), strict=True):
        e = np.interp(grid, t_est, est[p]) - np.interp(grid, t_gt, gt[p])
        ev = np.interp(grid, t_est, est[v]) - np.interp(grid, t_gt, gt[v])
        # the position error's rate over RATE_S against the velocity error's mean over the same window (the rate of
        # its integral): equal for a smooth, consistent estimate
        rate = (e[2 * n_half :] - e[: -2 * n_half]) / (2 * n_half * GRID_S)
        cum = np.concatenate([[0.0], np.cumsum((ev[1:] + ev[:-1]) / 2 * GRID_S)])
        ev_mean = (cum[2 * n_half :] - cum[: -2 * n_half]) / (2 * n_half * GRID_S)
        k = keep[2 * n_half :] & keep[: -2 * n_half] & keep[n_half:-n_half]
        resid = ev_mean[k] - rate[k]
        # the same of SIH's truth itself (its velocity against its position's rate): the check that it is EKF2's
        gp, gv = np.interp(grid, t_gt, gt[p]), np.interp(grid, t_gt, gt[v])
        gcum = np.concatenate([[0.0], np.cumsum((gv[1:] + gv[:-1]) / 2 * GRID_S)])
        g_resid = ((gcum[2 * n_half :] - gcum[: -2 * n_half]) - (gp[2 * n_half :] - gp[: -2 * n_half])) / (
            2 * n_half * GRID_S
        )
        sign = 1.0 if axis != "down" else -1.0  # height error: up positive
        series[axis] = sign * e
        series[f"v{axis}"] = sign * ev
        out["axes"][axis] = {
            "pos_mean_m": _r(e[keep].mean()), "pos_std_m": _r(e[keep].std()),
            "autocorr": [_r(_autocorr(e, s, keep), 2) for s in LAGS_S],
            "pos_rms_m": _r(np.sqrt(np.mean(e[keep] ** 2))),
            "vel_std_m_s": _r(ev[keep].std()), "vel_mean_m_s": _r(ev[keep].mean()),
            "vel_autocorr": [_r(_autocorr(ev, s, keep), 2) for s in VEL_LAGS_S],
            "pos_rate_std_m_s": _r(rate[k].std()), "vel_window_std_m_s": _r(ev_mean[k].std()),
            "resid_std_m_s": _r(resid.std()), "resid_p99_m_s": _r(np.percentile(np.abs(resid), 99)),
            "corr_rate_vel": _r(np.corrcoef(rate[k], ev_mean[k])[0, 1], 2),
            "truth_resid_std_m_s": _r(g_resid[k].std(), 4),
            "step_rms_m": _r(np.sqrt(np.mean(np.diff(np.interp(t_est[(t_est > grid[0]) & (t_est < grid[-1])],
                                                                 t_est, est[p])) ** 2)), 4),
        }  # fmt: skip
    hz = series["down"]
    z_rate = (hz[2 * n_half :] - hz[: -2 * n_half]) / (2 * n_half * GRID_S)
    out["ground_contacts"] = contacts
    # the last touchdown's speed (SIH's truth, its fastest descent in the 2 s before it is on the ground for good)
    last = up[-1]
    near = (t_gt > t_gt[last] - 2.0) & (t_gt <= t_gt[last] + 0.2)
    out["touchdown_m_s"] = _r(gt["vz"][near].max(), 2)
    out["height_bins"] = []
    for lo, hi in HEIGHT_BINS_M:
        m = keep & (h >= lo) & (h < hi)
        if m.sum() > 50:
            mr = m[n_half:-n_half] if len(m) > 2 * n_half else m[:0]
            out["height_bins"].append({"true_m": [lo, hi], "s": _r(m.sum() * GRID_S, 1), "mean_m": _r(hz[m].mean()),
                                       "std_m": _r(hz[m].std()), "rate_std_m_s": _r(z_rate[mr].std())})  # fmt: skip
    # the estimate's height from the ground against the truth: slope of the error over the true height
    if np.ptp(h[keep]) > 0.3:
        out["height_slope"] = _r(np.polyfit(h[keep], hz[keep], 1)[0], 2)
    # attitude
    att, att_gt = topic("vehicle_attitude"), topic("vehicle_attitude_groundtruth")
    ea = _euler(att)
    ga = _euler(att_gt)
    ta, tg = att["timestamp_sample"].astype(np.int64) / 1e6, att_gt["timestamp"].astype(np.int64) / 1e6
    att_err = [np.interp(grid, ta, ea[i]) - np.interp(grid, tg, ga[i]) for i in range(2)]
    out["att_err_deg"] = {name: {"mean": _r(a[keep].mean(), 2), "std": _r(a[keep].std(), 2)}
                          for name, a in zip(("roll", "pitch"), att_err, strict=True)}  # fmt: skip
    # height sources
    fl = topic("estimator_status_flags")
    tf = fl["timestamp"].astype(np.int64) / 1e6
    inside = (tf >= grid[0]) & (tf <= grid[-1])
    out["fused_share"] = {k: _r(np.mean(fl[k][inside]), 2) for k in ("cs_rng_hgt", "cs_baro_hgt", "cs_gps_hgt",
                                                                       "cs_gps", "cs_rng_kin_consistent")}  # fmt: skip
    changes = []
    for k in ("cs_rng_hgt", "cs_baro_hgt", "cs_gps_hgt", "cs_rng_kin_consistent"):
        for i in np.nonzero(np.diff(fl[k].astype(int)))[0]:
            changes.append((_r(tf[i + 1], 2), k, int(fl[k][i + 1]), _r(np.interp(tf[i + 1], t_gt, height_gt), 2)))
    out["fusion_changes"] = sorted(changes)
    # the height error's drift: its mean rate while the range aid is on and off (airborne) and on the ground, its
    # linear trend over the flight, and what wanders about that trend (std, autocorrelation)
    rng_on = np.interp(grid, tf, fl["cs_rng_hgt"].astype(float)) > 0.5
    hz_rate = np.gradient(hz, GRID_S)

    def mean_rate(m: np.ndarray) -> float | None:
        return _r(hz_rate[m].mean()) if m.sum() * GRID_S >= 1.0 else None

    trend = np.polyfit(grid[keep], hz[keep], 1)
    detrended = hz - np.polyval(trend, grid)
    out["height_drift"] = {
        "rng_on_s": _r(rng_on[keep].sum() * GRID_S, 1), "rng_on_rate_m_s": mean_rate(rng_on & keep),
        "rng_off_rate_m_s": mean_rate(~rng_on & keep), "ground_rate_m_s": mean_rate(~keep),
        "trend_m_s": _r(trend[0]), "detrended_std_m": _r(detrended[keep].std()),
        "detrended_autocorr": [_r(_autocorr(detrended, s, keep), 2) for s in LAGS_S],
        "change_20s_m": _r(hz[min(len(hz) - 1, round(20 / GRID_S))] - hz[0], 2), "change_end_m": _r(hz[-1] - hz[0], 2),
    }  # fmt: skip
    # rangefinder against the truth
    if "distance_sensor" in {d.name for d in ulog.data_list}:
        ds = topic("distance_sensor")
        td = ds["timestamp"].astype(np.int64) / 1e6
        m = (td >= grid[0]) & (td <= grid[-1])
        dr = ds["current_distance"][m] - np.interp(td[m], t_gt, height_gt)
        out["range_err_m"] = {"mean": _r(dr.mean()), "std": _r(dr.std()), "min_m": _r(ds["min_distance"][0], 2)}
        series["range"] = np.interp(grid, td, ds["current_distance"])
    # EKF2's own height above ground (dist_bottom) against the truth
    db = np.interp(grid, t_est, est["dist_bottom"]) - h
    out["dist_bottom_err_m"] = {"mean": _r(db[keep].mean()), "std": _r(db[keep].std())}
    # resets over the whole log, with their time and size
    resets = []
    for ctr, deltas in (
        ("xy_reset_counter", ("delta_xy[0]", "delta_xy[1]")),
        ("z_reset_counter", ("delta_z",)),
        ("vxy_reset_counter", ("delta_vxy[0]", "delta_vxy[1]")),
        ("vz_reset_counter", ("delta_vz",)),
    ):
        tt = est["timestamp"].astype(np.int64) / 1e6
        for i in np.nonzero(np.diff(est[ctr].astype(int)))[0]:
            resets.append((_r(tt[i + 1], 2), ctr, [_r(est[d][i + 1]) for d in deltas],
                           _r(np.interp(tt[i + 1], t_gt, height_gt), 2)))  # fmt: skip
    out["resets"] = sorted(resets)
    out["window_s"] = [_r(grid[0], 1), _r(grid[-1], 1)]
    out["series"] = {**series, "keep": keep}
    return out


def _pooled(boots: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled over the boots, airborne: the position error's RMS (each boot's mean in it) and std (each boot's mean
    removed), its autocorrelation at LAGS_S, the velocity error's std and autocorrelation at VEL_LAGS_S, and the
    share of the velocity error (over RATE_S) the position error's rate explains (corr^2)."""
    out: dict[str, Any] = {}
    for axis in AXES:
        parts = [(b["series"][axis], b["series"][f"v{axis}"], b["series"]["keep"]) for b in boots if "series" in b]
        rms = np.sqrt(np.mean(np.concatenate([e[k] ** 2 for e, _, k in parts])))
        var = np.mean(np.concatenate([(e[k] - e[k].mean()) ** 2 for e, _, k in parts]))

        def ac(lags: tuple[float, ...], which: int, parts: list[tuple[np.ndarray, ...]] = parts) -> list[float]:
            res = []
            for lag in lags:
                n = round(lag / GRID_S)
                num, cnt, den = 0.0, 0, []
                for p in parts:
                    x, k = p[which], p[2]
                    x = x - x[k].mean()
                    pair = k[:-n] & k[n:]
                    num += float(np.sum(x[:-n][pair] * x[n:][pair]))
                    cnt += int(pair.sum())
                    den.append(x[k] ** 2)
                res.append(_r(num / cnt / np.mean(np.concatenate(den)), 2))
            return res

        corr = [b["axes"][axis]["corr_rate_vel"] for b in boots if "axes" in b]
        out[axis] = {"pos_rms_m": _r(rms), "pos_std_m": _r(np.sqrt(var)), "autocorr": ac(LAGS_S, 0),
                     "vel_std_m_s": _r(np.concatenate([v[k] for _, v, k in parts]).std()),
                     "vel_autocorr": ac(VEL_LAGS_S, 1), "corr_rate_vel": [min(corr), max(corr)]}  # fmt: skip
    return out


def _print(boots: list[dict[str, Any]]) -> None:
    for b in boots:
        print(f"\n## {Path(b['ulog']).name}: airborne {b['airborne_s']} s, window {b.get('window_s')}")
        if "axes" not in b:
            continue
        print("| axis | pos mean [m] | pos std [m] | autocorr 1/2/3 s | vel std [m/s] | vel autocorr 0.5/1/2 s | "
              "pos-rate std (0.5 s) | vel (0.5 s mean) std | vel - pos rate: std, p99 | corr |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|---|")
        for axis, a in b["axes"].items():
            print(f"| {axis} | {a['pos_mean_m']} | {a['pos_std_m']} | {'/'.join(map(str, a['autocorr']))} | "
                  f"{a['vel_std_m_s']} | {'/'.join(map(str, a['vel_autocorr']))} | {a['pos_rate_std_m_s']} | "
                  f"{a['vel_window_std_m_s']} | "
                  f"{a['resid_std_m_s']}, {a['resid_p99_m_s']} | {a['corr_rate_vel']} |")  # fmt: skip
        print(
            "SIH's truth, its velocity - its position's rate (std) [m/s]:",
            {axis: a["truth_resid_std_m_s"] for axis, a in b["axes"].items()},
        )
        print("height error (estimate - truth, up) by true height:", b["height_bins"], "slope",
              b.get("height_slope"))  # fmt: skip
        print("ground contacts in flight (t, s, estimate's height):", b["ground_contacts"], " last touchdown [m/s]:",
              b["touchdown_m_s"])  # fmt: skip
        print("height error's drift (up; rates [m/s]):", b["height_drift"])
        print("attitude error [deg]:", b["att_err_deg"])
        print("fused (airborne share):", b["fused_share"])
        print("fusion changes (t, flag, value, true height):", b["fusion_changes"])
        print("rangefinder - truth:", b.get("range_err_m"), " EKF2 dist_bottom - truth:", b["dist_bottom_err_m"])
        print("resets (t, counter, delta, true height):", b["resets"])
    ok = [b for b in boots if "series" in b]
    if ok:
        print("\npooled:", json.dumps(_pooled(ok)))


def analyse_main(ulogs: list[str], airborne_m: float, json_path: Path | None) -> None:
    boots = [boot(p, airborne_m) for p in ulogs]
    _print(boots)
    if json_path is not None:
        json_path.write_text(json.dumps([{k: v for k, v in b.items() if k != "series"} for b in boots], indent=1))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fly", help="fly cold boots of stock PX4 SIH and keep their ulogs")
    f.add_argument("out", type=Path)
    f.add_argument("--boots", type=int, default=3)
    f.add_argument("--config", type=Path)
    f.add_argument("--speedup", type=float, default=1.0)
    a = sub.add_parser("analyse", help="EKF2's estimate against SIH's truth")
    a.add_argument("ulogs", nargs="+")
    a.add_argument("--airborne-m", type=float, default=0.1)
    a.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if args.cmd == "fly":
        fly_boots(args.out, args.boots, args.config, args.speedup)
    else:
        analyse_main(args.ulogs, args.airborne_m, args.json)


if __name__ == "__main__":
    main()
