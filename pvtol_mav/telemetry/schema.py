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

    {"v": 1, "t_wall_s": 1765000000.0, "kind": "phase" | "failsafe" | "command" | "rejected", "detail": "..."}

``cmd`` (to the vehicle, QoS 1)::

    {"v": 1, "cmd": "takeoff" | "land" | "hold" | "abort" | "target", "lateral_m": 1.0, "altitude_m": 1.5}

A command is at most 1024 bytes of UTF-8 JSON; ``target`` needs ``lateral_m`` and/or ``altitude_m`` inside the
geofence. Every command is answered on ``events``: ``command`` when acted on, ``rejected`` with the reason.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any

SCHEMA_VERSION = 1
MAX_COMMAND_BYTES = 1024
COMMANDS = ("takeoff", "land", "hold", "abort", "target")


class CommandError(ValueError):
    """A command that is not acted on; the message is the reason sent back on ``events``."""


@dataclass(frozen=True)
class Command:
    cmd: str
    lateral_m: float | None = None
    altitude_m: float | None = None


def parse_command(payload: bytes, fence_lateral_m: float, fence_alt_m: float) -> Command:
    if len(payload) > MAX_COMMAND_BYTES:
        raise CommandError(f"command too large: {len(payload)} bytes (at most {MAX_COMMAND_BYTES})")
    try:
        doc = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise CommandError(f"command is not UTF-8 JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise CommandError("command must be a JSON object")
    if doc.get("v") != SCHEMA_VERSION:
        raise CommandError(f"command schema version must be {SCHEMA_VERSION}, got {doc.get('v')!r}")
    cmd = doc.get("cmd")
    if cmd not in COMMANDS:
        raise CommandError(f"cmd must be one of {', '.join(COMMANDS)}, got {cmd!r}")
    unknown = set(doc) - {"v", "cmd", "lateral_m", "altitude_m"}
    if unknown:
        raise CommandError(f"unknown field(s): {', '.join(sorted(unknown))}")
    lat, alt = doc.get("lateral_m"), doc.get("altitude_m")
    for name, v in (("lateral_m", lat), ("altitude_m", alt)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            raise CommandError(f"{name} must be a finite number, got {v!r}")
    if cmd == "target":
        if lat is None and alt is None:
            raise CommandError("target needs lateral_m and/or altitude_m")
        if lat is not None and abs(lat) > fence_lateral_m:
            raise CommandError(f"lateral_m {lat} is outside the geofence (|lateral| <= {fence_lateral_m} m)")
        if alt is not None and not 0.2 <= alt <= fence_alt_m:
            raise CommandError(f"altitude_m {alt} is outside the geofence (0.2 .. {fence_alt_m} m)")
    elif lat is not None or alt is not None:
        raise CommandError(f"{cmd} takes no lateral_m or altitude_m")
    return Command(cmd, None if lat is None else float(lat), None if alt is None else float(alt))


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


def event_payload(kind: str, detail: str) -> bytes:
    doc = {"v": SCHEMA_VERSION, "t_wall_s": time.time(), "kind": kind, "detail": detail}
    return json.dumps(doc, separators=(",", ":")).encode()
