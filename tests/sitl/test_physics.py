"""The plants' physics: free fall is g, hover at the hover throttle, the inner loop's step response, resting on
the ground, and each plant's hover throttle matching its model."""

from __future__ import annotations

import itertools
import math
import random
import statistics

import pytest

from sitl.geometry import euler_from_quat, quat_from_euler
from sitl.inner_loop import InnerLoop, InnerLoopParams, InnerSetpoint, _biquad
from sitl.plants.base import Actuation, RigidState
from sitl.plants.jsbsim_f450 import JsbsimF450
from sitl.plants.pvtol import PvtolParams, PvtolPlant
from sitl.plants.quad import ARDUPILOT_QUAD, PX4_SIH_QUAD, G, QuadParams, QuadPlant
from sitl.sensors import PRESETS, Sensors

DT = 0.002
# the real PX4 v1.15.4 SIH (docs/fidelity.md, "The roll step"): the roll estimate error's change over 0.1 s and 1 s
# (std, deg; roll, pitch), pooled over the boots' ulogs; the probe's 10-degree roll overshoot [%], by the attitude's
# lag (0, 4, 8 ms: the median of the boots with it), and over all boots (median, min, max)
REAL_ATT_INCREMENTS = ((0.158, 0.554), (0.076, 0.278))  # 30 boots
REAL_BY_LAG = (9.05, 11.9, 14.65)  # 18, 10 and 2 boots
REAL_OVERSHOOT = (10.35, 8.2, 15.0)  # 38 boots


def fly(plant, seconds: float, sp_of, inner: InnerLoop | None = None) -> None:  # type: ignore[no-untyped-def]
    inner = inner or InnerLoop()
    for i in range(round(seconds / DT)):
        plant.step(DT, inner.update(DT, plant.state, sp_of(i * DT), True))


def test_free_fall_is_g() -> None:
    p = QuadPlant(QuadParams(drag_linear_n_s_m=0.0, drag_quadratic_n_s2_m2=0.0))
    p.state = RigidState(pos_ned_m=(0.0, 0.0, -100.0), on_ground=False)
    for _ in range(500):
        p.step(DT, Actuation(0.0, (0.0, 0.0, 0.0), armed=False))
    assert p.state.vel_ned_m_s[2] == pytest.approx(G * 1.0, rel=1e-9)
    assert p.state.pos_ned_m[2] == pytest.approx(-100.0 + 0.5 * G * 1.0**2, abs=0.01)  # semi-implicit Euler: +g dt t/2


def test_throttle_to_thrust_is_not_linear_and_hover_is_not_half() -> None:
    p = QuadPlant()
    hover = p.hover_collective()
    assert 0.4 <= hover <= 0.6 and abs(hover - 0.5) > 0.02
    # twice the hover command is four times the weight (thrust ~ speed^2), not twice
    assert 4 * p.params.thrust_max_n * (2 * hover) ** 2 / (p.params.mass_kg * G) == pytest.approx(4.0, rel=1e-9)


def _sih_quad() -> QuadPlant:
    return QuadPlant(PX4_SIH_QUAD)


def _ardupilot_quad() -> QuadPlant:
    return QuadPlant(ARDUPILOT_QUAD)


@pytest.mark.parametrize(
    ("make", "expected"),
    [(QuadPlant, 0.554), (_sih_quad, 0.490), (_ardupilot_quad, 0.39)],
    ids=["generic", "px4-sih", "ardupilot-sim-frame"],
)
def test_real_sitl_quads_hover_where_their_models_do(make, expected: float) -> None:  # type: ignore[no-untyped-def]
    """SIH: SIH_MASS g / (4 SIH_T_MAX), thrust linear in the output; ArduPilot's SIM_Frame: hoverThrOut 0.39 on
    its thrust-linearised output; and each plant holds its height at that collective."""
    plant = make()
    assert plant.hover_collective() == pytest.approx(expected, abs=0.001)
    level = quat_from_euler(0.0, 0.0, 0.0)
    plant.state.pos_ned_m, plant.state.on_ground = (0.0, 0.0, -50.0), False
    inner = InnerLoop()
    fly(plant, 1.0, lambda t: InnerSetpoint(level, plant.hover_collective()), inner)  # motors spin up
    v0 = plant.state.vel_ned_m_s[2]
    fly(plant, 3.0, lambda t: InnerSetpoint(level, plant.hover_collective()), inner)
    assert abs(plant.state.vel_ned_m_s[2] - v0) / 3.0 < 0.01 * G


@pytest.mark.parametrize("make", [QuadPlant, PvtolPlant, JsbsimF450], ids=["quad", "pvtol", "jsbsim"])
def test_hover_throttle_matches_the_model(make) -> None:  # type: ignore[no-untyped-def]
    """Climb to ~5 m, then level at the plant's hover collective: the vertical speed stays ~0 for 5 s."""
    plant = make()
    hover = plant.hover_collective()
    level = quat_from_euler(0.0, 0.0, 0.0)
    inner = InnerLoop()
    fly(plant, 2.0, lambda t: InnerSetpoint(level, min(1.0, hover * 1.3)), inner)
    # brake the climb, then hold the hover command
    while plant.state.vel_ned_m_s[2] < -0.05:
        fly(plant, 0.02, lambda t: InnerSetpoint(level, hover * 0.7), inner)
    fly(plant, 1.0, lambda t: InnerSetpoint(level, hover), inner)
    v0 = plant.state.vel_ned_m_s[2]
    fly(plant, 5.0, lambda t: InnerSetpoint(level, hover), inner)
    accel = (plant.state.vel_ned_m_s[2] - v0) / 5.0
    assert abs(accel) < 0.03 * G, f"{plant.name}: hover {hover:.3f} leaves {accel:.3f} m/s^2"
    if make is JsbsimF450:
        assert hover == pytest.approx(0.41, abs=0.01)


@pytest.mark.parametrize("make", [QuadPlant, JsbsimF450, PvtolPlant], ids=["quad", "jsbsim", "pvtol"])
def test_inner_loop_roll_step_is_bounded_and_settles(make) -> None:  # type: ignore[no-untyped-def]
    plant = make()
    hover = plant.hover_collective()
    inner = InnerLoop()
    fly(plant, 2.0, lambda t: InnerSetpoint(quat_from_euler(0, 0, 0), hover * 1.2), inner)
    rolls = []

    def sp(t: float) -> InnerSetpoint:
        rolls.append(euler_from_quat(plant.state.q)[0])
        return InnerSetpoint(quat_from_euler(0.3, 0.0, 0.0), hover / math.cos(0.3))

    fly(plant, 1.5, sp, inner)
    assert max(rolls) < 0.3 * 1.25  # overshoot below 25 %
    t_settle = next(i for i in range(len(rolls)) if all(abs(r - 0.3) < 0.015 for r in rolls[i:])) * DT
    assert t_settle < 0.8
    if make is not PvtolPlant:
        _, pitch, yaw = euler_from_quat(plant.state.q)
        assert abs(pitch) < 0.01 and abs(yaw) < 0.02


@pytest.mark.parametrize("poles", [1, 2])
def test_inner_loop_gyro_filter_gains(poles: int) -> None:
    """The gyro low-pass the inner loop feeds back: unit gain at DC, -3 dB at its cutoff, one pole (PX4) or
    ArduPilot's two-pole Butterworth (LowPassFilter2p), which falls off twice as steeply above it (-12 dB/octave)."""
    from sitl.inner_loop import InnerLoopParams

    def gain(f_hz: float) -> float:
        loop = InnerLoop(InnerLoopParams(gyro_cutoff_hz=20.0, gyro_filter_poles=poles))
        out = [loop._filtered(DT, (math.sin(2 * math.pi * f_hz * i * DT), 0.0, 0.0))[0] for i in range(5000)]
        return max(abs(v) for v in out[2500:])

    loop = InnerLoop(InnerLoopParams(gyro_cutoff_hz=20.0, gyro_filter_poles=poles))
    dc = [loop._filtered(DT, (1.0, 0.0, 0.0))[0] for _ in range(500)][-1]
    assert dc == pytest.approx(1.0, abs=1e-6)
    # the one-pole filter is stepped (1 - exp(-w dt)), not prewarped: a little above -3 dB at its cutoff
    assert gain(20.0) == pytest.approx(math.sqrt(0.5), abs=0.04)
    # the analogue Butterworth's |H|, within what the biquad's bilinear warping takes off at 80 Hz of 500
    assert gain(80.0) == pytest.approx(1 / math.sqrt(1 + 4 ** (2 * poles)), rel=0.2)


def test_rests_on_the_ground_and_lands_without_bouncing_through() -> None:
    p = QuadPlant()
    for _ in range(2500):
        p.step(DT, Actuation(0.0, (0.0, 0.0, 0.0), armed=False))
    assert p.state.pos_ned_m == (0.0, 0.0, 0.0) and p.state.on_ground
    # dropped from 1 m with motors idle: it never goes below the ground and comes to rest on it
    p.state = RigidState(pos_ned_m=(0.0, 0.0, -1.0), on_ground=False)
    zs = []
    for _ in range(1500):
        p.step(DT, Actuation(0.0, (0.0, 0.0, 0.0), armed=True))
        zs.append(p.state.pos_ned_m[2])
    assert max(zs) <= 0.0 and zs[-1] == 0.0 and p.state.on_ground and p.state.vel_ned_m_s == (0.0, 0.0, 0.0)


def test_pvtol_plant_is_the_chapters_model_with_eps() -> None:
    """One step of the planar plant against (2.1) in SI with x = -east, phi = roll, eps in metres:
    east'' = sin(roll) T/m - eps cos(roll) roll'', up'' = cos(roll) T/m + eps sin(roll) roll'' - g."""
    eps, c, alpha, roll = 0.05, 0.6, 3.0, 0.2
    prm = PvtolParams(eps_m=eps, motor_tau_s=1e-9, drag_linear_n_s_m=0.0)
    p = PvtolPlant(prm)
    p.x = [0.0, 0.0, 5.0, 0.0, roll, 0.0]
    p.step(DT, Actuation(c, (alpha, 0.0, 0.0), armed=True))
    thrust = 2 * prm.thrust_max_n * c * c
    east_acc = math.sin(roll) * thrust / prm.mass_kg - eps * math.cos(roll) * alpha
    up_acc = math.cos(roll) * thrust / prm.mass_kg + eps * math.sin(roll) * alpha - G
    assert p.state.accel_ned_m_s2[1] == pytest.approx(east_acc, rel=1e-9)
    assert -p.state.accel_ned_m_s2[2] == pytest.approx(up_acc, rel=1e-9)
    assert p.x[5] == pytest.approx(alpha * DT, rel=1e-9)  # roll'' = u2 (as an angular acceleration)
    _, pitch, yaw = euler_from_quat(p.state.q)
    assert pitch == 0.0 and yaw == 0.0 and p.state.pos_ned_m[0] == 0.0


def test_gps_preset_error_wanders_slowly_at_its_stated_size() -> None:
    """The ``gps`` preset: a position error of tens of centimetres that wanders, horizontally with a 20 s
    correlation time (std 0.25 m), the height smooth as the real SIH's EKF2 height (std ~0.2 m, correlated ~0.7 at
    2 s and ~0 at 10 s, its rate in the velocity estimate, ~0.1 m/s), over white noise of 1 mm; sampled at 50 Hz for
    1000 s of a still vehicle."""
    sensors = Sensors(PRESETS["gps"], random.Random(5))
    still = RigidState()
    est = [sensors.measure(still, 0.02 * k) for k in range(50000)]
    north = [e.pos_ned_m[0] for e in est]
    down = [e.pos_ned_m[2] for e in est]
    assert statistics.pstdev(north) == pytest.approx(0.25, rel=0.35)
    assert statistics.pstdev(down) == pytest.approx(0.19, rel=0.3)
    # slow: one second apart the horizontal error has barely moved, a minute apart a lot
    lag1 = [b - a for a, b in zip(north, north[50:], strict=False)]
    lag60 = [b - a for a, b in zip(north, north[3000:], strict=False)]
    assert statistics.pstdev(lag1) < 0.3 * statistics.pstdev(lag60)

    def corr(x: list[float], lag: int) -> float:
        return statistics.correlation(x[:-lag], x[lag:])

    assert 0.55 <= corr(down, 100) <= 0.85 and abs(corr(down, 500)) < 0.2
    # smooth: 1-3 mm from one sample to the next (white noise 1 mm), and the velocity estimate has its rate
    steps = [b - a for a, b in itertools.pairwise(down)]
    assert statistics.pstdev(steps) < 0.004
    rate = [e.vel_ned_m_s[2] for e in est]
    assert statistics.pstdev(rate) == pytest.approx(0.08, rel=0.4)
    assert statistics.correlation(rate, [(b - a) / 0.02 for a, b in itertools.pairwise([down[0], *down])]) > 0.5


def test_gps_preset_attitude_integrates_sihs_gyro_noise() -> None:
    """The ``gps`` preset's attitude, as the real SIH's EKF2 estimate (vehicle_attitude against
    vehicle_attitude_groundtruth, airborne, docs/fidelity.md): its error changes by REAL_ATT_INCREMENTS [deg] (std)
    over 0.1 s and 1 s in roll and pitch, nearly a random walk of SIH's gyro noise (0.14 / 0.07 rad/s every 4 ms:
    0.16 / 0.08 deg over 0.1 s, 0.51 / 0.25 deg over 1 s), which the inner loop sees on its rates; 100 s at the
    physics rate, a still vehicle."""
    sensors = Sensors(PRESETS["gps"], random.Random(5), "5/attitude")
    still = RigidState()
    errs, rates = [], []
    for _ in range(50_000):
        sensors.step(DT)
        est = sensors.attitude_estimate(still)
        errs.append(euler_from_quat(est.q)[:2])
        rates.append(est.rates_frd_rad_s[0])
    assert statistics.pstdev(rates) == pytest.approx(0.14, rel=0.05)
    for axis in (0, 1):
        e = [math.degrees(x[axis]) for x in errs]
        # over 0.1 s (the roll step's rise) within 10 %; over 1 s the real one's (over whole flights, manoeuvres and
        # all) is 9 % above a random walk's, the built-in's (corrected, tau 2 s) 16 % below one: within 30 %
        for k, (lag, real, rel) in enumerate(((50, REAL_ATT_INCREMENTS[axis][0], 0.1),
                                              (500, REAL_ATT_INCREMENTS[axis][1], 0.3))):  # fmt: skip
            inc = statistics.pstdev([b - a for a, b in zip(e, e[lag:], strict=False)])
            assert inc == pytest.approx(real, rel=rel), (axis, k, inc)
    # the telemetry's attitude is the same estimate (its white noise 0.01 deg), its rates without the raw gyro noise
    told = sensors.measure(still, 100.0)
    assert abs(math.degrees(euler_from_quat(told.q)[0] - errs[-1][0])) < 0.1 and abs(told.rates_frd_rad_s[0]) < 0.03


def _px4_roll_step(sensors: str, seed: int = 0, lag: int | None = None) -> tuple[float | None, float | None]:
    """The fidelity probe's roll step (benchmarks.fidelity_probe) on the built-in PX4 flavour, in-process: hover on
    the raw collective, then a 10-degree roll setpoint; rise and overshoot from ATTITUDE at 100 Hz."""
    from benchmarks.fidelity_probe import step_response
    from tests.sitl.harness import Client, in_process

    sitl, ep = in_process(autopilot="px4", sensors=PRESETS[sensors], seed=seed, px4_attitude_lag=lag)
    sitl.set_message_interval(30, 10_000)
    gcs, hover = Client(), sitl.plant.hover_collective()

    def run(seconds: float, roll_deg: float, thrust: float) -> None:
        half = math.radians(roll_deg) / 2
        sp = gcs.msg("set_attitude_target", 0, 1, 1, 7, [math.cos(half), math.sin(half), 0, 0], 0, 0, 0, thrust)
        for i in range(round(seconds / sitl.dt_s)):
            if i % 10 == 0:  # 50 Hz, as the probe streams
                sitl.handle(sp, ep)
            sitl.step()

    run(0.3, 0.0, 0.0)
    for cmd, params in ((176, (1, 6, 0)), (400, (1,))):
        sitl.handle(gcs.msg("command_long", 1, 1, cmd, 0, *params, *[0.0] * (7 - len(params))), ep)
    run(1.0, 0.0, 0.7)
    run(3.0, 0.0, hover)
    n0, t0 = len(ep.sent), sitl.t_s
    run(2.0, 10.0, hover / math.cos(math.radians(10.0)))
    att = [(m.time_boot_ms / 1e3 - t0, math.degrees(m.roll)) for m in ep.sent[n0:] if m.get_type() == "ATTITUDE"]
    return step_response([(t, r - att[0][1]) for t, r in att], 10.0)


def test_px4_roll_step_by_attitude_lag_as_the_real_sih() -> None:
    """PX4's loop at SIH's 250 Hz, its gyro Butterworth, and EKF2's attitude as late as in the real boot
    (sitl.autopilot.px4 PX4_ATTITUDE_LAG), without the estimate's error (``mocap``): the real SIH's step rose in
    0.15-0.18 s; in eight boots of the same estimator history it overshot 8.8-9.2 % with the attitude in the step
    of its sample (seven) and 10.7 % one step late (docs/fidelity.md, "The roll step"), 1.5-1.9 points a step; the
    median of the boots of each lag REAL_BY_LAG."""
    rises, overs = zip(*(_px4_roll_step("mocap", lag=lag) for lag in (0, 1, 2)), strict=True)
    assert all(r is not None and 0.8 * 0.15 <= r <= 1.2 * 0.18 for r in rises)
    assert all(o is not None for o in overs)
    for lag, over in enumerate(overs):
        assert abs(over - REAL_BY_LAG[lag]) <= 2.0, (lag, over)
    steps = [b - a for a, b in itertools.pairwise(overs)]
    assert all(abs(d - 1.8) <= 0.5 for d in steps), steps


def test_px4_roll_step_spreads_from_boot_to_boot_as_the_real_sih() -> None:
    """With the ``gps`` preset (EKF2's attitude integrating SIH's gyro noise) and the lag drawn from each seed, the
    built-in's overshoot varies from seed to seed as the real SIH's from boot to boot: REAL_OVERSHOOT."""
    overs = sorted(o for _, o in (_px4_roll_step("gps", seed=seed) for seed in range(8)) if o is not None)
    med, lo, hi = REAL_OVERSHOOT
    assert len(overs) == 8 and abs(statistics.median(overs) - med) <= 2.0, overs
    assert overs[-1] - overs[0] >= 0.5 * (hi - lo) and lo - 2.0 <= overs[0] and overs[-1] <= hi + 2.0, overs


def test_a_slower_loop_holds_its_output_and_sees_an_older_attitude() -> None:
    """``loop_hz``: the loop samples every 1/loop_hz and holds its output; ``attitude_delay_samples``: its attitude
    error is that of the attitude so many samples before; PX4's 2nd-order Butterworth gyro filter
    (unity gain at rest, -3 dB at the cutoff)."""
    held = InnerLoop(InnerLoopParams(loop_hz=250.0, attitude_delay_samples=2))
    level, tilted = quat_from_euler(0, 0, 0), quat_from_euler(0.1, 0, 0)
    rest = RigidState((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0), False)
    sp = InnerSetpoint(tilted, 0.5)
    outs = [held.update(DT, rest, sp, True).alpha_frd_rad_s2[0] for _ in range(5)]
    assert outs[0] == 0.0 and outs[1] == outs[2] > 1.0 and outs[3] == outs[4] != outs[2]  # 2 ms steps, 4 ms loop
    # now tilted to the setpoint: for two more samples the loop still sees the level attitude and pushes on
    there = RigidState(rest.pos_ned_m, rest.vel_ned_m_s, tilted, (0.0, 0.0, 0.0), False)
    seen = [held.update(DT, there, sp, True).alpha_frd_rad_s2[0] for _ in range(8)][::2]
    assert seen[0] > 1.0 and seen[1] > 1.0 and abs(seen[3]) < 0.5
    b = InnerLoop(InnerLoopParams(gyro_cutoff_hz=40.0, gyro_filter_poles=2, d_on_raw_rates=True))
    w = [0.0, 0.0, 0.0]
    for _ in range(400):
        w = list(b._filtered(0.004, (1.0, 0.0, 0.0)))
    assert w[0] == pytest.approx(1.0, abs=1e-6)
    b0, a1, a2 = _biquad(0.004, 40.0)
    z = complex(math.cos(2 * math.pi * 40.0 * 0.004), math.sin(2 * math.pi * 40.0 * 0.004))
    gain = abs(b0 * (1 + 2 / z + 1 / z**2) / (1 + a1 / z + a2 / z**2))
    assert gain == pytest.approx(1 / math.sqrt(2), abs=1e-6)


def test_ekf3_preset_error_and_attitude_bias_as_measured_on_arducopters_sitl() -> None:
    """The ``ekf3`` preset (ArduCopter's EKF3 against its SITL's truth in a hover): a position error of 0.5 cm
    (0.3 cm vertically) wandering with ~4.5 s correlation, and an attitude estimate reading +0.11 deg roll and
    +0.10 deg pitch on a level vehicle, with 0.03 deg of noise; the inner loop's attitude carries the bias only."""
    sensors = Sensors(PRESETS["ekf3"], random.Random(3))
    still = RigidState()
    est = [sensors.measure(still, 0.1 * k) for k in range(20000)]
    north = [e.pos_ned_m[0] for e in est]
    assert statistics.pstdev(north) == pytest.approx(0.005, rel=0.3)
    assert statistics.pstdev([e.pos_ned_m[2] for e in est]) == pytest.approx(0.003, rel=0.3)
    lag1 = [b - a for a, b in zip(north, north[10:], strict=False)]
    assert statistics.pstdev(lag1) == pytest.approx(0.005 * math.sqrt(2 * (1 - math.exp(-1 / 4.5))), rel=0.2)
    rolls = [math.degrees(euler_from_quat(e.q)[0]) for e in est]
    pitches = [math.degrees(euler_from_quat(e.q)[1]) for e in est]
    assert statistics.mean(rolls) == pytest.approx(0.11, abs=0.005) and statistics.pstdev(rolls) < 0.04
    assert statistics.mean(pitches) == pytest.approx(0.10, abs=0.005)
    roll, pitch, _ = euler_from_quat(sensors.attitude_estimate(still).q)
    assert math.degrees(roll) == pytest.approx(0.11, abs=1e-6) and math.degrees(pitch) == pytest.approx(0.10, abs=1e-6)
    assert Sensors(PRESETS["mocap"], random.Random(3)).attitude_estimate(still) is still


def test_inner_loop_integrates_on_the_ground_only_when_asked() -> None:
    """PX4 keeps its rate integrators still while landed; ArduCopter runs them from the end of its spool-up
    (``integrate_on_ground``), so that what holds the estimate from its target on the ground winds them up."""
    tilted = quat_from_euler(0.05, 0.0, 0.0)
    for asked in (False, True):
        inner = InnerLoop()
        resting = RigidState(on_ground=True)
        for _ in range(500):
            inner.update(DT, resting, InnerSetpoint(tilted, 0.3, integrate_on_ground=asked), True)
        assert (inner._integ[0] > 0.1) is asked


def test_ekf3_estimate_climbs_while_the_ground_holds_the_vehicle() -> None:
    """ArduCopter SITL's ground holds the vehicle while its upward speed builds (``ground_release_m_s``); EKF3's
    estimate climbs at 0.17 of that hidden speed meanwhile (-0.2 m/s at -1.13 m/s, 10 cm by the leap in its
    dataflash log), and is back on the truth within ~1 s of the leap."""
    sensors = Sensors(PRESETS["ekf3"], random.Random(1))
    still = RigidState()
    for k in range(550):  # the held speed ramping to 1.1 m/s over 1.1 s
        sensors.ground_held(DT, 1.1 * k / 550)
    est = sensors.measure(still, 1.1)
    assert -est.vel_ned_m_s[2] == pytest.approx(0.17 * 1.1, abs=0.01)
    assert -est.pos_ned_m[2] == pytest.approx(0.17 * 0.5 * 1.1 * 1.1, abs=0.015)
    for _ in range(500):
        sensors.ground_held(DT, 0.0)
    assert sensors.held_climb == (0.0, 0.0)
    mocap = Sensors(PRESETS["mocap"], random.Random(1))
    mocap.ground_held(DT, 1.0)
    assert mocap.held_climb == (0.0, 0.0)  # a preset without held_seen shows nothing of it
