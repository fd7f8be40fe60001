"""A 6-DOF X-frame quadrotor: quaternion attitude, four motors with first-order lag and thrust ~ speed^2, drag,
wind, and ground contact.

Motor numbering and directions follow PX4's quad X: 1 front right (CCW), 2 rear left (CCW), 3 front left (CW),
4 rear right (CW). A motor command ``c`` in [0, 1] sets the normalised rotor speed (with lag ``motor_tau_s``); its
thrust is ``thrust_max_n * speed^2``, so throttle -> thrust is not linear, as on a real vehicle. The collective
command has PX4's raw meaning (each motor's base command), optionally linearised by ``thr_mdl_fac`` as PX4's
THR_MDL_FAC does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sitl.geometry import Vec3, euler_from_quat, quat_from_euler, quat_normalize, rotate
from sitl.plants.base import Actuation, RigidState

G = 9.80665


@dataclass(frozen=True, slots=True)
class QuadParams:
    """Physical parameters [SI]. Defaults: a 1.5 kg, 450 mm class quad; hover collective ~0.55."""

    mass_kg: float = 1.5
    arm_m: float = 0.225
    inertia_kg_m2: Vec3 = (0.029, 0.029, 0.055)
    thrust_max_n: float = 12.0  # per motor, at full speed
    yaw_moment_m: float = 0.016  # rotor drag torque / thrust
    motor_tau_s: float = 0.03
    idle_command: float = 0.05
    drag_linear_n_s_m: float = 0.25
    drag_quadratic_n_s2_m2: float = 0.05
    rotational_damping: float = 0.002  # [N m s/rad]
    thr_mdl_fac: float = 0.0  # PX4's THR_MDL_FAC: 0 raw command, 1 thrust-linear
    # > 0: ArduPilot's SITL ground, which holds a resting vehicle in place while its upward speed builds, until it
    # would rise 1 mm in one of its physics steps (~1.2 m/s at 1200 Hz): it then leaps off at that speed [m/s]
    ground_release_m_s: float = 0.0
    linear_motors: bool = False  # thrust = thrust_max_n * speed (PX4's SIH), not * speed^2

    def __post_init__(self) -> None:
        for name in ("mass_kg", "arm_m", "thrust_max_n", "motor_tau_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"QuadParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.thr_mdl_fac <= 1.0:
            raise ValueError(f"QuadParams.thr_mdl_fac must be in [0, 1], got {self.thr_mdl_fac!r}")


# The real SITLs' quads, each number from the simulator's own source:
# - ArduPilot (libraries/SITL/SIM_Frame.h, ``struct Model default_model``): mass 3.0 kg, diagonal_size 0.35 m (the
#   motors that far from the centre: SIM_Motor.cpp Motor::setup_params, position = diagonal_size (cos, sin) of the
#   motor's angle; ``--model quad`` is a plus frame, roll from the two side motors 0.35 m out, which this X plant
#   matches with arm 0.35 / sqrt 2: the same roll torque per thrust difference), hoverThrOut 0.39 (the thrust per
#   motor follows: 4 T_max 0.39 = m g with thrust-linear output, MOT_THST_EXPO as the SITL's motors are mixed);
#   inertia as SIM_Frame.cpp estimates it when the model gives none ("50% of mass on ring around center": Ixx = Iyy
#   = m/4 (d/2)^2, Izz = m/2 (d/2)^2, with half the diagonal); drag from refSpd 15.08 m/s at refAngle 45 deg
#   (m g tan 45 = c v^2: c = 0.129 N s^2/m^2). Motor lag: SIM_Motor has none, only a slew limit on the command
#   (slew_max 150 /s: full range in 7 ms): a 2 ms lag here, one physics step. (ArduCopter's 2 Hz collective
#   filter is the autopilot's, in sitl.autopilot.ac_poscontrol, not the motors'.)
# - PX4 SIH (src/modules/simulation/simulator_sih/sih_params.c): SIH_MASS 1.0 kg, SIH_IXX/IYY 0.025, SIH_IZZ
#   0.030 kg m^2, SIH_T_MAX 5.0 N per motor, thrust linear in the output (sih.cpp: T = T_MAX u), SIH_L_ROLL 0.2 m
#   moment arm (arm 0.2 sqrt 2), SIH_Q_MAX 0.1 N m (yaw moment / thrust 0.02 m), SIH_T_TAU 0.05 s, SIH_KDV 1.0
#   N s/m linear drag, SIH_KDW 0.025 N m s/rad rotational damping.
ARDUPILOT_QUAD = QuadParams(
    mass_kg=3.0, arm_m=0.35 / math.sqrt(2.0),
    inertia_kg_m2=(3.0 / 4 * 0.175**2, 3.0 / 4 * 0.175**2, 3.0 / 2 * 0.175**2), thrust_max_n=3.0 * G / (4 * 0.39),
    yaw_moment_m=0.0175, motor_tau_s=0.002, drag_linear_n_s_m=0.0, drag_quadratic_n_s2_m2=0.129, thr_mdl_fac=1.0,
)  # fmt: skip
PX4_SIH_QUAD = QuadParams(
    mass_kg=1.0, arm_m=0.2 * math.sqrt(2.0), inertia_kg_m2=(0.025, 0.025, 0.030), thrust_max_n=5.0,
    yaw_moment_m=0.02, motor_tau_s=0.05, drag_linear_n_s_m=1.0, drag_quadratic_n_s2_m2=0.0, rotational_damping=0.025,
    linear_motors=True,
)  # fmt: skip


def collective_to_command(c: float, fac: float) -> float:
    """PX4's thrust model: with factor ``fac`` the command ``u`` solves ``c = (1 - fac) u + fac u^2``, so that a
    thrust ~ speed^2 motor gives thrust linear in ``c`` when ``fac = 1``."""
    c = min(max(c, 0.0), 1.0)
    if fac <= 0.0:
        return c
    a = 1.0 - fac
    return (-a + math.sqrt(a * a + 4.0 * fac * c)) / (2.0 * fac)


@dataclass
class QuadPlant:
    """The quad's physics; ``step`` at a fixed rate (500 Hz by default in the SITL)."""

    params: QuadParams = field(default_factory=QuadParams)
    state: RigidState = field(default_factory=RigidState)
    name: str = "quad"
    motor_speed: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    motor_command: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    held_up_m_s: float = 0.0  # the upward speed a ground that holds the vehicle (ground_release_m_s) hides

    def mass_kg(self) -> float:
        return self.params.mass_kg

    def hover_collective(self) -> float:
        """Collective whose thrust equals the weight: ``4 T_max u^2 = m g`` (``4 T_max u`` with linear motors)
        mapped back through the thrust model."""
        p = self.params
        ratio = p.mass_kg * G / (4.0 * p.thrust_max_n)
        u = ratio if p.linear_motors else math.sqrt(ratio)
        return (1.0 - p.thr_mdl_fac) * u + p.thr_mdl_fac * u * u

    def place(self, north_m: float = 0.0, east_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        """Put the vehicle at rest on the ground."""
        self.state = RigidState((north_m, east_m, 0.0), (0.0, 0.0, 0.0), quat_from_euler(0.0, 0.0, yaw_rad))

    def _motor_commands(self, act: Actuation) -> list[float]:
        p = self.params
        if not act.armed:
            return [0.0, 0.0, 0.0, 0.0]
        jx, jy, jz = p.inertia_kg_m2
        wx, wy, wz = self.state.rates_frd_rad_s
        ax, ay, az = act.alpha_frd_rad_s2
        # torque demand: J alpha + omega x J omega
        tx = jx * ax + (jz - jy) * wy * wz
        ty = jy * ay + (jx - jz) * wz * wx
        tz = jz * az + (jy - jx) * wx * wy
        u = collective_to_command(act.collective, p.thr_mdl_fac)
        base = p.thrust_max_n * (u if p.linear_motors else u * u)  # per motor
        a = p.arm_m / math.sqrt(2.0)
        # allocation: tau_x = a(-T1 + T2 + T3 - T4), tau_y = a(T1 - T2 + T3 - T4), tau_z = k(T1 + T2 - T3 - T4)
        rx, ry, rz = tx / (4 * a), ty / (4 * a), tz / (4 * p.yaw_moment_m)
        thrusts = (base - rx + ry + rz, base + rx - ry + rz, base + rx + ry - rz, base - rx - ry - rz)
        lo, inv, linear = p.idle_command, 1.0 / p.thrust_max_n, p.linear_motors
        out = []
        for t in thrusts:
            c = (t * inv if linear else math.sqrt(t * inv)) if t > 0.0 else 0.0
            out.append(1.0 if c > 1.0 else (lo if c < lo else c))
        return out

    def step(self, dt_s: float, act: Actuation, wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0)) -> None:
        p = self.params
        s = self.state
        cmds = self._motor_commands(act)
        self.motor_command = cmds
        k = min(1.0, dt_s / p.motor_tau_s)
        sp = self.motor_speed
        for i in range(4):
            sp[i] += (cmds[i] - sp[i]) * k
        if p.linear_motors:
            t1, t2, t3, t4 = (p.thrust_max_n * w for w in sp)
        else:
            t1, t2, t3, t4 = (p.thrust_max_n * w * w for w in sp)
        total = t1 + t2 + t3 + t4
        a = p.arm_m / math.sqrt(2.0)
        tau = (a * (-t1 + t2 + t3 - t4), a * (t1 - t2 + t3 - t4), p.yaw_moment_m * (t1 + t2 - t3 - t4))

        # translational: thrust along -z body, gravity, drag on the air-relative velocity
        q = s.q
        fx, fy, fz = rotate(q, (0.0, 0.0, -total))
        vx, vy, vz = s.vel_ned_m_s
        vz -= self.held_up_m_s
        rvx, rvy, rvz = vx - wind_ned_m_s[0], vy - wind_ned_m_s[1], vz - wind_ned_m_s[2]
        speed = math.sqrt(rvx * rvx + rvy * rvy + rvz * rvz)
        cd = p.drag_linear_n_s_m + p.drag_quadratic_n_s2_m2 * speed
        m = p.mass_kg
        acc = ((fx - cd * rvx) / m, (fy - cd * rvy) / m, (fz - cd * rvz) / m + G)

        # rotational: J w' = tau - w x J w - c w
        jx, jy, jz = p.inertia_kg_m2
        wx, wy, wz = s.rates_frd_rad_s
        c = p.rotational_damping
        dwx = (tau[0] - (jz - jy) * wy * wz - c * wx) / jx
        dwy = (tau[1] - (jx - jz) * wz * wx - c * wy) / jy
        dwz = (tau[2] - (jy - jx) * wx * wy - c * wz) / jz
        wx, wy, wz = wx + dwx * dt_s, wy + dwy * dt_s, wz + dwz * dt_s

        # semi-implicit Euler: velocities first, then positions and attitude with the new velocities
        vx, vy, vz = vx + acc[0] * dt_s, vy + acc[1] * dt_s, vz + acc[2] * dt_s
        px, py, pz = s.pos_ned_m
        px, py, pz = px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s
        qw, qx, qy, qz = q
        h = 0.5 * dt_s
        q = quat_normalize(
            (
                qw + h * (-qx * wx - qy * wy - qz * wz),
                qx + h * (qw * wx + qy * wz - qz * wy),
                qy + h * (qw * wy - qx * wz + qz * wx),
                qz + h * (qw * wz + qx * wy - qy * wx),
            )
        )
        on_ground = False
        held = p.ground_release_m_s > 0.0 and s.on_ground and 0.0 < -vz < p.ground_release_m_s
        self.held_up_m_s = -vz if held else 0.0
        if held:
            pz = vz = 0.0
        if pz >= 0.0:
            # ground contact: no sinking, no bounce; resting (thrust below weight) levels the frame on its legs
            pz = 0.0
            if vz > 0.0:
                vz = 0.0
            if total < m * G or held:
                on_ground = True
                px, py = s.pos_ned_m[0], s.pos_ned_m[1]  # resting: its feet hold it (the wind does not slide it)
                vx = vy = vz = 0.0
                _, _, yaw = euler_from_quat(q)
                q = quat_from_euler(0.0, 0.0, yaw)
                wx = wy = 0.0
                wz *= 0.5
            if on_ground:
                # the ground takes the weight; a ground that holds a vehicle (ArduPilot's SIM_Aircraft) leaves the
                # accelerometers the upward acceleration (it zeroes only accel_earth.z > 0)
                acc = (0.0, 0.0, min(0.0, acc[2])) if held else (0.0, 0.0, 0.0)
        s.pos_ned_m = (px, py, pz)
        s.vel_ned_m_s = (vx, vy, vz)
        s.q = q
        s.rates_frd_rad_s = (wx, wy, wz)
        s.on_ground = on_ground
        s.accel_ned_m_s2 = acc
