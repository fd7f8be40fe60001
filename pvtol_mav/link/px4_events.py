"""PX4's events (MAVLink EVENT, id 410), read with PX4's own event metadata.

PX4 v1.13 and later report its health and arming checks ("No valid global position estimate", "Preflight Fail:
…") and many other messages as events of the libevents protocol: an event is a 32-bit id and packed arguments,
and its text lives in the metadata PX4 generates at build time (``build/<target>/events/all_events.json.xz``,
served to ground stations through the component-information protocol). Without the metadata an event is only
its id; with it, its message with the arguments filled in, as QGroundControl shows it.

The metadata (format 2): ``components`` by component id, each with a ``namespace``, ``event_groups`` of
``events`` keyed by the id's low 24 bits (the component id is the high byte), and ``enums``. An event's
``message`` names its arguments 1-based: ``{2}``, ``{3:.1}`` (one decimal), ``{1:.1m/s}`` / ``{2m}`` (a unit,
``_v`` marking a vertical one); an argument's type is a base type (``uint8_t`` … ``float``) or an enum, looked
up in the event's own namespace unless qualified (``px4::health_component_t``).
"""

from __future__ import annotations

import functools
import json
import lzma
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20.ardupilotmega import MAVLink_message
from pymavlink.generator.mavcrc import x25crc

from pvtol_mav.link.messages import EVENT, Message

# The events protocol's messages (EVENT 410, CURRENT_EVENT_SEQUENCE 411, REQUEST_EVENT 412, RESPONSE_EVENT_ERROR
# 413) are in MAVLink's common.xml but not in the dialects pymavlink ships (ArduPilot's copy of the XML): pymavlink
# hands them over unparsed and unchecked, as "UNKNOWN_410" ..., and cannot build them; their layouts (fields in wire
# order) and checksum seeds (MAVLINK_MSG_ID_*_CRC of PX4's generated headers) are here
MSG_ID_EVENT = 410
EVENT_CRC_EXTRA = 160  # MAVLINK_MSG_ID_EVENT_CRC
_EVENT = struct.Struct("<IIHBBB40s")  # id, event_time_boot_ms, sequence, destination comp/sys, log_levels, args
MSG_ID_CURRENT_EVENT_SEQUENCE, CURRENT_EVENT_SEQUENCE_CRC_EXTRA = 411, 106
_CURRENT_EVENT_SEQUENCE = struct.Struct("<HB")  # sequence, flags (MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET = 1)
MSG_ID_REQUEST_EVENT, REQUEST_EVENT_CRC_EXTRA = 412, 33
_REQUEST_EVENT = struct.Struct("<HHBB")  # first_sequence, last_sequence, target_system, target_component
MSG_ID_RESPONSE_EVENT_ERROR, RESPONSE_EVENT_ERROR_CRC_EXTRA = 413, 77
_RESPONSE_EVENT_ERROR = struct.Struct("<HHBBB")  # sequence, sequence_oldest_available, target sys/comp, reason
MAV_EVENT_ERROR_REASON_UNAVAILABLE = 0
# the events the built-in SITL's PX4 flavour sends, as PX4 v1.15.4's build describes them (a subset of its
# events/all_events.json, in the same format): the service reads them without a PX4 build
BUNDLED_METADATA = Path(__file__).with_name("px4_events_v1_15.json")
BASE_TYPES = {"uint8_t": "<B", "int8_t": "<b", "uint16_t": "<H", "int16_t": "<h", "uint32_t": "<I",
              "int32_t": "<i", "uint64_t": "<Q", "int64_t": "<q", "float": "<f"}  # fmt: skip
_PLACEHOLDER = re.compile(r"\{(\d+)(?::\.(\d+))?([^}]*)\}")
_TAG = re.compile(r"</?[a-z]+[^>]*>")  # <param>…</param>, <profile …> in some messages


class EventMetadataError(ValueError):
    """The event metadata file cannot be read or is not PX4's format."""


@dataclass(frozen=True)
class Event:
    """A decoded event: its id, name, the message with the arguments filled in, and the MAVLink severity
    (the external log level, the low nibble of ``log_levels``: 0 emergency … 7 debug, as MAV_SEVERITY)."""

    event_id: int
    name: str
    text: str
    severity: int


@dataclass(frozen=True)
class EventMessage:
    """The fields of a MAVLink EVENT."""

    source: tuple[int, int]  # (system, component) that sent it
    event_id: int
    time_boot_ms: int
    sequence: int
    destination_component: int
    destination_system: int
    log_levels: int
    arguments: bytes


def event_message(msg: Message) -> EventMessage | None:
    """The EVENT in ``msg`` — parsed by a pymavlink dialect that has it, or raw (``UNKNOWN_410``) and then checked
    against its MAVLink 2 checksum here — or None (not an EVENT, or a corrupt one)."""
    ev = EVENT.of(msg)
    if ev is not None:
        source = (ev.get_srcSystem(), ev.get_srcComponent())
        return EventMessage(source, ev.id, ev.event_time_boot_ms, ev.sequence, ev.destination_component,
                            ev.destination_system, ev.log_levels, bytes(ev.arguments))  # fmt: skip
    raw = _raw_fields(msg, MSG_ID_EVENT, EVENT_CRC_EXTRA, _EVENT)
    return None if raw is None else EventMessage(raw[0], *raw[1])


def request_event(msg: Message) -> tuple[tuple[int, int], int, int, int, int] | None:
    """A REQUEST_EVENT as pymavlink hands it over (``UNKNOWN_412``): ``(source, first_sequence, last_sequence,
    target_system, target_component)``, or None (not one, or corrupt)."""
    raw = _raw_fields(msg, MSG_ID_REQUEST_EVENT, REQUEST_EVENT_CRC_EXTRA, _REQUEST_EVENT)
    if raw is None:
        return None
    first, last, target_system, target_component = raw[1]
    return (raw[0], int(first), int(last), int(target_system), int(target_component))


def _raw_fields(msg: Message, msg_id: int, crc_extra: int, layout: struct.Struct) -> tuple[tuple[int, int], Any] | None:
    """The source and fields of a MAVLink 2 frame of ``msg_id`` pymavlink could not parse, checked against its
    checksum seed ``crc_extra``; None if ``msg`` is not one or is corrupt."""
    if msg.get_type() != f"UNKNOWN_{msg_id}":
        return None
    buf = bytes(msg.get_msgbuf())
    if len(buf) < 12 or buf[0] != 0xFD:
        return None
    n = buf[1]
    signed = 13 if buf[2] & 0x01 else 0
    if len(buf) != 10 + n + 2 + signed or n > layout.size:
        return None
    crc = x25crc(buf[1 : 10 + n])
    crc.accumulate([crc_extra])
    if crc.crc != struct.unpack_from("<H", buf, 10 + n)[0]:
        return None
    fields = layout.unpack(buf[10 : 10 + n].ljust(layout.size, b"\0"))  # MAVLink 2 trims trailing zeros
    return (buf[5], buf[6]), fields  # pymavlink leaves an unknown message's header unset


class RawMessage(MAVLink_message):  # type: ignore[misc]
    """A message pymavlink's dialect lacks, packed by pymavlink's own framing from its payload and checksum seed:
    MAVLink 2 header, trailing zeros trimmed, sequence and source of the ``MAVLink`` object it is packed with, and
    signed when that object signs (``setup_signing``)."""

    def __init__(self, msg_id: int, name: str, crc_extra: int, payload: bytes) -> None:
        super().__init__(msg_id, name)
        self._raw_crc_extra = crc_extra
        self._raw_payload = payload

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        return bytes(self._pack(mav, self._raw_crc_extra, self._raw_payload))


def event_frame(event_id: int, time_boot_ms: int, sequence: int, log_levels: int, arguments: bytes) -> RawMessage:
    """EVENT to every component of every system (PX4's ``SendProtocol::send_event``)."""
    payload = _EVENT.pack(event_id, time_boot_ms & 0xFFFFFFFF, sequence & 0xFFFF, 0, 0, log_levels, arguments)
    return RawMessage(MSG_ID_EVENT, "EVENT", EVENT_CRC_EXTRA, payload)


def current_event_sequence_frame(sequence: int, reset: bool = False) -> RawMessage:
    payload = _CURRENT_EVENT_SEQUENCE.pack(sequence & 0xFFFF, 1 if reset else 0)
    name, crc_extra = "CURRENT_EVENT_SEQUENCE", CURRENT_EVENT_SEQUENCE_CRC_EXTRA
    return RawMessage(MSG_ID_CURRENT_EVENT_SEQUENCE, name, crc_extra, payload)


def response_event_error_frame(target: tuple[int, int], sequence: int, oldest: int) -> RawMessage:
    """The answer to a REQUEST_EVENT for an event no longer kept (MAV_EVENT_ERROR_REASON_UNAVAILABLE)."""
    payload = _RESPONSE_EVENT_ERROR.pack(sequence & 0xFFFF, oldest & 0xFFFF, target[0], target[1],
                                         MAV_EVENT_ERROR_REASON_UNAVAILABLE)  # fmt: skip
    return RawMessage(MSG_ID_RESPONSE_EVENT_ERROR, "RESPONSE_EVENT_ERROR", RESPONSE_EVENT_ERROR_CRC_EXTRA, payload)


class EventCatalog:
    def __init__(self, doc: dict[str, Any]) -> None:
        try:
            components = doc["components"]
            self._events: dict[int, tuple[str, dict[str, Any]]] = {}
            self._enums: dict[str, dict[str, Any]] = {}
            for cid, comp in components.items():
                ns = comp["namespace"]
                for name, enum in comp.get("enums", {}).items():
                    self._enums[f"{ns}::{name}"] = enum
                for group in comp.get("event_groups", {}).values():
                    for sub_id, ev in group.get("events", {}).items():
                        self._events[(int(cid) << 24) | int(sub_id)] = (ns, ev)
            self._ids = {f"{ns}::{ev.get('name', '')}": eid for eid, (ns, ev) in self._events.items()}
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise EventMetadataError(f"not PX4 event metadata (components/namespace/event_groups): {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> EventCatalog:
        """PX4's ``all_events.json`` or ``all_events.json.xz``."""
        p = Path(path)
        try:
            raw = lzma.decompress(p.read_bytes()) if p.suffix == ".xz" else p.read_bytes()
            return cls(json.loads(raw))
        except (OSError, lzma.LZMAError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise EventMetadataError(f"PX4 event metadata {p}: {exc}") from exc

    def __len__(self) -> int:
        return len(self._events)

    def event_id(self, name: str, namespace: str = "px4") -> int:
        """The id of the event ``name`` (KeyError if the metadata has none)."""
        return self._ids[f"{namespace}::{name}"]

    def pack_arguments(self, event_id: int, values: list[Any] | tuple[Any, ...]) -> bytes:
        """``values`` packed as the event's arguments (enums by their number), as PX4's ``events::send`` does."""
        ns, ev = self._events[event_id]
        specs = ev.get("arguments", [])
        if len(values) != len(specs):
            raise ValueError(f"event {ev.get('name')} takes {len(specs)} arguments, got {len(values)}")
        return b"".join(struct.pack(self._format(ns, str(spec.get("type", ""))), v)
                        for spec, v in zip(specs, values, strict=True))  # fmt: skip

    def _format(self, ns: str, typ: str) -> str:
        enum = None
        if typ not in BASE_TYPES:
            enum = self._enums.get(typ if "::" in typ else f"{ns}::{typ}")
            typ = str(enum.get("type", "")) if enum is not None else ""
        return BASE_TYPES.get(typ, "")

    def decode(self, event_id: int, log_levels: int, arguments: bytes | list[int]) -> Event:
        """The event ``event_id`` with its packed ``arguments``; an id the metadata does not know (another PX4
        version) comes back as its number."""
        severity = int(log_levels) & 0x0F
        found = self._events.get(int(event_id))
        if found is None:
            return Event(event_id, "", f"PX4 event {event_id:#010x} (not in the event metadata)", severity)
        ns, ev = found
        values = self._arguments(ns, ev.get("arguments", []), bytes(arguments))
        text = _PLACEHOLDER.sub(lambda m: _format(values, m), ev.get("message", ""))
        return Event(event_id, str(ev.get("name", "")), _TAG.sub("", text).strip(), severity)

    def _arguments(self, ns: str, specs: list[dict[str, Any]], buf: bytes) -> list[Any]:
        out: list[Any] = []
        offset = 0
        for spec in specs:
            typ = str(spec.get("type", ""))
            enum = None if typ in BASE_TYPES else self._enums.get(typ if "::" in typ else f"{ns}::{typ}")
            fmt = self._format(ns, typ)
            if not fmt:
                out.append("?")
                continue
            size = struct.calcsize(fmt)
            if offset + size > len(buf):
                out.append("?")
                continue
            (value,) = struct.unpack_from(fmt, buf, offset)
            offset += size
            out.append(_enum_text(enum, int(value)) if enum is not None else value)
        return out


@functools.lru_cache(maxsize=4)
def event_catalog(path: str) -> EventCatalog:
    """``EventCatalog.load(path)``, once per path (a service flies many missions); ``""``: the bundled subset
    (``BUNDLED_METADATA``)."""
    return EventCatalog.load(path or BUNDLED_METADATA)


def _enum_text(enum: dict[str, Any], value: int) -> str:
    entries = enum.get("entries", {})

    def label(v: int) -> str:
        e = entries.get(str(v), {})
        return str(e.get("description") or e.get("name") or v)

    if enum.get("is_bitfield"):
        bits = [label(1 << b) for b in range(64) if value >> b & 1]
        return ", ".join(bits) if bits else "none"
    return label(value)


def _format(values: list[Any], m: re.Match[str]) -> str:
    index, decimals, unit = int(m.group(1)), m.group(2), m.group(3)
    if not 1 <= index <= len(values):
        return m.group(0)
    v = values[index - 1]
    text = str(v)
    if isinstance(v, float):
        text = f"{v:.{int(decimals)}f}" if decimals is not None else f"{v:g}"
    unit = unit.removesuffix("_v")
    return f"{text} {unit}" if unit else text
