"""What the offboard layer needs to know of an autopilot flavour."""

from __future__ import annotations

import asyncio
from typing import Any

from pymavlink.dialects.v20.common import MAV_CMD_COMPONENT_ARM_DISARM, MAVLINK_MSG_ID_DISTANCE_SENSOR

from pvtol_mav.link.dialects.sticks import RcConvention, StickMap, build_stick_map, channel_numbers, map_params
from pvtol_mav.link.samples import VehicleStatus

# SET_ATTITUDE_TARGET type_mask bits
IGNORE_BODY_RATES = 1 | 2 | 4
THROTTLE_IGNORE = 64
ATTITUDE_IGNORE = 128

MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_RC_CHANNELS = 65
MSG_MANUAL_CONTROL = 69
MSG_EXTENDED_SYS_STATE = 245
MSG_EKF_STATUS_REPORT = 193
MSG_SYS_STATUS = 1
MSG_ESTIMATOR_STATUS = 230
MSG_DISTANCE_SENSOR: int = MAVLINK_MSG_ID_DISTANCE_SENSOR

# streams an autopilot may send on the service's link that no flight reads (control.unused_streams)
UNUSED_STREAMS = {31: "ATTITUDE_QUATERNION", 33: "GLOBAL_POSITION_INT", 74: "VFR_HUD", 147: "BATTERY_STATUS",
                  242: "HOME_POSITION"}  # fmt: skip

FORCE_ARM_DISARM = 21196  # COMPONENT_ARM_DISARM param2: arm or disarm whatever the checks (MAVLink has no enum)


class Dialect:
    """Base: a flavour overrides the names, the mode numbers and what ``thrust`` means."""

    name = "generic"
    hover_param = ""
    #: True: the SET_ATTITUDE_TARGET ``thrust`` is the collective as sent; the autopilot does not compensate tilt.
    tilt_compensated_by_autopilot = False
    #: how pymavlink's PARAM_VALUE carries integers
    bytewise_ints = True
    #: the message that carries the estimator's flags, and its id
    estimator_message = "ESTIMATOR_STATUS"
    estimator_msg_id = MSG_ESTIMATOR_STATUS
    #: the roll loop's parameters ``inner_loop`` reads: ``attitude_p`` makes the attitude gain of some, the rest
    #: are reported
    inner_params: tuple[str, ...] = ()
    #: the pilot's sticks: the autopilot's names and defaults of its RC map and calibration (``sticks.py``), and
    #: the messages that carry the sticks as it reads them (asked for in ``sticks`` mode)
    rc_convention: RcConvention | None = None
    stick_messages: tuple[int, ...] = (MSG_RC_CHANNELS,)
    #: what of its default streams no flight reads, and whether ``control.unused_streams = "auto"`` turns them off
    unused_streams: dict[int, str] = UNUSED_STREAMS
    quiet_by_default = False

    def is_offboard(self, status: VehicleStatus) -> bool:
        raise NotImplementedError

    def mode_name(self, status: VehicleStatus) -> str:
        raise NotImplementedError

    async def enter_offboard(self, link: Any) -> None:
        raise NotImplementedError

    async def land(self, link: Any) -> None:
        raise NotImplementedError

    async def hold(self, link: Any) -> None:
        raise NotImplementedError

    async def arm(self, link: Any) -> None:
        await link.command(MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self, link: Any, force: bool = False) -> None:
        await link.command(MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_ARM_DISARM if force else 0)

    async def configure(self, link: Any) -> list[str]:
        """Read what the flavour needs (thrust meaning); lines for the log."""
        return []

    def thrust_field(self, collective: float, climb_rate_m_s: float) -> float:
        """The ``thrust`` field to send for a collective [0..1] (or, in climb-rate semantics, a climb rate)."""
        return collective

    def type_mask(self) -> int:
        return IGNORE_BODY_RATES

    def attitude_p(self, params: dict[str, float]) -> float | None:
        """The roll attitude loop's gain [1/s] from the parameters read (None: not known)."""
        return None

    async def inner_loop(self, link: Any) -> dict[str, float]:
        """The roll loop's parameters as the autopilot has them (those it does not have are left out), asked for
        together: each PARAM_VALUE names its parameter, so the reads need not wait for one another, and on a
        lossy link their retries overlap."""

        return await read_optional(link, self.inner_params)

    async def stick_map(self, link: Any, pitch_channel: int | None = None, yaw_channel: int | None = None) -> StickMap:
        """The pilot's pitch and yaw sticks as the autopilot reads them: its channel map, then those channels'
        calibration, from its parameters, read as the roll loop's are; ``pitch_channel``/``yaw_channel`` override
        its map. A parameter not answered: the autopilot's documented default, named in the map's notes."""
        conv = self.rc_convention
        if conv is None:
            raise NotImplementedError(f"{self.name}: no RC convention")
        overrides = (pitch_channel, yaw_channel)
        read = await read_optional(link, map_params(conv))
        numbers = dict.fromkeys(n for n in channel_numbers(conv, read, overrides) if n)
        read.update(await read_optional(link, [p for n in numbers for p in conv.channel_params(n)]))
        return build_stick_map(conv, read, overrides)


async def read_optional(link: Any, names: tuple[str, ...] | list[str]) -> dict[str, float]:
    """The parameters ``names`` as the autopilot has them, those it does not answer left out; asked for together
    (each PARAM_VALUE names its parameter)."""

    async def one(name: str) -> float | None:
        try:
            return float(await link.read_param(name, timeout_s=1.0, tries=2))
        except Exception:  # an autopilot without the parameter: the caller's default
            return None

    values = await asyncio.gather(*(one(n) for n in names))
    return {n: v for n, v in zip(names, values, strict=True) if v is not None}
