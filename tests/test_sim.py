"""Closed-loop simulation: global convergence on a grid, eps through the Olfati-Saber coordinates, sampled data
with the chapter's backward differences and noise, tracking, and the integrator itself."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_mav.control import (
    Gains,
    Sinusoid,
    Trajectory,
    altitude_law,
    roll_law,
    waypoints,
)
from pvtol_mav.model import pvtol_rhs
from pvtol_mav.sim import simulate

Y_REF = 1.0


def convergence_grid() -> np.ndarray:
    """|x0| up to 50, |phi0| up to 1.2 rad, nonzero x', y', phi'; y0 below and above the target.

    At |phi0| = 1.2 the roll rate points back towards level: rolling on to 1.45 rad makes u1 = (r1 + 1)/cos(p)
    throw the vehicle sideways at ~15 units/time, and with certified gains the way back is at most d = 0.053
    per unit time, ~4e4 time units: covered by the proof, too long for a test.
    """
    rows = []
    for x in (-50.0, 0.0, 50.0):
        for phi in (-1.2, -0.6, 0.0, 0.6, 1.2):
            phi_dots = (-0.5 * np.sign(phi),) if abs(phi) > 1.0 else (-0.5, 0.5)
            for phi_dot in phi_dots:
                for x_dot in (-1.0, 1.0):
                    for y, y_dot in ((0.0, 1.0), (3.0, -1.0)):
                        rows.append([x, x_dot, y, y_dot, phi, phi_dot])
    return np.array(rows)


@pytest.mark.slow
@pytest.mark.parametrize("eps", [0.0, 0.1, 0.3])
def test_certified_gains_converge_from_the_grid(certified: Gains, eps: float) -> None:
    grid = convergence_grid()
    assert len(grid) == 96
    r = simulate(
        grid,
        certified,
        duration=4200.0,
        dt=0.2,
        reference=Trajectory.hover(0.0, Y_REF),
        eps=eps,
        record_every=100,
    )
    final = r.states[-1]
    assert np.abs(final[:, 0]).max() < 1e-3  # |x|
    assert np.abs(final[:, 4]).max() < 1e-3  # |phi|
    assert np.abs(final[:, 2] - Y_REF).max() < 1e-3  # y -> y_ref
    assert np.abs(final[:, [1, 3, 5]]).max() < 1e-3  # at rest
    assert r.max_abs_u2.max() <= certified.a * (1 + 1e-12)  # |u2| <= a at every step
    assert np.isfinite(r.states).all()


def test_batch_equals_one_at_a_time(certified: Gains) -> None:
    rng = np.random.default_rng(11)
    x0 = rng.uniform(-2, 2, size=(5, 6))
    batch = simulate(x0, certified, duration=20.0, dt=0.02, period=0.1, estimator="backward", eps=0.1)
    for i in range(5):
        one = simulate(x0[i], certified, duration=20.0, dt=0.02, period=0.1, estimator="backward", eps=0.1)
        np.testing.assert_allclose(batch.states[:, i], one.states, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.u2[:, i], one.u2, rtol=0, atol=1e-12)
        assert batch.max_abs_u2[i] == one.max_abs_u2


def test_zero_order_hold_and_rk4_match_an_exact_integration(certified: Gains) -> None:
    """Sampled every T = 0.2 and held: each hold interval integrated by scipy at rtol 1e-11 agrees to 1e-8."""
    x0 = np.array([1.0, 0.2, 0.5, -0.1, 0.3, -0.2])
    r = simulate(x0, certified, duration=10.0, dt=0.01, period=0.2, reference=Trajectory.hover(0.0, Y_REF))
    s = x0.copy()
    for k in range(50):
        u1 = altitude_law(*map(float, (s[2], s[3], s[4])), certified, Y_REF)
        u2 = roll_law(*map(float, (s[0], s[1], s[4], s[5])), certified)
        sol = solve_ivp(pvtol_rhs, (0, 0.2), s, args=(u1, u2), rtol=1e-11, atol=1e-13)
        s = sol.y[:, -1]
        np.testing.assert_allclose(r.states[(k + 1) * 20], s, rtol=0, atol=1e-8)


def test_record_every_keeps_the_maxima_of_every_step(certified: Gains) -> None:
    x0 = [3.0, 0.0, 0.0, 0.0, 0.9, 0.4]
    full = simulate(x0, certified, duration=30.0, dt=0.01)
    thin = simulate(x0, certified, duration=30.0, dt=0.01, record_every=97)
    assert thin.max_abs_phi == full.max_abs_phi and thin.max_abs_u2 == full.max_abs_u2
    idx = (thin.t / 0.01).round().astype(int)
    np.testing.assert_array_equal(thin.states, full.states[idx])
    assert thin.t[-1] == pytest.approx(30.0)


def _rms_after(r: object, t0: float) -> tuple[float, float]:
    m = r.t > t0  # type: ignore[attr-defined]
    ex = r.error_x[m]  # type: ignore[attr-defined]
    ey = r.error_y[m]  # type: ignore[attr-defined]
    return float(np.sqrt(np.mean(ex**2))), float(np.sqrt(np.mean(ey**2)))


def test_chapter_sampling_with_backward_differences_and_noise(certified: Gains) -> None:
    """T = 0.22 (71 ms with L0 = 1 m), positions measured with noise, velocities by backward differences."""
    x0 = [1.0, 0.0, 0.0, 0.2, 0.3, 0.0]
    r = simulate(
        x0, certified, duration=300.0, period=0.22, dt=0.011, estimator="backward", noise_std=0.005, seed=4,
        reference=Trajectory.hover(0.0, Y_REF),
    )  # fmt: skip
    assert np.isfinite(r.states).all()
    assert r.max_abs_phi < 0.35 and r.max_abs_u2 <= certified.a
    rms_x, rms_y = _rms_after(r, 150.0)
    assert rms_x < 0.03 and rms_y < 0.01  # a neighbourhood of the target
    # without noise it converges
    clean = simulate(x0, certified, duration=300.0, period=0.22, dt=0.011, estimator="backward",
                     reference=Trajectory.hover(0.0, Y_REF))  # fmt: skip
    assert abs(clean.error_x[-1]) < 1e-4 and abs(clean.error_y[-1]) < 1e-4


def test_filtered_derivative_beats_backward_difference_under_noise(certified: Gains) -> None:
    x0 = [0.3, 0.0, 0.8, 0.0, 0.1, 0.0]
    rms: dict[str, list[float]] = {"backward": [], "filtered": []}
    for name in rms:
        for seed in range(3):
            r = simulate(x0, certified, duration=200.0, period=0.22, dt=0.011, estimator=name, noise_std=0.01,
                         seed=seed, reference=Trajectory.hover(0.0, Y_REF))  # fmt: skip
            rms[name].append(_rms_after(r, 100.0)[0])
    assert np.mean(rms["filtered"]) < 0.8 * np.mean(rms["backward"])


def test_measurement_delay_still_converges(certified: Gains) -> None:
    r = simulate([0.5, 0, 0, 0, 0.2, 0], certified, duration=200.0, dt=0.01, period=0.1, delay=0.2,
                 estimator="backward", reference=Trajectory.hover(0.0, Y_REF))  # fmt: skip
    assert abs(r.error_x[-1]) < 1e-3 and abs(r.error_y[-1]) < 1e-3


def test_takeoff_hover_landing_profile_is_followed_exactly_in_altitude(tuned: Gains) -> None:
    """Starting on the reference, the altitude error obeys e'' + a1 e' + a2 e = 0 with e(0) = 0: it stays 0,
    up to the zero-order hold, which holds the reference's acceleration over each step (an O(dt) error)."""
    alt = waypoints([(0.0, 0.0), (10.0, 1.0), (30.0, 1.0), (40.0, 0.0)])
    traj = Trajectory(Sinusoid(0.3, 20.0, t_start=12.0), alt)
    r = simulate([0, 0, 0, 0, 0, 0], tuned, duration=45.0, dt=0.01, reference=traj)
    assert np.abs(r.error_y).max() < 5e-4
    assert r.y[np.searchsorted(r.t, 20.0)] == pytest.approx(1.0, abs=5e-4)
    assert r.y[-1] == pytest.approx(0.0, abs=5e-4)


def test_horizontal_trajectory_tracking(tuned: Gains, certified: Gains) -> None:
    """A lateral sinusoid (amplitude 0.5, period 20) at hover altitude: feed-forward plus feedback track it."""
    traj = Trajectory(Sinusoid(0.5, 20.0, t_start=0.0), waypoints([(0.0, Y_REF)]))
    for g, tol in ((tuned, 2e-3), (certified, 2e-3)):
        r = simulate([0, 0.5 * 2 * np.pi / 20, Y_REF, 0, 0, 0], g, duration=80.0, dt=0.01, reference=traj)
        m = r.t > 40.0
        assert np.abs(r.error_x[m]).max() < tol
        assert np.abs(r.phi[m] - r.phi_ref[m]).max() < tol


def test_lateral_step_with_tuned_gains(tuned: Gains) -> None:
    r = simulate([0, 0, Y_REF, 0, 0, 0], tuned, duration=40.0, dt=0.01, period=0.05,
                 reference=Trajectory.hover(2.0, Y_REF))  # fmt: skip
    assert r.settling_time(0.05) < 15.0
    assert r.max_abs_phi < tuned.c + tuned.b  # bounded tilt
    assert abs(r.error_x[-1]) < 1e-3


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"x0": [0, 0, 0]}, r"x0 must have shape \(6,\) or \(N, 6\)"),
        ({"x0": [np.nan, 0, 0, 0, 0, 0]}, "x0 must be finite"),
        ({"duration": 0.0}, "duration must be"),
        ({"period": -0.1}, "period must be"),
        ({"estimator": "magic"}, "estimator must be 'exact' or one of"),
        ({"noise_std": (0.1, 0.2)}, "noise_std must be one number or three"),
        ({"noise_std": -1.0}, "noise_std must be"),
        ({"delay": -1.0}, "delay must be"),
        ({"record_every": 0}, "record_every must be"),
    ],
)
def test_bad_arguments_are_named(certified: Gains, kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"x0": [0, 0, 0, 0, 0, 0], "duration": 1.0, **kwargs}
    x0 = args.pop("x0")
    with pytest.raises(ValueError, match=message):
        simulate(x0, certified, **args)  # type: ignore[arg-type]


def test_scalar_reference_paths_equal_the_array_paths() -> None:
    from pvtol_mav.control import Constant, Step, Sum, smooth_step

    profiles = [
        Constant(0.3),
        Step(0.0, 1.0, 2.0),
        waypoints([(0.0, 0.0), (3.0, 1.0), (5.0, 1.0), (7.5, -0.5)]),
        Sinusoid(0.4, 3.0, t_start=1.0, offset=0.2),
        Sinusoid(0.4, 3.0, t_start=1.0, offset=0.2, t_stop=7.0, fade=1.5),
        Sinusoid(0.4, 3.0, t_start=1.0, t_stop=4.0, fade=1.5),
        Sum((smooth_step(0.0, 1.0, 1.0, 2.0), Sinusoid(0.1, 2.0))),
    ]
    ts = np.linspace(-1.0, 9.0, 101)
    for prof in profiles:
        arr = prof.derivatives(ts)
        for i, t in enumerate(ts):
            np.testing.assert_allclose(prof.derivatives(float(t)), arr[:, i], rtol=1e-9, atol=1e-12)


def test_faded_sinusoid_has_continuous_velocity_acceleration_and_jerk() -> None:
    """With a fade the sinusoid leaves and rejoins its offset at rest: across 1e-6 of time no derivative up to the
    jerk moves by more than 1e-4 (without the fade the velocity jumps by 2 pi A / P), and each derivative is the
    numerical derivative of the one before (central differences, to 1e-5)."""
    s = Sinusoid(0.5, 8.0, t_start=2.0, offset=0.1, t_stop=18.0, fade=4.0)
    for t_edge in (2.0, 6.0, 14.0, 18.0):
        before, after = s.derivatives(t_edge - 1e-6), s.derivatives(t_edge + 1e-6)
        np.testing.assert_allclose(after[:4], before[:4], atol=1e-4)
    np.testing.assert_allclose(s.derivatives(0.0), [0.1, 0, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(s.derivatives(20.0), [0.1, 0, 0, 0, 0], atol=1e-15)
    t = np.linspace(0.0, 20.0, 20001)
    d, h = s.derivatives(t), t[1] - t[0]
    for k in range(1, 5):
        np.testing.assert_allclose((d[k - 1][2:] - d[k - 1][:-2]) / (2 * h), d[k][1:-1], atol=1e-5 * 8.0**k)
    # the middle is the plain sinusoid
    mid = np.linspace(6.0, 14.0, 9)
    plain = Sinusoid(0.5, 8.0, t_start=2.0, offset=0.1)
    np.testing.assert_allclose(s.derivatives(mid), plain.derivatives(mid), atol=1e-12)
    abrupt = Sinusoid(0.5, 8.0, t_start=2.0).derivatives(np.array([2.0 - 1e-9, 2.0]))
    assert abrupt[1, 1] - abrupt[1, 0] == pytest.approx(2 * np.pi * 0.5 / 8.0, rel=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"t_stop": 1.0}, "t_stop must be > t_start"), ({"t_stop": 10.0, "fade": 6.0}, "fade must be in"),
     ({"fade": -1.0}, "fade must be in"), ({"fade": float("nan")}, "fade must be a finite")],
)  # fmt: skip
def test_bad_sinusoid_fades_are_named(kwargs: dict[str, float], message: str) -> None:
    from pvtol_mav.errors import ParameterError

    with pytest.raises(ParameterError, match=message):
        Sinusoid(0.5, 8.0, t_start=2.0, **kwargs)
