"""The chapter's planar PVTOL (2.1) in SI units, in the east-up plane of NED, with epsilon.

Chapter -> vehicle: ``x`` is west (``-east``) and ``phi`` is the roll angle, so that (2.1) reads, per unit mass,
``east'' = sin(roll) T/m - eps cos(roll) roll''`` and ``up'' = cos(roll) T/m + eps sin(roll) roll'' - g`` with
``eps`` in metres. Two thrusters (left, right) at ``arm_m`` with first-order lag and thrust ~ command^2, as the
quad's motors. It reports pitch and yaw as zero and north as zero; it takes the same setpoints as the quad (the
inner loop's roll demand is realised, pitch and yaw demands are ignored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sitl.geometry import Vec3, quat_from_euler
from sitl.plants.base import Actuation, RigidState
from sitl.plants.quad import G, collective_to_command


@dataclass(frozen=True, slots=True)
class PvtolParams:
    mass_kg: float = 1.0
    arm_m: float = 0.2
    inertia_kg_m2: float = 0.02
    thrust_max_n: float = 16.0  # per thruster
    motor_tau_s: float = 0.03
    idle_command: float = 0.05
    drag_linear_n_s_m: float = 0.2
    eps_m: float = 0.0
    thr_mdl_fac: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass_kg", "arm_m", "inertia_kg_m2", "thrust_max_n", "motor_tau_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PvtolParams.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass
class PvtolPlant:
    params: PvtolParams = field(default_factory=PvtolParams)
    state: RigidState = field(default_factory=RigidState)
    name: str = "pvtol"
    # (east, v_east, up, v_up, roll, roll_rate) [SI]
    x: list[float] = field(default_factory=lambda: [0.0] * 6)
    speed: list[float] = field(default_factory=lambda: [0.0, 0.0])  # left, right

    def mass_kg(self) -> float:
        return self.params.mass_kg

    def hover_collective(self) -> float:
        p = self.params
        u = math.sqrt(p.mass_kg * G / (2.0 * p.thrust_max_n))
        return (1.0 - p.thr_mdl_fac) * u + p.thr_mdl_fac * u * u

    def step(self, dt_s: float, act: Actuation, wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0)) -> None:
        p = self.params
        e, ve, h, vh, r, w = self.x
        if act.armed:
            u = collective_to_command(act.collective, p.thr_mdl_fac)
            base = p.thrust_max_n * u * u
            d = p.inertia_kg_m2 * act.alpha_frd_rad_s2[0] / (2.0 * p.arm_m)
            cmds = [
                min(1.0, max(p.idle_command, math.sqrt(max(base + d, 0.0) / p.thrust_max_n))),  # left
                min(1.0, max(p.idle_command, math.sqrt(max(base - d, 0.0) / p.thrust_max_n))),  # right
            ]
        else:
            cmds = [0.0, 0.0]
        k = min(1.0, dt_s / p.motor_tau_s)
        for i in range(2):
            self.speed[i] += (cmds[i] - self.speed[i]) * k
        tl, tr = (p.thrust_max_n * s * s for s in self.speed)
        thrust = tl + tr
        roll_acc = p.arm_m * (tl - tr) / p.inertia_kg_m2  # left stronger rolls right
        m = p.mass_kg
        sr, cr = math.sin(r), math.cos(r)
        drag = p.drag_linear_n_s_m * (ve - wind_ned_m_s[1]) / m
        ae = sr * thrust / m - p.eps_m * cr * roll_acc - drag
        ah = cr * thrust / m + p.eps_m * sr * roll_acc - G - p.drag_linear_n_s_m * vh / m
        w += roll_acc * dt_s
        ve += ae * dt_s
        vh += ah * dt_s
        e += ve * dt_s
        h += vh * dt_s
        r += w * dt_s
        on_ground = False
        if h <= 0.0:
            h = 0.0
            vh = max(vh, 0.0)
            if thrust < m * G:
                on_ground = True
                ve = vh = 0.0
                r = w = 0.0
                ae = ah = 0.0
        self.x = [e, ve, h, vh, r, w]
        s = self.state
        s.pos_ned_m = (0.0, e, -h)
        s.vel_ned_m_s = (0.0, ve, -vh)
        s.q = quat_from_euler(r, 0.0, 0.0)
        s.rates_frd_rad_s = (w, 0.0, 0.0)
        s.on_ground = on_ground
        s.accel_ned_m_s2 = (0.0, ae, -ah)
