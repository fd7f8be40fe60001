"""Sensor models: what the autopilot's estimator would report, with noise and bias, by preset."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sitl.geometry import Quat, Vec3, quat_from_euler, quat_mul
from sitl.plants.base import RigidState


@dataclass(frozen=True)
class SensorModel:
    """Standard deviations and biases of the state estimate [SI]; ``latency_s`` delays it."""

    pos_std_m: float = 0.001
    vel_std_m_s: float = 0.005
    att_std_rad: float = math.radians(0.1)
    rate_std_rad_s: float = 0.005
    pos_bias_m: Vec3 = (0.0, 0.0, 0.0)
    latency_s: float = 0.0


PRESETS: dict[str, SensorModel] = {
    "none": SensorModel(0.0, 0.0, 0.0, 0.0),
    # a motion-capture system feeding the autopilot's estimator
    "mocap": SensorModel(),
    # the chapter's quad experiment: a Polhemus magnetic tracker over RS232
    "polhemus": SensorModel(pos_std_m=0.005, vel_std_m_s=0.03, att_std_rad=math.radians(0.3), latency_s=0.01),
    # the chapter's PVTOL: a camera at 1 cm = 2.5-5 px, 40 ms per frame
    "vision": SensorModel(pos_std_m=0.004, vel_std_m_s=0.05, att_std_rad=math.radians(0.5), latency_s=0.04),
}


class Sensors:
    def __init__(self, model: SensorModel, rng: random.Random) -> None:
        self.model = model
        self.rng = rng

    def measure(self, s: RigidState) -> RigidState:
        m = self.model
        g = self.rng.gauss
        if m.pos_std_m == m.vel_std_m_s == m.att_std_rad == m.rate_std_rad_s == 0.0 and m.pos_bias_m == (0, 0, 0):
            return s
        pos = tuple(p + b + g(0.0, m.pos_std_m) for p, b in zip(s.pos_ned_m, m.pos_bias_m, strict=True))
        vel = tuple(v + g(0.0, m.vel_std_m_s) for v in s.vel_ned_m_s)
        dq: Quat = quat_from_euler(g(0.0, m.att_std_rad), g(0.0, m.att_std_rad), g(0.0, m.att_std_rad))
        rates = tuple(r + g(0.0, m.rate_std_rad_s) for r in s.rates_frd_rad_s)
        return RigidState(
            (pos[0], pos[1], pos[2]),
            (vel[0], vel[1], vel[2]),
            quat_mul(s.q, dq),
            (rates[0], rates[1], rates[2]),
            s.on_ground,
            s.accel_ned_m_s2,
        )
