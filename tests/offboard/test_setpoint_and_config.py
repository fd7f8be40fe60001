"""The mapping from (u1, u2) to setpoints, the plane's axes, and the configuration's errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pvtol_mav.config import ConfigError, load_config
from pvtol_mav.link.samples import AttitudeSample, PositionSample, SampleError
from pvtol_mav.offboard.frames import PlaneFrame, plane_state
from pvtol_mav.offboard.setpoint import (
    InnerLoopModel,
    Limits,
    Setpoint,
    SetpointError,
    build_setpoint,
    collective_for,
    quaternion,
)
from sitl.geometry import euler_from_quat
from sitl.inner_loop import InnerLoop, InnerSetpoint
from sitl.plants.quad import QuadPlant

ROOT = Path(__file__).resolve().parents[2]


def _sp(**kw: float) -> Setpoint:
    args = {"u1": 1.0, "u2_rad_s2": 0.0, "roll_rad": 0.0, "roll_rate_rad_s": 0.0, "pitch_sp_rad": 0.0,
            "yaw_sp_rad": 0.0, "hover": 0.55, "model_factor": 0.0, "limits": Limits(), "inner": InnerLoopModel(),
            "level_thrust": False, "p_rad": 1.0, **kw}  # fmt: skip
    return build_setpoint(**args)  # type: ignore[arg-type]


def test_thrust_through_the_hover_thrust_and_the_motor_model() -> None:
    assert collective_for(1.0, 0.55, 0.0) == pytest.approx(0.55, rel=1e-12)
    # thrust ~ command^2 (THR_MDL_FAC = 0): 1.21 x weight needs 1.1 x the hover command
    assert collective_for(1.21, 0.55, 0.0) == pytest.approx(0.605, rel=1e-12)
    assert collective_for(1.2, 0.3, 1.0) == pytest.approx(0.36, rel=1e-12)  # thrust-linear
    # limits enforced; never a negative or above-limit collective
    assert _sp(u1=5.0).thrust == Limits().thrust_max and _sp(u1=-2.0).thrust == Limits().thrust_min


def test_level_thrust_is_not_divided_by_cos_twice() -> None:
    """Where the autopilot divides by cos(tilt) itself, the service sends u1 cos(sigma_p(phi)) = r1 + 1."""
    phi = 0.3
    u1 = 1.0 / math.cos(phi)  # (2.8) with r1 = 0
    own = _sp(u1=u1, roll_rad=phi, level_thrust=True, model_factor=1.0, hover=0.3)
    assert own.thrust == pytest.approx(0.3, rel=1e-9)


def test_roll_setpoint_realises_u2_on_an_attitude_rate_inner_loop() -> None:
    """Fly the SITL's quad and inner loop with the mapping: the measured roll acceleration follows u2."""
    plant, inner = QuadPlant(), InnerLoop()
    hover = plant.hover_collective()
    for _ in range(1000):
        plant.step(0.002, inner.update(0.002, plant.state, InnerSetpoint(quaternion(0, 0, 0), hover * 1.1), True))
    model = InnerLoopModel(att_p=6.5, rate_bandwidth=22.0)
    u2 = 2.0  # [rad/s^2]
    rates = []
    for _ in range(60):  # 0.12 s
        roll, _, _ = euler_from_quat(plant.state.q)
        sp = _sp(u2_rad_s2=u2, roll_rad=roll, roll_rate_rad_s=plant.state.rates_frd_rad_s[0], inner=model)
        plant.step(0.002, inner.update(0.002, plant.state, InnerSetpoint(sp.q, hover), True))
        rates.append(plant.state.rates_frd_rad_s[0])
    accel = (rates[-1] - rates[30]) / (29 * 0.002)
    assert accel == pytest.approx(u2, rel=0.3)


def test_setpoints_that_must_not_be_sent() -> None:
    with pytest.raises(SetpointError, match="non-finite"):
        Setpoint((1.0, 0.0, 0.0, 0.0), math.nan, 0.0, 0.0, 0.0, 0.0, 0.5)
    with pytest.raises(SetpointError, match="not unit"):
        Setpoint((0.9, 0.0, 0.0, 0.0), 0.5, 0.0, 0.0, 0.0, 0.0, 0.5)
    with pytest.raises(SetpointError, match="outside"):
        Setpoint((1.0, 0.0, 0.0, 0.0), 1.5, 0.0, 0.0, 0.0, 0.0, 0.5)
    assert abs(_sp(roll_rad=2.0, roll_rate_rad_s=5.0).roll_rad) <= Limits().tilt_max_rad


def test_plane_axes_follow_the_takeoff_heading() -> None:
    f = PlaneFrame(10.0, 20.0, -1.0, math.pi / 2)  # facing east: the lateral axis points south
    assert f.lateral_m(9.0, 20.0) == pytest.approx(1.0)
    assert f.along_m(10.0, 23.0) == pytest.approx(3.0)
    n, e, d = f.ned_of(1.0, 2.0, 3.0)
    assert (n, e, d) == pytest.approx((9.0, 23.0, -3.0))
    st = plane_state(
        f, PositionSample(1.0, 9.0, 20.0, -3.0, -1.0, 0.0, -0.5), AttitudeSample(1.0, 0.1, 0, 0, 0.2, 0, 0)
    )
    x = st.chapter(__import__("pvtol_mav.model.units", fromlist=["Scaling"]).Scaling(1.0))
    assert x[0] == pytest.approx(-1.0) and x[2] == pytest.approx(2.0) and x[4] == 0.1


def test_samples_reject_non_finite_values() -> None:
    with pytest.raises(SampleError, match="LOCAL_POSITION_NED"):
        PositionSample(1.0, math.nan, 0, 0, 0, 0, 0)
    with pytest.raises(SampleError, match="ATTITUDE rates"):
        AttitudeSample(1.0, 0, 0, 0, math.inf, 0, 0)


def test_examples_load(tmp_path: Path) -> None:
    for f in sorted((ROOT / "examples").glob("*.toml")):
        load_config(f)
    c = load_config(ROOT / "examples" / "chapter-71ms.toml")
    assert c.flight.control.period_s == 0.071 and c.flight.control.estimator == "backward"
    assert c.flight.mission.takeoff_alt_m == 0.20


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[control]\nperiod_s = 5\n", r"control.period_s must be in \[0.004, 0.5\]"),
        ("[control]\nestimator = 'kalman'\n", "control.estimator must be one of"),
        ("[mission]\ntakeof_alt_m = 1\n", r"unknown key mission.takeof_alt_m \(did you mean mission.takeoff_alt_m\?\)"),
        ("[missions]\n", r"unknown section \[missions\] \(did you mean \[mission\]\?\)"),
        ("[vehicle]\nhover_thrust = 'guess'\n", "vehicle.hover_thrust must be"),
        ("[gains]\na = 1\nb = 1\nc = 1\nd = 1\ntuned = false\n", "gains violate 2.53, 2.54"),
        ("[gains]\nc = -1\n", r"gains.c must be in \(0, 1e6\], got -1"),
        ("[gains]\ndesign_c = 0.3\n", "phibar<1/7"),
        ("[link]\nautopilot = 'inav'\n", "link.autopilot must be auto, px4 or ardupilot"),
        ("[failsafe]\ntelemetry_timeout_s = 0\n", "failsafe.telemetry_timeout_s"),
        ("not = toml = at all", "not valid TOML"),
    ],
)
def test_bad_configuration_names_the_key(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "flight.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(f)


def test_certified_gains_may_be_declared_untuned(tmp_path: Path) -> None:
    f = tmp_path / "flight.toml"
    f.write_text("[gains]\ndesign_c = 0.13\ntuned = false\n")
    c = load_config(f)
    assert c.flight.control.gains.violations(1e-3) == [] and not c.flight.control.gains_tuned
