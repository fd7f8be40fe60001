"""PX4's events (MAVLink EVENT) read with its event metadata: texts with their arguments, enums and bit fields,
ids the metadata does not know, bad metadata files, and the vehicle view that turns them into the autopilot's
words for an arming refusal."""

from __future__ import annotations

import hashlib
import json
import lzma
import struct
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.generator.mavcrc import x25crc

from pvtol_mav.link.connection import mavlink_encoder
from pvtol_mav.link.px4_events import (
    BUNDLED_METADATA,
    EventCatalog,
    EventMetadataError,
    current_event_sequence_frame,
    event_message,
    request_event,
    response_event_error_frame,
)
from pvtol_mav.link.px4_events import event_frame as event_frame_msg
from pvtol_mav.offboard.vehicle import Vehicle
from sitl.px4_events import EVENTS, subset

# the shape of PX4's build/…/events/all_events.json (format 2), with events as PX4 v1.15 defines them
NAV_MODE_GROUPS = {"type": "uint32_t", "is_bitfield": True, "entries": {
    "1": {"name": "manual", "description": "Manual"}, "2": {"name": "altctl", "description": "Altitude"},
    "4": {"name": "posctl", "description": "Position"}}}  # fmt: skip
ARMING_STATES = {"type": "uint8_t", "entries": {"1": {"name": "init", "description": "Init"},
                                                "2": {"name": "standby", "description": "Standby"}}}  # fmt: skip
MODES_AND_INDEX = [{"name": "modes", "type": "navigation_mode_group_t"},
                   {"name": "health_component_index", "type": "uint8_t"}]  # fmt: skip
ARMING_CHECKS = {
    "10011251": {"name": "check_modes_global_pos", "message": "No valid global position estimate",
                 "arguments": MODES_AND_INDEX},
    "1058956": {"name": "check_cpuload_too_high", "message": "CPU load too high: {3:.1}%",
                "arguments": [*MODES_AND_INDEX, {"name": "arg0", "type": "float"}]},
}  # fmt: skip
OTHERS = {
    "4242": {"name": "wind", "message": "Wind speed is above limit ({1:.1m/s}) in <param>X</param>",
             "arguments": [{"name": "speed", "type": "float"}]},
    "4243": {"name": "climb", "message": "climb to {1m_v}", "arguments": [{"type": "int32_t"}]},
    "4244": {"name": "state", "message": "arming state {1}, modes {2}",
             "arguments": [{"type": "arming_state_t"}, {"type": "px4::navigation_mode_group_t"}]},
}  # fmt: skip
DOC = {"version": 2, "components": {"1": {
    "namespace": "px4",
    "enums": {"navigation_mode_group_t": NAV_MODE_GROUPS, "arming_state_t": ARMING_STATES},
    "event_groups": {"arming_check": {"events": ARMING_CHECKS}, "default": {"events": OTHERS}},
}}}  # fmt: skip
PX4 = 1 << 24


def test_texts_with_their_arguments() -> None:
    c = EventCatalog(DOC)
    assert len(c) == 5
    ev = c.decode(PX4 | 10011251, 0x33, struct.pack("<IB", 0b101, 0))
    assert (ev.name, ev.text, ev.severity) == ("check_modes_global_pos", "No valid global position estimate", 3)
    assert c.decode(PX4 | 1058956, 0x44, struct.pack("<IBf", 1, 0, 93.44)).text == "CPU load too high: 93.4%"
    # a unit after the value, PX4's markup gone
    assert c.decode(PX4 | 4242, 4, struct.pack("<f", 12.25)).text == "Wind speed is above limit (12.2 m/s) in X"
    assert c.decode(PX4 | 4243, 6, struct.pack("<i", 30)).text == "climb to 30 m"
    # an enum by its description, a bit field as the list of its bits (qualified or not)
    state = c.decode(PX4 | 4244, 6, struct.pack("<BI", 2, 0b110)).text
    assert state == "arming state Standby, modes Altitude, Position"


def test_what_the_metadata_does_not_know_or_the_arguments_do_not_hold() -> None:
    c = EventCatalog(DOC)
    unknown = c.decode(0x7F000001, 4, bytes(40))
    assert unknown.text == "PX4 event 0x7f000001 (not in the event metadata)" and unknown.severity == 4
    assert c.decode(PX4 | 1058956, 4, b"\x01\x00").text == "CPU load too high: ?%"  # arguments cut short
    # the EVENT message's arguments come as a list of 40 bytes
    assert c.decode(PX4 | 4243, 6, list(struct.pack("<i", -5)) + [0] * 36).text == "climb to -5 m"


def test_the_metadata_file_as_px4_builds_it_and_bad_ones(tmp_path: Path) -> None:
    xz = tmp_path / "all_events.json.xz"
    xz.write_bytes(lzma.compress(json.dumps(DOC).encode()))
    assert len(EventCatalog.load(xz)) == 5
    plain = tmp_path / "all_events.json"
    plain.write_text(json.dumps(DOC))
    assert len(EventCatalog.load(plain)) == 5
    for name, content, message in (("bad.json", b"{not json", "all_events"), ("bad.json.xz", b"\xfd7zXZ garbage", "xz"),
                                   ("other.json", b'{"components": {"1": {}}}', "not PX4 event metadata")):  # fmt: skip
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(EventMetadataError) as exc:
            EventCatalog.load(p)
        assert message in str(exc.value) or name in str(exc.value)
    with pytest.raises(EventMetadataError, match="missing"):
        EventCatalog.load(tmp_path / "missing.json.xz")


ENC = mavlink_encoder(1, 1)  # the autopilot's system and component


def _wire(msg: object) -> object:
    """``msg`` as it arrives: packed, then parsed."""
    return ENC.decode(bytearray(msg.pack(ENC)))  # type: ignore[attr-defined]


def event_frame(event_id: int, levels: int, args: bytes, seq: int = 7, crc_extra: int = 160, time_ms: int = 1000,
                sequence: int | None = None) -> bytes:  # fmt: skip
    """A MAVLink 2 EVENT frame as PX4 sends it (payload's trailing zeros trimmed), from the message's layout in
    MAVLink's common.xml: id, event_time_boot_ms, sequence, destination component and system, log levels, 40
    bytes of arguments."""
    sequence = seq if sequence is None else sequence
    payload = struct.pack("<IIHBBB40s", event_id, time_ms, sequence, 0, 0, levels, args).rstrip(b"\0") or b"\0"
    header = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, 1, 1]) + (410).to_bytes(3, "little")
    crc = x25crc(header[1:] + payload)
    crc.accumulate([crc_extra])
    return header + payload + struct.pack("<H", crc.crc)


def _event(event_id: int, levels: int, args: bytes, **kw: int) -> object:
    """What pymavlink's parser hands over for an EVENT (its dialects lack it: "UNKNOWN_410")."""
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    (msg,) = parser.parse_buffer(event_frame(event_id, levels, args, **kw))
    return msg


def test_an_event_as_pymavlink_hands_it_over() -> None:
    msg = _event(PX4 | 4243, 0x66, struct.pack("<i", 30))
    assert msg.get_type() == "UNKNOWN_410"  # type: ignore[attr-defined]
    em = event_message(msg)
    assert em is not None and (em.event_id, em.log_levels, em.sequence) == (PX4 | 4243, 0x66, 7)
    assert em.arguments == struct.pack("<i", 30).ljust(40, b"\0")
    assert event_message(_event(PX4 | 4243, 0x66, b"\1", crc_extra=161)) is None  # corrupt: not an event
    assert event_message(_wire(ENC.heartbeat_encode(2, 12, 0, 0, 3, 3))) is None


def test_a_px4_refusal_reason_reaches_the_vehicle_view() -> None:
    v = Vehicle(1.0, 1.0, events=EventCatalog(DOC))
    heartbeat = _wire(ENC.heartbeat_encode(2, 12, 0, 0, 3, 3))
    v.on_message(heartbeat)
    v.target = (1, 1)  # attached to the autopilot whose HEARTBEAT came
    seen = v.on_message(_event(PX4 | 10011251, 0x33, struct.pack("<IB", 4, 0)))
    assert seen is not None and seen.kind == "text"
    assert v.last_text() == "No valid global position estimate"
    assert v.on_message(_event(PX4 | 4243, 0x66, b"\1", crc_extra=161)) is None and v.rejected == 1
    other = bytearray(event_frame(PX4 | 4243, 0x66, b"\1"))
    other[5] = 2  # another vehicle's (system 2): not ours
    parser = mavutil.mavlink.MAVLink(None)
    assert v.on_message(parser.parse_buffer(bytes(other))[0]) is None and v.rejected == 2
    # without the metadata: the bundled subset's texts (the built-in SITL's events); others by their id, and
    # where their text would come from
    bare = Vehicle(1.0, 1.0)
    bare.target = (1, 1)
    bare.on_message(_event(PX4 | 10011251, 0x33, b""))
    assert bare.last_text() == "No valid global position estimate"
    bare.on_message(_event(PX4 | 4243, 0x33, b""))
    said = bare.last_text()
    assert said.startswith(f"PX4 event {PX4 | 4243:#010x}") and "readiness.px4_events" in said


# EVENTs as the real PX4 v1.15.4 SIH SITL sent them (captured with this decoder, sitl.px4_events): id, log levels,
# arguments as sent (trailing zeros trimmed), the text
REAL = [
    (0x198C273, 0x33, "3800000014", "No valid global position estimate"),
    (0x187D640, 0x33, "7ed07e0011", "Horizontal velocity unstable"),
    (0x102089D, 0x62, "", "Arming denied: Resolve system health failures first"),
    (0x190CAF3, 0x66, "04", "Armed by external command"),
]


def test_the_bundled_metadata_reads_what_the_real_px4_sent() -> None:
    c = EventCatalog.load(BUNDLED_METADATA)
    for eid, levels, args, text in REAL:
        ev = c.decode(eid, levels, bytes.fromhex(args))
        assert ev.text == text and ev.severity == levels & 0xF
    assert c.event_id("commander_armed_by") == 0x190CAF3
    assert c.pack_arguments(0x198C273, (0x38, 20)) == bytes.fromhex("3800000014")  # modes, health component index
    assert c.pack_arguments(0x190CAF3, (4,)) == b"\4"
    with pytest.raises(ValueError, match="takes 1 arguments"):
        c.pack_arguments(0x190CAF3, ())
    # it is PX4's own metadata cut down to the events the built-in sends and the enums they use
    assert len(c) == len(EVENTS) and subset(json.loads(BUNDLED_METADATA.read_text())) == json.loads(
        BUNDLED_METADATA.read_text()
    )
    with pytest.raises(ValueError, match="not in the metadata: nope"):
        subset(DOC, ("check_modes_global_pos", "nope"))


def test_frames_built_by_hand_parse_and_sign_as_pymavlink_would() -> None:
    frame = event_frame_msg(PX4 | 10011251, 2008, 65530, 0x33, bytes.fromhex("3800000014"))
    buf = bytes(frame.pack(ENC))
    assert buf == event_frame(PX4 | 10011251, 0x33, bytes.fromhex("3800000014"), seq=0, time_ms=2008, sequence=65530)
    em = event_message(mavutil.mavlink.MAVLink(None).parse_buffer(buf)[0])
    assert em is not None and (em.event_id, em.time_boot_ms, em.sequence) == (PX4 | 10011251, 2008, 65530)
    # signed when the packing MAVLink object signs; the signature checks out with the key, not without it
    key = bytes(range(32))
    signer = mavlink_encoder(1, 1)
    signer.signing.secret_key, signer.signing.sign_outgoing, signer.signing.link_id = key, True, 0
    signed = bytes(frame.pack(signer))
    assert signed[2] & 1 and len(signed) == len(buf) + 13
    # MAVLink 2's signature: the first 6 bytes of SHA-256 over the key and the frame up to the timestamp
    # (pymavlink checks none on a message its dialect lacks: the service's decoder gets it as it came)
    assert hashlib.sha256(key + signed[:-6]).digest()[:6] == signed[-6:]
    assert hashlib.sha256(bytes(32) + signed[:-6]).digest()[:6] != signed[-6:]
    assert event_message(mavutil.mavlink.MAVLink(None).parse_buffer(signed)[0]) is not None
    # the other pieces of the events protocol
    cur = bytes(current_event_sequence_frame(7, reset=True).pack(ENC))
    assert cur[7:10] == (411).to_bytes(3, "little") and cur[10:13] == b"\x07\x00\x01"
    err = bytes(response_event_error_frame((245, 190), 3, 9).pack(ENC))
    assert err[7:10] == (413).to_bytes(3, "little") and err[10:16] == struct.pack("<HHBB", 3, 9, 245, 190)


def test_a_request_event_as_pymavlink_hands_it_over() -> None:
    payload = struct.pack("<HHBB", 65534, 2, 1, 1)
    header = bytes([0xFD, len(payload), 0, 0, 0, 245, 190]) + (412).to_bytes(3, "little")
    crc = x25crc(header[1:] + payload)
    crc.accumulate([33])
    (msg,) = mavutil.mavlink.MAVLink(None).parse_buffer(header + payload + struct.pack("<H", crc.crc))
    assert request_event(msg) == ((245, 190), 65534, 2, 1, 1)
    assert request_event(_event(PX4 | 4243, 0x66, b"\1")) is None
