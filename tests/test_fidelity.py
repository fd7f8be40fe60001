"""``benchmarks.fidelity``: its verdict and step-response arithmetic, and its probe flown end to end against the
built-in SITL (the real SITLs' side runs in the benchmark only: it needs them built)."""

from __future__ import annotations

import asyncio
import math

import pytest

from benchmarks.fidelity import builtin, compare, compare_service, spread, within
from benchmarks.fidelity_probe import Probe, ProbeResult, step_response


def test_goal_is_20_percent_or_the_absolute_tolerance() -> None:
    assert within(1.19, 1.0, 0.0) and not within(1.21, 1.0, 0.0)
    assert within(22.0, 22.4, 0.5) and within(0.9, 0.5, 0.5) and not within(1.1, 0.5, 0.5)
    assert within(None, 1.0, 0.5) is None
    rows = compare_service({"hover_rms_lateral_m": 0.03}, {"hover_rms_lateral_m": 0.02})
    assert rows[0]["ok"] is True and rows[1]["ok"] is None  # x1.5 exactly is within; missing figures are not judged


def test_several_boots_judge_the_medians_or_the_real_range() -> None:
    """``--real-boots N``: the built-in's median passes within the goal of the real median, or within the real
    boots' range when there are several; one boot each is the old rule."""

    def boots(*overshoots: float) -> list[ProbeResult]:
        return [ProbeResult("px4", roll_overshoot_pct=o) for o in overshoots]

    def row(b: list[ProbeResult], r: list[ProbeResult]) -> dict[str, object]:
        return next(x for x in compare(b, r) if x["figure"] == "roll_overshoot_pct")

    assert spread([3.0, None, 1.0, 2.0]) == {"median": 2.0, "min": 1.0, "max": 3.0, "n": 3}
    assert row(boots(13.0), boots(10.0))["ok"] is False  # 3 points off one boot
    wide = boots(8.5, 9.0, 10.6, 14.0, 15.0)
    assert row(boots(13.0), wide)["ok"] is True  # off the median by 2.4 points, but in the range
    assert row(boots(15.5), wide)["ok"] is False and row(boots(13.0, 13.2, 13.5), boots(10.9))["ok"] is False
    r = row(boots(12.0, 12.6, 11.0), boots(10.9, 11.1))
    assert (
        r["ok"] is True
        and r["builtin"] == 12.0
        and r["real_spread"] == {"median": 11.0, "min": 10.9, "max": 11.1, "n": 2}
    )
    # the real take-off overshoots of three PX4 SIH boots: 5.3 cm is off their median by x1.6, but in their range
    assert compare_service(
        [{"takeoff_overshoot_m": 0.053}], [{"takeoff_overshoot_m": v} for v in (0.052, 0.084, 0.086)]
    )[2]["ok"]


def test_step_response_rise_and_overshoot() -> None:
    # a first-order step of 10 with time constant 0.1 s: rise 10-90 % = 0.1 ln 9 = 0.2197 s, no overshoot
    samples = [(k * 0.001, 10.0 * (1.0 - math.exp(-k * 0.001 / 0.1))) for k in range(2000)]
    rise, over = step_response(samples, 10.0)
    assert rise == pytest.approx(0.2197, abs=0.002) and over == 0.0
    assert step_response([(0.0, 0.0), (0.1, 11.0), (0.2, 10.0)], 10.0) == (0.0, 10.0)
    assert step_response([(0.0, 0.0), (0.1, 5.0)], 10.0) == (None, None)


def test_probe_on_the_builtin_px4_sih_quad() -> None:
    """The probe's script from power-on against the built-in PX4 flavour (boot fast-forwarded, x4): it arms, lifts
    off, climbs, hovers on its own altitude loop and steps the roll; the figures are the SIH quad's."""
    speedup = 4.0
    with builtin("px4", speedup, ["--boot-s", "0"]) as connect:
        res = asyncio.run(asyncio.wait_for(Probe(connect, "px4", speedup).run(), 120.0))
    assert res.stopped == "" and res.boot_to_ready_s is not None
    # fast-forwarded: no arming refused; OFFBOARD may be TEMPORARILY_REJECTED once or twice before PX4 has the
    # probe's first setpoint (offboardCheck: the last setpoint younger than COM_OF_LOSS_T; on a busy machine the
    # mode request can come first), which the probe retries every 0.5 s as a client must
    assert all(text.startswith("mode: MAV_RESULT 1 ") for _, text in res.refusals), res.refusals
    assert res.hover_collective == pytest.approx(0.49, abs=0.02)  # SIH_MASS g / (4 SIH_T_MAX)
    assert res.climb_rate_m_s is not None and 2.5 <= res.climb_rate_m_s <= 3.6  # the real SIH: 2.96-3.25 m/s
    assert res.roll_rise_s is not None and 0.1 <= res.roll_rise_s <= 0.25
    assert res.flags == [(res.flags[0][0], 0x37F)]  # fast-forwarded: converged from the first report
