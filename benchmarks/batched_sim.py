"""Batched closed-loop simulation against one trajectory at a time and against scipy's solve_ivp.

    python -m benchmarks.batched_sim              # 10,000 initial states, 100 time units, dt = 0.01
    python -m benchmarks.batched_sim --quick      # a small size, for a smoke run

The batch is simulated once; the one-at-a-time cost is the median over a sample of the same initial states,
run in the same process; solve_ivp integrates the same closed loop (continuous-time law) on one trajectory.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from benchmarks.common import machine, markdown_table, median
from pvtol_mav.control import FeedForward, Gains, pvtol_control
from pvtol_mav.model import pvtol_rhs
from pvtol_mav.sim import simulate


def run(n_states: int = 10_000, duration: float = 100.0, dt: float = 0.01, n_single: int = 5) -> dict[str, Any]:
    gains = Gains.design(0.13, 1e-3)
    rng = np.random.default_rng(0)
    x0 = rng.uniform([-5, -1, -1, -1, -1.0, -0.5], [5, 1, 3, 1, 1.0, 0.5], size=(n_states, 6))
    steps = round(duration / dt)

    t0 = time.perf_counter()
    simulate(x0, gains, duration=duration, dt=dt, record_every=100)
    batch_s = time.perf_counter() - t0

    single = []
    for i in range(n_single):
        t0 = time.perf_counter()
        simulate(x0[i], gains, duration=duration, dt=dt, record_every=100)
        single.append(time.perf_counter() - t0)
    single_s = median(single)

    ff = FeedForward(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def closed_loop(t: float, s: np.ndarray) -> np.ndarray:
        u1, u2 = pvtol_control(s, gains, ff)
        return pvtol_rhs(t, s, u1, u2)

    ivp = []
    for i in range(n_single):
        t0 = time.perf_counter()
        solve_ivp(closed_loop, (0.0, duration), x0[i], rtol=1e-6, atol=1e-9)
        ivp.append(time.perf_counter() - t0)
    ivp_s = median(ivp)
    per_traj = batch_s / n_states
    return {
        "n_states": n_states,
        "duration": duration,
        "dt": dt,
        "steps": steps,
        "batch_s": batch_s,
        "step_trajectories_per_s": steps * n_states / batch_s,
        "batched_per_trajectory_s": per_traj,
        "one_at_a_time_per_trajectory_s": single_s,
        "speedup_per_trajectory": single_s / per_traj,
        "solve_ivp_one_trajectory_s": ivp_s,
        "solve_ivp_to_batched_per_trajectory": ivp_s / per_traj,
        "goal": "speedup >= 100",
        "ok": single_s / per_traj >= 100,
        "machine": machine(),
    }


def table(res: dict[str, Any]) -> str:
    return markdown_table(
        ["measurement", "value"],
        [
            [f"batch of {res['n_states']} states, {res['steps']} RK4 steps", f"{res['batch_s']:.1f} s"],
            ["steps x trajectories per second (batched)", f"{res['step_trajectories_per_s']:.3g}"],
            ["cost per trajectory, batched", f"{res['batched_per_trajectory_s'] * 1e3:.2f} ms"],
            [
                "cost per trajectory, one at a time (median)",
                f"{res['one_at_a_time_per_trajectory_s'] * 1e3:.0f} ms",
            ],
            ["speed-up per trajectory (goal >= 100)", f"{res['speedup_per_trajectory']:.0f}x"],
            [
                "scipy solve_ivp RK45 (rtol 1e-6), one trajectory (median)",
                f"{res['solve_ivp_one_trajectory_s'] * 1e3:.0f} ms",
            ],
            ["solve_ivp / batched per trajectory", f"{res['solve_ivp_to_batched_per_trajectory']:.0f}x"],
        ],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="1,000 states over 10 time units")
    args = ap.parse_args()
    res = run(1000, 10.0) if args.quick else run()
    print(table(res))
    print(f"\n{res['machine']}")


if __name__ == "__main__":
    main()
