"""What the laws follow after lift-off: the mission's references, until a landing or a new target is planned in
flight (an operator's land or target, a failsafe's landing). Mission time [s] from the start of the take-off."""

from __future__ import annotations

import math

from pvtol_mav.control.pvtol import FeedForward
from pvtol_mav.control.reference import Constant, Trajectory, Waypoints
from pvtol_mav.offboard.mission import LAND_TARGET_M, Mission, reference_at
from pvtol_mav.offboard.states import Phase

LAND_M_S = 0.3  # a landing planned in flight descends at this rate ...
LAND_MIN_S = 2.0  # ... over this long at least
TARGET_MOVE_S = 3.0  # a new target is reached over this long


class Plan:
    def __init__(self, mission: Mission, target_hold_s: float) -> None:
        """``target_hold_s``: how long a new target is held before the landing (the mission's hover time)."""
        self.mission = mission
        self.target_hold_s = target_hold_s
        self._traj: Trajectory | None = None
        self.land_end_s = math.inf  # the planned landing's end [mission s]
        self._target_until = -math.inf

    def restart(self) -> None:
        """The mission's references again (a new lift-off)."""
        self._traj, self.land_end_s, self._target_until = None, math.inf, -math.inf

    @property
    def replanned(self) -> bool:
        """A landing or a target was planned in flight."""
        return self._traj is not None

    def reference(self, t_m: float) -> tuple[Phase, FeedForward, float, float]:
        """The phase, the laws' feed-forward and the reference lateral and up positions [m] at ``t_m``."""
        if self._traj is not None:
            ff, lat, up = reference_at(self._traj, t_m, self.mission.scaling)
            if t_m < self._target_until:
                return Phase.TARGET, ff, lat, up
            return (Phase.LAND if t_m < self.land_end_s else Phase.TOUCHDOWN), ff, lat, up
        ff, lat, up = self.mission.at(t_m)
        return self.mission.phase_at(t_m), ff, lat, up

    def ended(self, t_m: float) -> bool:
        """The references have ended (the mission's, or a landing planned in flight)."""
        return t_m >= min(self.mission.phases[-1].end_s, self.land_end_s)

    def land_from(self, t_m: float, lat_m: float, up_m: float) -> float:
        """Land from ``(lat_m, up_m)`` at ``t_m``: a smooth descent holding the lateral position; its duration [s]."""
        L0, T0 = self.mission.scaling.length_m, self.mission.scaling.time_s
        dur = max(LAND_MIN_S, (up_m - LAND_TARGET_M) / LAND_M_S)
        self._traj = Trajectory(
            Constant(-lat_m / L0), Waypoints((t_m / T0, (t_m + dur) / T0), (up_m / L0, LAND_TARGET_M / L0))
        )
        self.land_end_s = t_m + dur
        self._target_until = -math.inf
        return dur

    def target(self, t_m: float, lateral_m: float | None, altitude_m: float | None) -> tuple[float, float]:
        """Move from the reference at ``t_m`` to a new lateral position and/or altitude over ``TARGET_MOVE_S``, hold
        it for ``target_hold_s``, then land; the target ``(lateral, up)`` [m]."""
        _, _, lat0, up0 = self.reference(t_m)
        lat1 = lat0 if lateral_m is None else lateral_m
        up1 = up0 if altitude_m is None else altitude_m
        L0, T0 = self.mission.scaling.length_m, self.mission.scaling.time_s
        t1, t2 = t_m + TARGET_MOVE_S, t_m + TARGET_MOVE_S + self.target_hold_s
        t3 = t2 + max(LAND_MIN_S, (up1 - LAND_TARGET_M) / LAND_M_S)
        self._traj = Trajectory(
            Waypoints((t_m / T0, t1 / T0), (-lat0 / L0, -lat1 / L0)),
            Waypoints((t_m / T0, t1 / T0, t2 / T0, t3 / T0), (up0 / L0, up1 / L0, up1 / L0, LAND_TARGET_M / L0)),
        )
        self.land_end_s = t3
        self._target_until = t2
        return lat1, up1
