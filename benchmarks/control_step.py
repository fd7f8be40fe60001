"""The scalar control step (altitude_law + roll_law on floats) against encoding one SET_ATTITUDE_TARGET.

    python -m benchmarks.control_step

Both in the same process, interleaved repeats; the ratio of medians is what the performance page quotes.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink reads it at import

import argparse
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from benchmarks.common import machine, markdown_table, median, per_call_seconds
from pvtol_mav.control import Gains, altitude_law, roll_law


def run(repeats: int = 7, min_time_s: float = 0.2) -> dict[str, Any]:
    gains = Gains.design(0.13, 1e-3)
    state = (0.012, -0.003, 0.98, 0.01, 0.004, -0.002)

    def control_step() -> None:
        x, xd, y, yd, phi, phid = state
        altitude_law(y, yd, phi, gains, 1.0)
        roll_law(x, xd, phi, phid, gains)

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    q = [0.9998, 0.0175, 0.0, 0.0]

    def encode() -> None:
        mav.set_attitude_target_encode(123456, 1, 1, 0, q, 0.0, 0.0, 0.0, 0.42).pack(mav)

    step_s, enc_s = [], []
    for _ in range(repeats):  # interleaved, so that load on the machine hits both alike
        step_s += per_call_seconds(control_step, repeats=1, min_time_s=min_time_s)
        enc_s += per_call_seconds(encode, repeats=1, min_time_s=min_time_s)
    step, enc = median(step_s), median(enc_s)
    return {
        "control_step_us": step * 1e6,
        "encode_set_attitude_target_us": enc * 1e6,
        "ratio_step_to_encode": step / enc,
        "goal": "ratio < 0.5",
        "ok": step / enc < 0.5,
        "machine": machine(),
    }


def table(res: dict[str, Any]) -> str:
    return markdown_table(
        ["measurement", "median"],
        [
            ["control step, altitude_law + roll_law on floats", f"{res['control_step_us']:.2f} µs"],
            [
                "pymavlink: encode + pack one SET_ATTITUDE_TARGET",
                f"{res['encode_set_attitude_target_us']:.2f} µs",
            ],
            ["ratio (goal < 0.5)", f"{res['ratio_step_to_encode']:.2f}"],
        ],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    res = run(args.repeats)
    print(table(res))
    print(f"\n{res['machine']}")


if __name__ == "__main__":
    main()
