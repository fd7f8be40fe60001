"""What the emulated autopilot's estimator reports: the sensors' view of the true state, as late as the sensor
model says, with the boot's dead-reckoning drift; whether its position is valid; its flags."""

from __future__ import annotations

import math
from typing import Any

from sitl.autopilot.base import Autopilot
from sitl.autopilot.vocabulary import FlavourName
from sitl.boot import BootTimeline
from sitl.plants.base import Plant, RigidState
from sitl.sensors import Sensors
from sitl.telemetry import EKF_FLAGS


class Estimate:
    """The estimate of ``plant``'s state. ``latency_s``: how old the sensors' state is; ``dropouts``: (start, length)
    [sim s] of the sensor dropouts (no valid position)."""

    def __init__(self, sensors: Sensors, boot: BootTimeline, autopilot: Autopilot, plant: Plant, flavour: FlavourName,
                 latency_s: float, dropouts: tuple[tuple[float, float], ...]) -> None:  # fmt: skip
        self.sensors = sensors
        self.boot = boot
        self.autopilot = autopilot
        self.plant = plant
        self.flavour = flavour
        self.latency_s = latency_s
        self.dropouts = dropouts
        self.history: list[tuple[float, RigidState]] = []  # for sensor latency

    def record(self, t_s: float) -> None:
        """After a physics step: the true state at ``t_s``, kept as long as the latency needs it."""
        lat = self.latency_s
        if lat > 0.0:
            self.history.append((t_s, _copy(self.plant.state)))
            while len(self.history) > 1 and self.history[1][0] <= t_s - lat:
                self.history.pop(0)

    def measured(self, t_s: float) -> RigidState:
        """The state as the sensors report it, ``latency_s`` old, plus the boot's dead-reckoning drift."""
        s = self.sensors.measure(self.history[0][1] if self.history else self.plant.state, t_s)
        if self.boot.done(t_s):
            return s
        off = self.boot.position_offset(t_s)
        if off == (0.0, 0.0, 0.0):
            return s
        pos = (s.pos_ned_m[0] + off[0], s.pos_ned_m[1] + off[1], s.pos_ned_m[2] + off[2])
        return RigidState(pos, s.vel_ned_m_s, s.q, s.rates_frd_rad_s, s.on_ground, s.accel_ned_m_s2)

    def position_valid(self, t_s: float) -> bool:
        if any(s <= t_s < s + d for s, d in self.dropouts):
            return False
        return self.autopilot.has_position(t_s)

    def extra(self, names: list[str], t_s: float, collective: float) -> dict[str, Any]:
        """What the messages ``names`` need beyond the state: whether the estimate is valid, the estimator's flags
        (the boot's; the aligning ones in a sensor dropout), the collective, and, for SYS_STATUS only (its arming
        check is not free), the pre-arm verdict (its MAV_SYS_STATUS_PREARM_CHECK health bit, as both autopilots
        set it)."""
        valid = self.position_valid(t_s)
        flags = self.boot.stage(t_s).flags
        if not valid and self.autopilot.has_position(t_s):
            flags = EKF_FLAGS[self.flavour][1]
        extra: dict[str, Any] = {"position_valid": valid, "collective": collective, "estimator_flags": flags}
        if "SYS_STATUS" in names:
            ap = self.autopilot
            extra["prearm_ok"] = ap.armed or ap.check_arm(t_s) is None
        if "DISTANCE_SENSOR" in names and self.flavour == "px4":
            extra["range"] = self.true_range()
        return extra

    def true_range(self) -> tuple[float, float, float]:
        """SIH's rangefinder: (slant range along the body's down axis to flat ground at z = 0, its min, its max)
        [m], exact (simulator_sih/sih.cpp: -z / dcm_z(2))."""
        s = self.plant.state
        x, y = s.q[1], s.q[2]
        down_z = 1.0 - 2.0 * (x * x + y * y)  # the body's down axis, its NED down component: cos(roll) cos(pitch)
        d = -s.pos_ned_m[2] / down_z if down_z > 1e-3 else math.inf
        p = self.autopilot.params
        return d, p["SIH_DISTSNSR_MIN"], p["SIH_DISTSNSR_MAX"]


def _copy(s: RigidState) -> RigidState:
    return RigidState(s.pos_ned_m, s.vel_ned_m_s, s.q, s.rates_frd_rad_s, s.on_ground, s.accel_ned_m_s2)
