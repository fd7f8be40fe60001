"""The MAVLink messages the service reads, as types: what the link hands its subscribers (:class:`Message`) and the
fields the service reads of each kind (pymavlink's generated classes have these attributes; the protocols name
them for the type checker, so that a misspelt field or a wrong kind is an error before flight, not an
``AttributeError`` in one).

The link's edge (``connection.LinkBase``) speaks :class:`Message`; a reader narrows one to its kind with the kind's
:class:`Kind`: ``LOCAL_POSITION_NED.of(msg)`` (None unless it is one) or, in a branch on ``get_type()`` already
taken, ``LOCAL_POSITION_NED.cast(msg)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar, cast


class Message(Protocol):
    """Any decoded MAVLink message (a pymavlink ``MAVLink_message``)."""

    def get_type(self) -> str: ...

    def get_msgId(self) -> int: ...  # noqa: N802 - pymavlink's name

    def get_srcSystem(self) -> int: ...  # noqa: N802

    def get_srcComponent(self) -> int: ...  # noqa: N802

    def get_seq(self) -> int: ...

    def get_msgbuf(self) -> bytearray: ...


class Heartbeat(Message, Protocol):
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int


class LocalPositionNed(Message, Protocol):
    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


class Attitude(Message, Protocol):
    time_boot_ms: int
    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float


class ExtendedSysState(Message, Protocol):
    vtol_state: int
    landed_state: int


class SysStatus(Message, Protocol):
    onboard_control_sensors_present: int
    onboard_control_sensors_enabled: int
    onboard_control_sensors_health: int


class EstimatorFlags(Message, Protocol):
    """EKF_STATUS_REPORT (ArduPilot) or ESTIMATOR_STATUS (PX4): the estimator's flags."""

    flags: int


class DistanceSensor(Message, Protocol):
    time_boot_ms: int
    min_distance: int  # [cm]
    max_distance: int
    current_distance: int
    orientation: int
    signal_quality: int


class StatusText(Message, Protocol):
    severity: int
    text: str


class CommandAck(Message, Protocol):
    command: int
    result: int


class CommandLong(Message, Protocol):
    target_system: int
    target_component: int
    command: int
    confirmation: int
    param1: float
    param2: float
    param3: float
    param4: float
    param5: float
    param6: float
    param7: float


class ParamValue(Message, Protocol):
    param_id: str
    param_value: float
    param_type: int
    param_count: int
    param_index: int


class Timesync(Message, Protocol):
    tc1: int
    ts1: int


class Event(Message, Protocol):
    """PX4's EVENT (id 410), where a dialect defines it."""

    id: int
    event_time_boot_ms: int
    sequence: int
    destination_component: int
    destination_system: int
    log_levels: int
    arguments: bytes


class ManualControl(Message, Protocol):
    x: int
    y: int
    z: int
    r: int


class RcChannels(Message, Protocol):
    """RC_CHANNELS: ``chancount`` and ``chan1_raw`` ... ``chan18_raw`` [µs] (read by name: ``getattr``)."""

    chancount: int
    rssi: int


M = TypeVar("M", bound=Message)


@dataclass(frozen=True, slots=True)
class Kind(Generic[M]):
    """One kind of message, by its MAVLink names (two for the estimators' flags), typed as ``M``."""

    names: tuple[str, ...]

    def of(self, msg: Message) -> M | None:
        """``msg`` as this kind when it is one, else None."""
        return cast(M, msg) if msg.get_type() in self.names else None

    def cast(self, msg: Message) -> M:
        """``msg`` as this kind, where the caller has already told its type (a branch on ``get_type()``): the type
        checker's name for it (checked again unless Python runs with ``-O``)."""
        assert msg.get_type() in self.names, (msg.get_type(), self.names)
        return cast(M, msg)


HEARTBEAT: Kind[Heartbeat] = Kind(("HEARTBEAT",))
LOCAL_POSITION_NED: Kind[LocalPositionNed] = Kind(("LOCAL_POSITION_NED",))
ATTITUDE: Kind[Attitude] = Kind(("ATTITUDE",))
EXTENDED_SYS_STATE: Kind[ExtendedSysState] = Kind(("EXTENDED_SYS_STATE",))
SYS_STATUS: Kind[SysStatus] = Kind(("SYS_STATUS",))
ESTIMATOR_FLAGS: Kind[EstimatorFlags] = Kind(("EKF_STATUS_REPORT", "ESTIMATOR_STATUS"))
DISTANCE_SENSOR: Kind[DistanceSensor] = Kind(("DISTANCE_SENSOR",))
STATUSTEXT: Kind[StatusText] = Kind(("STATUSTEXT",))
COMMAND_ACK: Kind[CommandAck] = Kind(("COMMAND_ACK",))
COMMAND_LONG: Kind[CommandLong] = Kind(("COMMAND_LONG",))
PARAM_VALUE: Kind[ParamValue] = Kind(("PARAM_VALUE",))
TIMESYNC: Kind[Timesync] = Kind(("TIMESYNC",))
EVENT: Kind[Event] = Kind(("EVENT",))
MANUAL_CONTROL: Kind[ManualControl] = Kind(("MANUAL_CONTROL",))
RC_CHANNELS: Kind[RcChannels] = Kind(("RC_CHANNELS",))
