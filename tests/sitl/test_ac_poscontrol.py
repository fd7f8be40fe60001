"""The ArduPilot flavour's vertical controller and land detector (sitl/autopilot/ac_poscontrol.py), as ArduCopter's
AC_PosControl U axis and Copter::update_land_detector run them."""

from __future__ import annotations

import itertools
import math

import pytest

from sitl.autopilot.ac_poscontrol import LandDetector, UController, inv_sqrt_controller, sqrt_controller
from sitl.plants.base import RigidState

G = 9.80665
DT = 0.002


class _Column:
    """A vertical point mass whose thrust is ``throttle / hover * m g`` (up positive), for the closed loop."""

    def __init__(self, hover: float) -> None:
        self.hover, self.up, self.v, self.a = hover, 0.0, 0.0, 0.0

    def state(self) -> RigidState:
        s = RigidState((0.0, 0.0, -self.up), (0.0, 0.0, -self.v), on_ground=False)
        s.accel_ned_m_s2 = (0.0, 0.0, -self.a)
        return s

    def step(self, throttle: float, kick_m_s: float = 0.0) -> None:
        self.a = G * (throttle / self.hover - 1.0)
        self.v += self.a * DT + kick_m_s
        self.up += self.v * DT


@pytest.mark.parametrize("p", [0.0, 1.0, 3.0])
@pytest.mark.parametrize("out", [-2.5, -0.4, 0.3, 1.5])
def test_inv_sqrt_controller_inverts_the_sqrt_controller(p: float, out: float) -> None:
    err = inv_sqrt_controller(out, p, 1.0)
    if p == 0.0:
        err = math.copysign(err, out)
    assert sqrt_controller(err, p, 1.0, 0.0) == pytest.approx(out, rel=1e-9)


def test_climb_rate_is_shaped_within_the_acceleration_and_jerk_limits_and_tracked() -> None:
    col, uc = _Column(0.39), UController(0.39)
    uc.init(col.state(), 0.39)
    vd, ad = [], []
    for k in range(int(8.0 / DT)):
        col.step(uc.update(DT, 1.0 if k * DT < 4.0 else 0.0, col.state()))
        vd.append(uc.vel_desired_m_s)
        ad.append(uc.accel_desired_m_s2)
    assert max(abs(a) for a in ad) <= 1.0 + 1e-9  # WPNAV_ACCEL_Z 100 cm/s^2
    assert max(abs(b - a) for a, b in itertools.pairwise(ad)) / DT <= 5.0 + 1e-6  # PSC_JERK_Z 5 m/s^3
    assert vd[int(3.0 / DT)] == pytest.approx(1.0, abs=1e-3)
    assert col.v == pytest.approx(0.0, abs=0.02)
    # the vehicle follows the shaped profile: where the desired position went, within 2 cm
    assert col.up == pytest.approx(uc.pos_desired_m, abs=0.02)


def test_the_desired_position_remembers_a_dip_and_the_vehicle_returns_to_it() -> None:
    """A holding climb-rate demand (0) keeps the height it had: a 0.5 m/s downward kick is flown back up."""
    col, uc = _Column(0.39), UController(0.39)
    col.up = 1.0
    uc.init(col.state(), 0.39)
    for k in range(int(5.0 / DT)):
        col.step(uc.update(DT, 0.0, col.state()), kick_m_s=-0.5 if k == 100 else 0.0)
        if k == 300:
            assert col.up < 0.97  # it dipped
    assert col.up == pytest.approx(1.0, abs=0.005)


def test_throttle_sits_at_its_lower_limit_when_the_target_keeps_descending_on_the_ground() -> None:
    uc = UController(0.39)
    ground = RigidState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), on_ground=True)
    uc.init(ground, 0.39)
    t_limit = None
    for k in range(int(3.0 / DT)):
        uc.update(DT, -0.5, ground, ignore_descent_limit=True)
        if uc.limit < 0 and t_limit is None:
            t_limit = k * DT
    assert t_limit is not None and 0.2 <= t_limit <= 1.5  # ArduCopter's SITL: ~0.6 s after the touchdown
    assert uc.throttle == 0.0


def test_land_detector_needs_one_second_still_at_the_lower_limit() -> None:
    det, rest = LandDetector(), RigidState(on_ground=True)
    assert not any(det.update(DT, rest, True) for _ in range(int(0.99 / DT)))
    assert not det.update(DT, rest, False)  # the motors leave the limit: the count starts again
    assert not any(det.update(DT, rest, True) for _ in range(int(0.99 / DT)))
    assert any(det.update(DT, rest, True) for _ in range(int(0.05 / DT)))
    falling = RigidState(vel_ned_m_s=(0.0, 0.0, 1.5), on_ground=False)
    det.reset()
    assert not any(det.update(DT, falling, True) for _ in range(int(2.0 / DT)))  # descending at 1.5 m/s: no
