"""The MQTT topics and payloads (schema version 1). Units are in the field names.

Topics, under ``<prefix>/<vehicle_id>/`` (default ``pvtol/<vehicle_id>/``):

``state`` (10 Hz of vehicle time by default, QoS 0)::

    {"v": 1, "t_s": 12.34, "phase": "hover",
     "position_m": {"lateral": 0.01, "along": 0.0, "up": 1.0},
     "velocity_m_s": {"lateral": 0.0, "along": 0.0, "up": 0.0},
     "attitude_rad": {"roll": 0.001, "pitch": 0.0, "yaw": 0.0},
     "reference_m": {"lateral": 0.0, "up": 1.0},
     "u1": 1.0, "u2": 0.0,
     "setpoint": {"roll_rad": 0.0, "pitch_rad": 0.0, "yaw_rad": 0.0, "thrust": 0.55}}

``status`` (retained, QoS 1; the last will sets ``online`` false)::

    {"v": 1, "online": true, "connected": true, "armed": true, "mode": "OFFBOARD", "phase": "hover",
     "failsafe": null}

``events`` (QoS 1)::

    {"v": 1, "t_wall_s": 1765000000.0, "kind": "phase" | "failsafe" | "command" | "rejected" | "rate_limited"
     | "gains" | ..., "detail": "...", "reason": "stale", "nonce": "..."}

(``reason``, the class of a refusal, on ``rejected`` and ``rate_limited``; ``nonce`` on the answer to a signed
command.)

``cmd`` (to the vehicle, QoS 1), plain::

    {"v": 1, "cmd": "takeoff" | "land" | "hold" | "abort" | "target", "lateral_m": 1.0, "altitude_m": 1.5}

or signed with the operator's key (:mod:`pvtol_mav.telemetry.auth`)::

    {"v": 1, "signed": "{\"v\":1,\"cmd\":\"land\",\"ts\":1765000000.25,\"nonce\":\"9f0c...\"}", "mac": "<64 hex>"}

A command is at most 1024 bytes of UTF-8 JSON, nested at most 4 deep, with no NaN or Infinity, integers of at most
15 digits and finite floats; ``v`` is the integer 1 (not ``true``); ``target`` needs ``lateral_m`` and/or
``altitude_m`` inside the geofence. Every command is answered on ``events``: ``command`` when acted on, ``rejected``
with the reason.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass
from typing import Any

SCHEMA_VERSION = 1
MAX_COMMAND_BYTES = 1024
MAX_NESTING = 4  # objects and arrays inside each other; a command needs 1
MAX_INT_DIGITS = 15
MAX_NUMBER_CHARS = 32
COMMANDS = ("takeoff", "land", "hold", "abort", "target")
# The classes of a refusal: the ``reason`` of a ``rejected`` event and the report's counters (``rejected_<class>``).
REJECT_CLASSES = ("malformed", "invalid", "unauthenticated", "stale", "replay", "retained", "rate_limited", "refused",
                  "error")  # fmt: skip


class CommandError(ValueError):
    """A command that is not acted on; the message is the reason sent back on ``events``, ``kind`` its class (one
    of :data:`REJECT_CLASSES`), ``nonce`` that of the signed command refused, when known."""

    def __init__(self, reason: str, kind: str = "invalid", nonce: str | None = None) -> None:
        super().__init__(reason)
        self.kind = kind if kind in REJECT_CLASSES else "invalid"
        self.nonce = nonce


@dataclass(frozen=True)
class Command:
    """``ts_s`` [s, Unix time] and ``nonce`` are those of a signed command, else None."""

    cmd: str
    lateral_m: float | None = None
    altitude_m: float | None = None
    ts_s: float | None = None
    nonce: str | None = None


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _nesting(text: str) -> int:
    """The deepest nesting of objects and arrays in JSON text, outside strings (the decoder's recursion is never
    reached: 1024 × ``[`` is refused here)."""
    depth = peak = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            peak = max(peak, depth)
            if peak > MAX_NESTING:
                return peak
        elif ch in "]}":
            depth -= 1
    return peak


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise CommandError(f"an integer of {len(text.lstrip('-'))} digits (at most {MAX_INT_DIGITS})", "malformed")
    return int(text)


def _float(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise CommandError(f"a number of {len(text)} characters (at most {MAX_NUMBER_CHARS})", "malformed")
    v = float(text)
    if not math.isfinite(v):
        raise CommandError(f"{text} is not a finite number", "malformed")
    return v


def _constant(name: str) -> Any:
    raise CommandError(f"{name} is not a finite number", "malformed")


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    doc = dict(pairs)
    if len(doc) != len(pairs):
        raise CommandError("a field is given twice", "malformed")
    return doc


def load_json_object(payload: bytes, what: str = "command") -> dict[str, Any]:
    """A JSON object from at most :data:`MAX_COMMAND_BYTES` of UTF-8, or :class:`CommandError` (class
    ``malformed``): never any other exception, whatever the bytes (deep nesting, huge or non-finite numbers,
    invalid UTF-8, duplicate fields)."""
    if not isinstance(payload, (bytes, bytearray)):
        raise CommandError(f"{what} is not bytes", "malformed")
    if len(payload) > MAX_COMMAND_BYTES:
        raise CommandError(f"{what} too large: {len(payload)} bytes (at most {MAX_COMMAND_BYTES})", "malformed")
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CommandError(f"{what} is not UTF-8 JSON: {exc.reason} at byte {exc.start}", "malformed") from None
    if _nesting(text) > MAX_NESTING:
        raise CommandError(f"{what} nested deeper than {MAX_NESTING}", "malformed")
    try:
        doc = json.loads(text, parse_int=_int, parse_float=_float, parse_constant=_constant, object_pairs_hook=_object)
    except CommandError:
        raise
    except (ValueError, RecursionError, OverflowError, TypeError) as exc:
        raise CommandError(f"{what} is not UTF-8 JSON: {str(exc)[:80]}", "malformed") from None
    if not isinstance(doc, dict):
        raise CommandError(f"{what} must be a JSON object", "malformed")
    return doc


def check_version(doc: dict[str, Any], what: str = "command") -> None:
    """``v`` must be the integer :data:`SCHEMA_VERSION`: ``true`` (which Python compares equal to 1) is not."""
    v = doc.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise CommandError(f"{what} schema version must be the integer {SCHEMA_VERSION}, got {_short(v)}")


def _finite(name: str, v: Any) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CommandError(f"{name} must be a finite number, got {_short(v)}")
    return float(v)


def parse_command(payload: bytes, fence_lateral_m: float, fence_alt_m: float, *, signed: bool = False) -> Command:
    """The command in ``payload``, or :class:`CommandError` with the reason: any payload is answered, none raises
    anything else. ``signed``: the inner command of a signed envelope, which must carry ``ts`` [s, Unix time] and
    ``nonce`` (16 to 64 lower-case hex digits)."""
    doc = load_json_object(payload)
    check_version(doc)
    cmd = doc.get("cmd")
    if not isinstance(cmd, str) or cmd not in COMMANDS:
        raise CommandError(f"cmd must be one of {', '.join(COMMANDS)}, got {_short(cmd)}")
    unknown = set(doc) - {"v", "cmd", "lateral_m", "altitude_m"} - ({"ts", "nonce"} if signed else set())
    if unknown:
        raise CommandError(f"unknown field(s): {_short(', '.join(sorted(unknown)))}")
    ts = nonce = None
    if signed:
        ts = _finite("ts", doc.get("ts"))
        nonce = doc.get("nonce")
        if ts is None or not isinstance(nonce, str) or not re.fullmatch(r"[0-9a-f]{16,64}", nonce):
            raise CommandError("a signed command needs ts (Unix time [s]) and nonce (16..64 hex digits)",
                               "unauthenticated")  # fmt: skip
    lat, alt = _finite("lateral_m", doc.get("lateral_m")), _finite("altitude_m", doc.get("altitude_m"))
    if cmd == "target":
        if lat is None and alt is None:
            raise CommandError("target needs lateral_m and/or altitude_m")
        if lat is not None and abs(lat) > fence_lateral_m:
            raise CommandError(f"lateral_m {lat} is outside the geofence (|lateral| <= {fence_lateral_m} m)")
        if alt is not None and not 0.2 <= alt <= fence_alt_m:
            raise CommandError(f"altitude_m {alt} is outside the geofence (0.2 .. {fence_alt_m} m)")
    elif lat is not None or alt is not None:
        raise CommandError(f"{cmd} takes no lateral_m or altitude_m")
    return Command(cmd, lat, alt, ts, nonce)


def state_payload(tick: Any, phase: str) -> bytes:
    st, sp = tick.state, tick.setpoint
    doc = {
        "v": SCHEMA_VERSION, "t_s": st.t_s, "phase": phase,
        "position_m": {"lateral": st.lat_m, "along": st.along_m, "up": st.up_m},
        "velocity_m_s": {"lateral": st.v_lat_m_s, "along": st.v_along_m_s, "up": st.v_up_m_s},
        "attitude_rad": {"roll": st.roll_rad, "pitch": st.pitch_rad, "yaw": st.yaw_rad},
        "reference_m": {"lateral": tick.ref_lat_m, "up": tick.ref_up_m},
        "u1": tick.u1, "u2": tick.u2,
        "setpoint": {"roll_rad": sp.roll_rad, "pitch_rad": sp.pitch_rad, "yaw_rad": sp.yaw_rad, "thrust": sp.thrust},
    }  # fmt: skip
    return json.dumps(doc, separators=(",", ":")).encode()


def status_payload(**fields: Any) -> bytes:
    return json.dumps({"v": SCHEMA_VERSION, **fields}, separators=(",", ":")).encode()


def event_payload(kind: str, detail: str, **extra: Any) -> bytes:
    doc = {"v": SCHEMA_VERSION, "t_wall_s": time.time(), "kind": kind, "detail": detail, **extra}
    return json.dumps(doc, separators=(",", ":")).encode()
