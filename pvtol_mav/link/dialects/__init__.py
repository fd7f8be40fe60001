"""One small module per autopilot flavour: its modes, arming, thrust meaning and message intervals."""

from __future__ import annotations

from pymavlink.dialects.v20.common import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4

from pvtol_mav.link.dialects.ardupilot import ArduPilotDialect
from pvtol_mav.link.dialects.base import Dialect
from pvtol_mav.link.dialects.px4 import Px4Dialect


def dialect_for(autopilot: int | str) -> Dialect:
    """By name (``px4``, ``ardupilot``) or by the HEARTBEAT's ``autopilot`` field."""
    if autopilot in ("px4", MAV_AUTOPILOT_PX4):
        return Px4Dialect()
    if autopilot in ("ardupilot", MAV_AUTOPILOT_ARDUPILOTMEGA):
        return ArduPilotDialect()
    raise ValueError(f"autopilot must be px4 or ardupilot (HEARTBEAT autopilot 12 or 3), got {autopilot!r}")


__all__ = ["ArduPilotDialect", "Dialect", "Px4Dialect", "dialect_for"]
