"""The parameters the emulated autopilots expose over the MAVLink parameter protocol."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAV_PARAM_TYPE_INT32: int = mavlink.MAV_PARAM_TYPE_INT32
MAV_PARAM_TYPE_REAL32: int = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    is_int: bool = False
    lo: float = -math.inf
    hi: float = math.inf
    doc: str = ""


class ParamTable:
    """Named values with ranges; PX4 sends integers bytewise in PARAM_VALUE's float, ArduPilot as float values."""

    def __init__(self, specs: list[ParamSpec], bytewise_ints: bool) -> None:
        self.specs = {s.name: s for s in specs}
        self.order = [s.name for s in specs]
        self.values = {s.name: float(s.default) for s in specs}
        self.bytewise_ints = bytewise_ints

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> bool:
        """Set a value if it is finite and in range; False (unchanged) otherwise."""
        spec = self.specs.get(name)
        if spec is None or not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return False
        self.values[name] = float(round(value)) if spec.is_int else float(value)
        return True

    def encode(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) as sent in PARAM_VALUE."""
        spec = self.specs[name]
        v = self.values[name]
        if spec.is_int:
            if self.bytewise_ints:
                return struct.unpack("<f", struct.pack("<i", int(v)))[0], MAV_PARAM_TYPE_INT32
            return v, MAV_PARAM_TYPE_INT32
        return v, MAV_PARAM_TYPE_REAL32

    def decode(self, name: str, value: float, ptype: int) -> float:
        """The numeric value of a PARAM_SET payload."""
        if ptype == MAV_PARAM_TYPE_INT32 and self.bytewise_ints:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return float(value)
