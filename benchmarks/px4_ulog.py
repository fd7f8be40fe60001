"""The real PX4 SIH's boots from their ulogs: what makes one boot's 10-degree roll step overshoot more than
another's (docs/fidelity.md, "The roll step").

    python -m benchmarks.fidelity px4 --real-boots 10 --ulog-dir DIR     # fly the boots, keep their ulogs
    python -m benchmarks.px4_ulog DIR/probe*.ulg [--markdown]

Per ulog (the probe's flight; needs ``pip install pyulog``, not a dependency of the project): the step on EKF2's
estimate (``vehicle_attitude``, what the probe reads) and on SIH's truth (``vehicle_attitude_groundtruth``); how
late EKF2's attitude is (``timestamp - timestamp_sample``: 0, 4 or 8 ms, one SIH step each) around the step, and how
often the lag changed over the boot (``vehicle_local_position``, logged from power-on); GPS fusion
(``estimator_status_flags.cs_gps``); EKF2's gyro and accel bias states (``estimator_states`` 10-15); how much the
estimate's roll error changed in the step's first 0.5 s. Then, pooled over the airborne spans, the std of the
attitude error's change over 0.1 s and 1 s (roll, pitch): the gyro noise SIH adds (``sih.cpp``) integrated by EKF2.
"""

from __future__ import annotations

import argparse
import statistics
from typing import Any

import numpy as np

STEP_DEG = 10.0
LAGS_S = (0.1, 1.0)
SIH_STEP_US = 4000


def _euler(d: dict[str, Any], prefix: str = "q") -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch [deg] of the quaternions ``prefix[0..3]``."""
    q0, q1, q2, q3 = (d[f"{prefix}[{i}]"] for i in range(4))
    roll = np.degrees(np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2)))
    pitch = np.degrees(np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0)))
    return roll, pitch


def _step(t_us: np.ndarray, roll: np.ndarray, t0_us: int) -> tuple[float, float]:
    """Rise 10-90 % [s] and overshoot [%] of the step at ``t0_us``, from the mean over the second before it."""
    t = (t_us - t0_us) / 1e6
    base = roll[(t >= -1.0) & (t < 0.0)].mean()
    after = (t >= 0.0) & (t <= 2.0)
    y, ty = roll[after] - base, t[after]
    rise = ty[np.argmax(y >= 0.9 * STEP_DEG)] - ty[np.argmax(y >= 0.1 * STEP_DEG)]
    return round(float(rise), 3), round(float(max(0.0, y.max() - STEP_DEG) / STEP_DEG * 100.0), 1)


def boot(path: str) -> dict[str, Any]:
    """One boot's figures (see the module's text) and its airborne attitude error [deg] on a 4 ms grid."""
    from pyulog import ULog

    log = ULog(path)

    def topic(name: str) -> dict[str, Any]:
        return log.get_dataset(name).data  # type: ignore[no-any-return]

    att, truth, sp = (
        topic("vehicle_attitude"),
        topic("vehicle_attitude_groundtruth"),
        topic("vehicle_attitude_setpoint"),
    )
    t_att, t_truth = att["timestamp"].astype(np.int64), truth["timestamp"].astype(np.int64)
    sample = att["timestamp_sample"].astype(np.int64)
    t0 = int(sp["timestamp"][np.argmax(_euler(sp, "q_d")[0] > STEP_DEG / 2)])
    (roll, pitch), (roll_true, pitch_true) = _euler(att), _euler(truth)
    near = (t_att >= t0 - 1_000_000) & (t_att <= t0 + 2_000_000)
    lpos = topic("vehicle_local_position")
    lag = lpos["timestamp"].astype(np.int64) - lpos["timestamp_sample"].astype(np.int64)
    flags = topic("estimator_status_flags")
    fused = np.nonzero(flags["cs_gps"])[0]
    states = topic("estimator_states")
    k = int(np.searchsorted(states["timestamp"].astype(np.int64), t0))
    err = roll - np.interp(sample, t_truth, roll_true)
    before = err[(sample >= t0 - 1_000_000) & (sample < t0)].mean()
    in_step = err[(sample >= t0) & (sample <= t0 + 500_000)] - before
    # the airborne span (SIH's truth more than 0.5 m up), from 1 s after lift-off to 0.5 s before landing
    gt = topic("vehicle_local_position_groundtruth")
    up = np.interp(sample, gt["timestamp"].astype(np.int64), gt["z"]) < -0.5
    grid = np.arange(sample[up][0] + 1_000_000, sample[up][-1] - 500_000, SIH_STEP_US)
    airborne = [np.interp(grid, sample, est) - np.interp(grid, t_truth, tru)
                for est, tru in ((roll, roll_true), (pitch, pitch_true))]  # fmt: skip
    return {
        "ulog": path,
        "estimate": _step(t_att, roll, t0),
        "truth": _step(t_truth, roll_true, t0),
        "lag_ms": sorted({int(x) // 1000 for x in (t_att - sample)[near]}),
        "lag_changes": int(np.count_nonzero(np.diff(lag))),
        "gps_fused_s": round(float(flags["timestamp"][fused[0]]) / 1e6, 2) if len(fused) else None,
        "step_s": round(t0 / 1e6, 2),
        "gyro_bias_deg_s": [round(float(np.degrees(states[f"states[{j}]"][k])), 2) for j in (10, 11, 12)],
        "accel_bias_m_s2": [round(float(states[f"states[{j}]"][k]), 3) for j in (13, 14, 15)],
        "error_change_deg": (round(float(in_step.min()), 2), round(float(in_step.max()), 2)),
        "airborne_error_deg": airborne,
    }


def increments(errors: list[np.ndarray], lag_s: float) -> float:
    """The std of the error's change over ``lag_s``, pooled over the boots' airborne spans [deg]."""
    n = round(lag_s / (SIH_STEP_US / 1e6))
    return float(np.std(np.concatenate([e[n:] - e[:-n] for e in errors if len(e) > n])))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ulogs", nargs="+")
    args = ap.parse_args(argv)
    boots = [boot(p) for p in args.ulogs]
    print("| ulog | lag at the step [ms] | lag changes | GPS fused [s] | step [s] | gyro bias [deg/s] | accel bias "
          "[m/s^2] | roll error change in the step [deg] | estimate: rise [s], overshoot [%] | truth |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for b in boots:
        print(f"| {b['ulog'].rsplit('/', 1)[-1]} | {'/'.join(map(str, b['lag_ms']))} | {b['lag_changes']} | "
              f"{b['gps_fused_s']} | {b['step_s']} | {b['gyro_bias_deg_s']} | {b['accel_bias_m_s2']} | "
              f"{b['error_change_deg']} | {b['estimate']} | {b['truth']} |")  # fmt: skip
    by_lag: dict[int, list[float]] = {}
    for b in boots:
        by_lag.setdefault(max(b["lag_ms"]), []).append(b["estimate"][1])
    for lag, overs in sorted(by_lag.items()):
        print(f"\nlag {lag} ms: {len(overs)} boots, overshoot median {statistics.median(overs):g} %, "
              f"{min(overs):g}-{max(overs):g} %", end="")  # fmt: skip
    print()
    for axis, name in enumerate(("roll", "pitch")):
        errs = [b["airborne_error_deg"][axis] for b in boots]
        print(f"{name} error change (std) " + ", ".join(f"over {s:g} s {increments(errs, s):.3f} deg" for s in LAGS_S))


if __name__ == "__main__":
    main()
