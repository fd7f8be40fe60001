"""The take-off re-planned from a measured state (control/replan.py): boundary conditions, derivatives, the
monotone rise to the target the duration rule promises, the deceleration bound."""

from __future__ import annotations

import numpy as np
import pytest

from pvtol_mav.control.reference import Constant, Sinusoid, Step, Sum, Waypoints
from pvtol_mav.control.replan import (
    MONOTONE_RATIO,
    FromState,
    Spliced,
    approach_duration,
    peak_deceleration,
)
from pvtol_mav.errors import ParameterError


def test_from_state_starts_at_the_state_and_ends_at_rest() -> None:
    p = FromState(1.0, 2.5, 0.1, 1.3, 1.0)
    start, end = p.derivatives(1.0), p.derivatives(2.5)
    np.testing.assert_allclose(start[:3], [0.1, 1.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(end[:3], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p.derivatives(9.0), [1.0, 0, 0, 0, 0], atol=1e-12)  # holds the target after
    assert p.derivatives(0.5)[0] == pytest.approx(0.1)  # the start before it


def test_from_state_derivatives_are_those_of_its_value() -> None:
    p = FromState(0.0, 1.2, 0.2, 0.9, 1.0)
    t = np.linspace(0.05, 1.15, 400)
    d = p.derivatives(t)
    for k in range(3):  # central differences, relative to the derivative's scale
        fd = np.gradient(d[k], t)
        np.testing.assert_allclose(fd[2:-2], d[k + 1][2:-2], atol=2e-3 * max(1.0, float(np.abs(d[k + 1]).max())))
    scalar = p.derivatives(0.6)
    np.testing.assert_allclose(scalar, p.derivatives(np.array([0.6]))[:, 0], atol=1e-12)


@pytest.mark.parametrize("rate0", [0.2, 0.6, 1.2, 2.0])
@pytest.mark.parametrize("distance", [0.1, 0.5, 0.95])
def test_the_approach_rises_monotonically_to_the_target(rate0: float, distance: float) -> None:
    """Up to R = v0 T / D = 2.5 the path never passes the target (the quintic's slope has no root inside)."""
    for ratio in (0.5, 1.0, 2.0, MONOTONE_RATIO):
        dur = ratio * distance / rate0
        p = FromState(0.0, dur, 0.0, rate0, distance)
        d = p.derivatives(np.linspace(0.0, dur, 2001))
        assert d[0].max() <= distance + 1e-9
        assert d[1].min() >= -1e-9
    # beyond it, it passes the target: the bound is tight
    dur = 1.2 * MONOTONE_RATIO * distance / rate0
    assert FromState(0.0, dur, 0.0, rate0, distance).derivatives(np.linspace(0.0, dur, 2001))[0].max() > distance


def test_approach_duration_respects_the_deceleration_bound() -> None:
    # the leap measured on ArduCopter's SITL: 1.3 m/s at 0.34 m on a 1 m take-off
    dur = approach_duration(0.66, 1.3, 3.0, 3.0)
    assert dur == pytest.approx(2.25 * 0.66 / 1.3)
    assert peak_deceleration(0.66, 1.3, dur) <= 3.0
    # slow for the nominal time: the nominal time
    assert approach_duration(0.9, 0.05, 3.0, 2.0) == 2.0
    # 1.3 m/s with 10 cm to go cannot stop there under 3 m/s^2: longer, at the bound (and it passes the target)
    tight = approach_duration(0.1, 1.3, 3.0, 2.0)
    assert peak_deceleration(0.1, 1.3, tight) <= 3.0 < peak_deceleration(0.1, 1.3, tight / 1.1)
    with pytest.raises(ParameterError, match="max_decel"):
        approach_duration(0.5, 1.0, 0.0, 1.0)


def test_spliced_switches_at_its_time() -> None:
    s = Spliced(Constant(2.0), Waypoints((0.0, 10.0), (0.0, 1.0)), 5.0)
    assert s.derivatives(4.99)[0] == 2.0 and s.derivatives(5.0)[0] == pytest.approx(0.5)
    ramp = Waypoints((0.0, 10.0), (0.0, 1.0))
    np.testing.assert_allclose(s.derivatives(np.array([1.0, 6.0]))[0], [2.0, ramp.derivatives(6.0)[0]])
    with pytest.raises(ParameterError, match="t1 > t0"):
        FromState(1.0, 1.0, 0.0, 0.0, 1.0)


def test_the_scalar_path_of_every_profile_is_its_array_path() -> None:
    """``at(t)`` (the control tick's path, no numpy) gives what ``derivatives`` gives at the same times, before,
    inside and after each profile's moves, on the waypoints themselves included."""
    profiles = [
        Constant(0.3),
        Step(0.1, -0.4, 1.0),
        Waypoints((0.0, 1.0, 2.5), (0.0, 1.0, -0.5)),
        Waypoints((0.5,), (0.2,)),
        Sinusoid(0.3, 1.5, t_start=0.5, offset=0.1, t_stop=3.0, fade=0.6),
        Sinusoid(0.2, 0.7),
        Sum((Waypoints((0.0, 2.0), (0.0, 1.0)), Sinusoid(0.1, 0.9, t_start=0.2, fade=0.3))),
        FromState(0.2, 1.4, 0.1, 0.8, 0.5),
        Spliced(Waypoints((0.0, 1.0), (0.0, 1.0)), FromState(0.6, 1.6, 0.7, 0.9, 1.2), 0.6),
    ]
    times = np.concatenate([np.linspace(-0.5, 3.5, 161), [0.0, 0.5, 1.0, 1.4, 1.6, 2.5, 3.0]])
    for p in profiles:
        arr = p.derivatives(times)
        scalar = np.array([p.at(float(t)) for t in times]).T
        np.testing.assert_allclose(scalar, arr, rtol=1e-12, atol=1e-12, err_msg=repr(p))
        np.testing.assert_allclose(p.derivatives(1.3), p.at(1.3), rtol=1e-12, atol=1e-12, err_msg=repr(p))
