"""JSBSim's F450 quadcopter (shipped with the ``jsbsim`` wheel) flown by the SITL's inner loop.

JSBSim works in feet, pounds and slugs inside; this wrapper speaks SI, NED and FRD. The motors are driven
through ``fcs/cmdFR_ext_nd``, ``fcs/cmdAL_ext_nd``, ``fcs/cmdFL_ext_nd``, ``fcs/cmdAR_ext_nd`` (0..1); the
collective command is each motor's base command (hover about 0.41 for this model), and the inner loop's
angular-acceleration demand is mixed through a linearised thrust slope of the DJI 9450 propellers.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from sitl.geometry import Vec3, quat_from_euler
from sitl.plants.base import Actuation, RigidState

FT = 0.3048
SLUG_FT2 = 1.35582  # [kg m^2]
MOTORS = ("FR", "AL", "FL", "AR")
# body FRD positions [m] (JSBSim structural frame: x aft, y right) and spin sense of each motor
ARM = 0.1651
POS = {"FR": (ARM, ARM), "AL": (-ARM, -ARM), "FL": (ARM, -ARM), "AR": (-ARM, ARM)}
SENSE = {"FR": 1.0, "AL": 1.0, "FL": -1.0, "AR": -1.0}
REST_AGL_FT = 0.494  # height of the centre of gravity when the F450 rests on its gear


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


@dataclass
class JsbsimF450:
    """Wraps ``jsbsim.FGFDMExec``; created lazily so that importing the SITL does not need JSBSim."""

    name: str = "jsbsim"
    state: RigidState = field(default_factory=RigidState)
    thrust_slope_n: float = 10.9  # dT/dcmd per motor near hover [N per unit command]
    yaw_moment_m: float = 0.016
    hover: float = 0.406  # measured: level flight at this command holds altitude (tests/sitl/test_physics.py)
    _fdm: Any = None
    _dt: float = 0.0
    _lat0: float = 0.0
    _lon0: float = 0.0
    _inertia: Vec3 = (0.019, 0.019, 0.025)
    _mass: float = 1.4

    def _open(self, dt_s: float) -> None:
        try:
            import jsbsim
        except ImportError as exc:  # an extra: JSBSim has x86-64 wheels only
            raise ValueError("the jsbsim plant needs JSBSim: pip install 'pvtol-mav[jsbsim]' (x86-64)") from exc

        jsbsim.FGJSBBase().debug_lvl = 0  # type: ignore[no-untyped-call]
        with _quiet_stdout():  # JSBSim prints its banner and model warnings on the C++ stdout
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            if not fdm.load_model("F450"):
                raise RuntimeError("JSBSim could not load the F450 model")
            fdm.set_dt(dt_s)
            fdm.load_ic("initGrnd", True)
            fdm["ic/h-agl-ft"] = REST_AGL_FT
            fdm["ic/psi-true-deg"] = 0.0
            if not fdm.run_ic():
                raise RuntimeError("JSBSim could not initialise the F450")
        fdm["propulsion/set-running"] = -1
        self._fdm, self._dt = fdm, dt_s
        self._lat0 = math.radians(fdm["position/lat-geod-deg"])
        self._lon0 = math.radians(fdm["position/long-gc-deg"])
        self._inertia = (
            fdm["inertia/ixx-slugs_ft2"] * SLUG_FT2,
            fdm["inertia/iyy-slugs_ft2"] * SLUG_FT2,
            fdm["inertia/izz-slugs_ft2"] * SLUG_FT2,
        )
        self._mass = fdm["inertia/mass-slugs"] * 14.5939
        self._read()

    def mass_kg(self) -> float:
        return self._mass

    def hover_collective(self) -> float:
        return self.hover

    def step(self, dt_s: float, act: Actuation, wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0)) -> None:
        if self._fdm is None:
            self._open(dt_s)
        fdm = self._fdm
        if act.armed:
            jx, jy, jz = self._inertia
            tx, ty, tz = (j * a for j, a in zip((jx, jy, jz), act.alpha_frd_rad_s2, strict=True))
            for m in MOTORS:
                x, y = POS[m]
                # tau_x = -sum y T, tau_y = sum x T, tau_z = sum sense k T: least-squares split over 4 motors
                dt_ = (-y * tx / (4 * ARM * ARM) + x * ty / (4 * ARM * ARM)) / 1.0
                dt_ += SENSE[m] * tz / (4 * self.yaw_moment_m)
                fdm[f"fcs/cmd{m}_ext_nd"] = min(1.0, max(0.05, act.collective + dt_ / self.thrust_slope_n))
        else:
            for m in MOTORS:
                fdm[f"fcs/cmd{m}_ext_nd"] = 0.0
        fdm["atmosphere/wind-north-fps"] = wind_ned_m_s[0] / FT
        fdm["atmosphere/wind-east-fps"] = wind_ned_m_s[1] / FT
        fdm["atmosphere/wind-down-fps"] = wind_ned_m_s[2] / FT
        fdm.run()
        before = self.state.vel_ned_m_s
        self._read()
        # the kinematic acceleration over the step (what an accelerometer minus gravity shows)
        v = self.state.vel_ned_m_s
        self.state.accel_ned_m_s2 = (
            ((v[0] - before[0]) / dt_s, (v[1] - before[1]) / dt_s, (v[2] - before[2]) / dt_s)
            if dt_s > 0.0
            else (0.0, 0.0, 0.0)
        )

    def _read(self) -> None:
        f = self._fdm
        lat, lon = math.radians(f["position/lat-geod-deg"]), math.radians(f["position/long-gc-deg"])
        r = 6_378_137.0
        north = (lat - self._lat0) * r
        east = (lon - self._lon0) * r * math.cos(self._lat0)
        agl = (f["position/h-agl-ft"] - REST_AGL_FT) * FT  # 0 when resting on its gear
        s = self.state
        s.pos_ned_m = (north, east, -agl)
        s.vel_ned_m_s = (
            f["velocities/v-north-fps"] * FT,
            f["velocities/v-east-fps"] * FT,
            f["velocities/v-down-fps"] * FT,
        )
        s.q = quat_from_euler(f["attitude/phi-rad"], f["attitude/theta-rad"], f["attitude/psi-rad"])
        s.rates_frd_rad_s = (f["velocities/p-rad_sec"], f["velocities/q-rad_sec"], f["velocities/r-rad_sec"])
        on_ground = bool(f["gear/unit[0]/WOW"]) and agl < 0.01
        s.on_ground = on_ground
