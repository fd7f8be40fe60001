"""The emulated autopilots' vocabulary: MAVLink's constants they use (from pymavlink's generated enums), what a
mode flies, the kinds of event, and a flavour's constants as a table (``FlavourTable``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from pvtol_mav.link.dialects.base import FORCE_ARM_DISARM

# MAV_RESULT
ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED: int = mavlink.MAV_RESULT_DENIED
UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
FAILED: int = mavlink.MAV_RESULT_FAILED
# MAV_LANDED_STATE
LANDED_ON_GROUND: int = mavlink.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR: int = mavlink.MAV_LANDED_STATE_IN_AIR
LANDED_TAKEOFF: int = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDED_LANDING: int = mavlink.MAV_LANDED_STATE_LANDING
# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK; THRUST_BODY_SET is newer than pymavlink's dialect)
IGNORE_ROLL_RATE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
IGNORE_PITCH_RATE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
IGNORE_YAW_RATE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
THRUST_BODY_SET: int = getattr(mavlink, "ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET", 32)
THROTTLE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATTITUDE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
FORCE_ARM = FORCE_ARM_DISARM  # the service's own (link/dialects/base.py)
SEVERITY_WARNING: int = mavlink.MAV_SEVERITY_WARNING
SEVERITY_INFO: int = mavlink.MAV_SEVERITY_INFO

COMPID: int = mavlink.MAV_COMP_ID_AUTOPILOT1  # the emulated autopilot's component
FlavourName = Literal["px4", "ardupilot"]
PlantName = Literal["quad", "pvtol", "jsbsim"]
StickSource = Literal["rc", "joystick"]  # where PX4 takes the pilot's sticks from (COM_RC_IN_MODE)
# what a mode flies, whatever the flavour calls it
Behaviour = Literal["stabilized", "althold", "poshold", "land", "offboard"]
EventKind = Literal["mode", "arming", "failsafe", "landing", "takeoff", "refused", "boot"]


@dataclass(frozen=True)
class Param:
    """A quantity the flavour keeps in its parameter ``name``, divided by ``divisor`` for the unit it is used in."""

    name: str
    divisor: float = 1.0


Quantity = float | Param  # a constant, or what a parameter says


@dataclass(frozen=True)
class FlavourTable:
    """A flavour's constants as data: its HEARTBEAT autopilot (MAV_AUTOPILOT), the COMMAND_ACK result of a refused
    arming (MAV_RESULT), the mode it boots in, lands in and holds in, what each of its modes flies (in the order
    the flavour lists them: the offboard modes come in that order), and the quantities its parameters set."""

    name: FlavourName
    mav_autopilot: int
    arm_refusal_result: int
    initial_mode: str
    land_mode: str
    hold_mode: str
    behaviours: Mapping[str, Behaviour]
    offboard_timeout_s: Quantity  # setpoints older than this in an offboard mode are lost
    land_speed_m_s: Quantity = 0.7
    stick_tilt_max_deg: Quantity = 35.0  # full stick's lean in the stick-stabilised modes
    disarm_after_landing_s: Quantity = 2.0
    disarm_preflight_s: Quantity = 10.0  # armed without a take-off

    @property
    def offboard_modes(self) -> tuple[str, ...]:
        return tuple(m for m, b in self.behaviours.items() if b == "offboard")
