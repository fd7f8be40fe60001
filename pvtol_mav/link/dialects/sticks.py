"""The pilot's sticks as the autopilot reads them: its channel map and radio calibration (read from its parameters
by the dialect) applied to RC_CHANNELS as its own RC code applies them, or, on PX4, its own choice of stick input
(MANUAL_CONTROL, which it streams). Pure: numbers in, numbers out. The result is in the service's convention:
pitch forward + (nose down), yaw right +, in [-1, 1].

- ArduPilot (ArduCopter 4.7): ``RC_Channel::norm_input_dz`` of the RCMAP_PITCH / RCMAP_YAW channel, with its
  RCn_MIN/MAX/TRIM/REVERSED/DZ; ``Mode::get_pilot_desired_lean_angles_rad`` makes a pitch of ``angle_max * norm``
  (``rc_input_to_roll_pitch_rad``), positive *nose up*: a low channel-2 pulse is stick forward, nose down, as a
  ground station's MANUAL_CONTROL shows (``GCS_MAVLINK::manual_override`` reverses x for channel 2). Yaw
  (``get_pilot_desired_yaw_rate_rads``): ``norm_input_dz`` of the yaw channel, right +.
- PX4 (v1.15 ``rc_update``): ``interpolateNXY(pulse, {min, trim - dz, trim + dz, max}, {-1, 0, 0, 1})``, negated
  when RCn_REV < 0, of the RC_MAP_PITCH / RC_MAP_YAW channel; ``manual_control_setpoint.pitch`` is "move forward,
  nose down" +: a high pulse is forward (with RCn_REV 1). RC is read by its modes only with a calibration
  (RC_CHAN_CNT > 0) and COM_RC_IN_MODE 0, 2 or 3; its modes fly ``manual_control_setpoint``, RC or joystick as
  it chose, which it streams as MANUAL_CONTROL (x pitch, r yaw, +-1000): where that comes, it is what is read.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pvtol_mav.errors import PvtolError
from pvtol_mav.link.messages import MANUAL_CONTROL, RC_CHANNELS, ManualControl, Message, RcChannels

PULSE_MIN_US, PULSE_MAX_US = 800, 2200  # a pulse outside: no reading (0 and UINT16_MAX: an unused channel)
STICKS = ("pitch", "yaw")


class RcCalibrationError(PvtolError, ValueError):
    """An RC calibration value that no autopilot would hold; the message names the parameter."""


@dataclass(frozen=True)
class RcChannel:
    """One RC input channel as the autopilot has it calibrated: 1-based ``number``; pulses [us]."""

    number: int
    min_us: float
    max_us: float
    trim_us: float
    reversed: bool = False
    dead_zone_us: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.number <= 18:
            raise RcCalibrationError(f"RC channel must be in 1..18, got {self.number!r}")
        for key in ("min_us", "max_us", "trim_us", "dead_zone_us"):
            v = getattr(self, key)
            if not (math.isfinite(v) and (0.0 if key == "dead_zone_us" else PULSE_MIN_US) <= v <= PULSE_MAX_US):
                raise RcCalibrationError(f"RC{self.number} {key} must be a pulse in [{PULSE_MIN_US}, "
                                         f"{PULSE_MAX_US}] us (dead zone >= 0), got {v!r}")  # fmt: skip

    def describe(self) -> str:
        return (f"channel {self.number} ({self.min_us:g}-{self.trim_us:g}-{self.max_us:g} us, dead zone "
                f"{self.dead_zone_us:g}{', reversed' if self.reversed else ''})")  # fmt: skip


def ardupilot_norm(pulse_us: int, ch: RcChannel) -> float:
    """ArduPilot's ``RC_Channel::norm_input_dz`` [-1, 1]: linear from the dead zone's edge around the trim to the
    min / max, reversed by RCn_REVERSED (its int16 parameters, its float division)."""
    lo, hi, trim, dz = round(ch.min_us), round(ch.max_us), round(ch.trim_us), round(ch.dead_zone_us)
    dz_min, dz_max = trim - dz, trim + dz
    sign = -1.0 if ch.reversed else 1.0
    if pulse_us < dz_min and dz_min > lo:
        ret = sign * (pulse_us - dz_min) / (dz_min - lo)
    elif pulse_us > dz_max and hi > dz_max:
        ret = sign * (pulse_us - dz_max) / (hi - dz_max)
    else:
        ret = 0.0
    return min(1.0, max(-1.0, ret))


def _interpolate(value: float, x_low: float, x_high: float, y_low: float, y_high: float) -> float:
    """PX4's ``math::interpolate``."""
    if value <= x_low:
        return y_low
    if value > x_high:
        return y_high
    a = (y_high - y_low) / (x_high - x_low)
    return a * value + (y_low - a * x_low)


def px4_norm(pulse_us: float, ch: RcChannel) -> float:
    """PX4's ``rc_update`` [-1, 1]: ``interpolateNXY`` through (min, -1), (trim - dz, 0), (trim + dz, 0), (max, 1),
    negated by RCn_REV < 0, a non-finite result 0, then ``get_rc_value``'s limit to [-1, 1]."""
    x = (ch.min_us, ch.trim_us - ch.dead_zone_us, ch.trim_us + ch.dead_zone_us, ch.max_us)
    y = (-1.0, 0.0, 0.0, 1.0)
    i = 0
    while pulse_us > x[i + 1] and i < len(x) - 2:
        i += 1
    try:
        v = _interpolate(float(pulse_us), x[i], x[i + 1], y[i], y[i + 1])
    except ZeroDivisionError:  # PX4: inf or nan, which it replaces by 0
        v = 0.0
    if ch.reversed:
        v = -v
    return min(1.0, max(-1.0, v)) if math.isfinite(v) else 0.0


@dataclass(frozen=True)
class StickReading:
    """What one message says of the sticks, in the service's convention (pitch forward +, yaw right +, [-1, 1]);
    None: this message does not carry that stick as the autopilot reads it."""

    pitch: float | None = None
    yaw: float | None = None


@dataclass(frozen=True)
class StickMap:
    """How the autopilot reads the pitch and yaw sticks. ``pitch``/``yaw``: their RC channels (None: no channel is
    that stick); ``rc_in_use``: the autopilot's modes read RC input at all; ``manual_control``: it streams its own
    chosen sticks as MANUAL_CONTROL (PX4), which then win; ``notes``: what was read and what was not."""

    autopilot: str
    pitch: RcChannel | None
    yaw: RcChannel | None
    rc_in_use: bool = True
    manual_control: bool = False
    notes: tuple[str, ...] = ()
    unread: tuple[str, ...] = ()  # the parameters that could not be read (their defaults were used)

    def __post_init__(self) -> None:
        if self.autopilot not in ("ardupilot", "px4"):
            raise RcCalibrationError(f"autopilot must be ardupilot or px4, got {self.autopilot!r}")

    def normalised(self, pulse_us: int, ch: RcChannel) -> float:
        """The channel as the autopilot normalises it, its own sign (ArduPilot pitch: + nose up)."""
        return ardupilot_norm(pulse_us, ch) if self.autopilot == "ardupilot" else px4_norm(pulse_us, ch)

    def stick(self, name: str, pulse_us: int) -> float:
        """The ``pitch`` or ``yaw`` stick in the service's convention for a pulse on its channel [us]."""
        ch = self.pitch if name == "pitch" else self.yaw
        assert ch is not None
        v = self.normalised(pulse_us, ch)
        return -v if name == "pitch" and self.autopilot == "ardupilot" else v

    def from_rc_channels(self, msg: RcChannels) -> StickReading:
        """RC_CHANNELS (``chanN_raw`` [us], ``chancount``). A channel the message does not carry, or whose pulse
        is not valid, reads centred, as the autopilots' modes take a stick they have no valid input for."""
        if not self.rc_in_use:
            return StickReading()
        count = int(getattr(msg, "chancount", 18) or 18)
        out: dict[str, float] = {}
        for name in STICKS:
            ch = self.pitch if name == "pitch" else self.yaw
            if ch is None:
                continue
            raw = int(getattr(msg, f"chan{ch.number}_raw", 0)) if ch.number <= count else 0
            out[name] = self.stick(name, raw) if PULSE_MIN_US <= raw <= PULSE_MAX_US else 0.0
        return StickReading(out.get("pitch"), out.get("yaw"))


def from_manual_control(msg: ManualControl) -> StickReading:
    """PX4's MANUAL_CONTROL, as it streams ``manual_control_setpoint``: x pitch (forward +), r yaw (right +),
    +-1000."""

    def unit(v: Any) -> float | None:
        try:
            f = float(v) / 1000.0
        except (TypeError, ValueError):
            return None
        return min(1.0, max(-1.0, f)) if math.isfinite(f) else None

    return StickReading(unit(getattr(msg, "x", None)), unit(getattr(msg, "r", None)))


class StickReader:
    """The sticks from the autopilot's messages, by its map: once the autopilot's own MANUAL_CONTROL has come
    (PX4's choice between RC and joystick), RC_CHANNELS is no longer read."""

    def __init__(self, stick_map: StickMap) -> None:
        self.map = stick_map
        self.own_choice_seen = False

    def read(self, msg: Message) -> StickReading:
        kind = msg.get_type()
        if kind == "MANUAL_CONTROL" and self.map.manual_control:
            self.own_choice_seen = True
            return from_manual_control(MANUAL_CONTROL.cast(msg))
        if kind == "RC_CHANNELS" and not self.own_choice_seen:
            return self.map.from_rc_channels(RC_CHANNELS.cast(msg))
        return StickReading()


# ---- the parameters, as each autopilot names them and what it holds when they are not set --------------------
@dataclass(frozen=True)
class RcConvention:
    """One autopilot's RC parameter names and defaults: the pitch and yaw map, RCn_{MIN, MAX, TRIM, reverse, DZ}."""

    autopilot: str
    map_params: tuple[str, str]  # the pitch's, the yaw's
    map_defaults: tuple[int, int]
    suffixes: tuple[str, str, str, str, str]  # MIN, MAX, TRIM, reverse, DZ
    channel_defaults: tuple[float, float, float, float, float]
    extra_params: tuple[str, ...] = ()
    extra_defaults: tuple[float, ...] = ()

    def channel_params(self, number: int) -> tuple[str, ...]:
        return tuple(f"RC{number}_{s}" for s in self.suffixes)

    def is_reversed(self, value: float) -> bool:
        return value < 0 if self.autopilot == "px4" else value != 0


# ArduCopter: RCMAP_PITCH 2, RCMAP_YAW 4 (AP_RCMapper); RCn_MIN 1100, MAX 1900, TRIM 1500, REVERSED 0 (RC_Channel's
# defaults); DZ 20 for the roll, pitch and yaw channels (Copter::default_dead_zones; RC_Channel's own default is 0)
ARDUPILOT_RC = RcConvention("ardupilot", ("RCMAP_PITCH", "RCMAP_YAW"), (2, 4), ("MIN", "MAX", "TRIM", "REVERSED", "DZ"),
                            (1100.0, 1900.0, 1500.0, 0.0, 20.0))  # fmt: skip
# PX4 v1.15 (rc_update/params.c, commander_params.c): RC_MAP_PITCH and RC_MAP_YAW 0 (unassigned), RCn_MIN 1000,
# MAX 2000, TRIM 1500, REV 1, DZ 10; RC_CHAN_CNT 0 (no calibration); COM_RC_IN_MODE 3 (RC or joystick, first kept)
PX4_RC = RcConvention("px4", ("RC_MAP_PITCH", "RC_MAP_YAW"), (0, 0), ("MIN", "MAX", "TRIM", "REV", "DZ"),
                      (1000.0, 2000.0, 1500.0, 1.0, 10.0), ("RC_CHAN_CNT", "COM_RC_IN_MODE"), (0.0, 3.0))  # fmt: skip
PX4_RC_IN_MODES = {0: "RC transmitter only", 1: "joystick only", 2: "RC and joystick with fallback",
                   3: "RC or joystick, first kept", 4: "stick input disabled"}  # fmt: skip


def map_params(conv: RcConvention) -> tuple[str, ...]:
    """What to read first: the map (and PX4's RC use)."""
    return (*conv.map_params, *conv.extra_params)


Overrides = tuple[int | None, int | None]  # the configuration's pitch and yaw channels (None: the autopilot's map)


def channel_numbers(conv: RcConvention, read: Mapping[str, float], overrides: Overrides) -> list[int]:
    """The pitch's and yaw's channel numbers (0: none) from the map read (its default where not read) and the
    configuration's overrides."""
    out = []
    for name, default, override in zip(conv.map_params, conv.map_defaults, overrides, strict=True):
        v = read.get(name, default)
        out.append(override if override is not None else int(v) if 0 <= v <= 18 else 0)
    return out


def build_stick_map(conv: RcConvention, read: Mapping[str, float], overrides: Overrides) -> StickMap:
    """The map from what the autopilot answered (``read``: parameter -> value; a parameter absent was not read,
    its default is used and said), the configuration's channel overrides (None: the autopilot's map)."""
    numbers = channel_numbers(conv, read, overrides)
    wanted = list(map_params(conv)) + [p for n in numbers if n for p in conv.channel_params(n)]
    unread = tuple(dict.fromkeys(p for p in wanted if p not in read))
    defaults = dict(zip(conv.extra_params, conv.extra_defaults, strict=True))
    value = {**defaults, **read}
    notes: list[str] = []
    channels: list[RcChannel | None] = []
    for stick, number, param, override in zip(STICKS, numbers, conv.map_params, overrides, strict=True):
        if override is not None:
            mapped = int(read.get(param, conv.map_defaults[STICKS.index(stick)]))
            if mapped != override:
                notes.append(f"sticks: pilot.{stick}_channel {override} overrides the autopilot's {param} {mapped}")
        if not number:
            channels.append(None)
            notes.append(f"sticks: no RC channel is the {stick} stick ({param} 0, unassigned)")
            continue
        names = conv.channel_params(number)
        lo, hi, trim, rev, dz = (read.get(n, d) for n, d in zip(names, conv.channel_defaults, strict=True))
        try:
            channels.append(RcChannel(number, lo, hi, trim, conv.is_reversed(rev), dz))
        except RcCalibrationError as exc:  # the autopilot's own reading of it is no stick either
            channels.append(None)
            notes.append(f"sticks: the {stick} stick's calibration is not usable ({exc}): it reads centred")
    rc_in_use = True
    manual = conv.autopilot == "px4"
    if conv.autopilot == "px4":
        mode, count = int(value["COM_RC_IN_MODE"]), int(value["RC_CHAN_CNT"])
        rc_in_use = mode in (0, 2, 3) and count > 0
        why = f"COM_RC_IN_MODE {mode}: {PX4_RC_IN_MODES.get(mode, 'unknown')}" + (
            "" if count > 0 or mode in (1, 4) else ", and RC_CHAN_CNT 0: no RC calibration")
        rc = "read too until that comes" if rc_in_use else "not read, as PX4 does not"
        notes.append(f"sticks: PX4's own choice of sticks read from its MANUAL_CONTROL; RC_CHANNELS {rc} ({why})")
    pitch, yaw = channels
    if rc_in_use:
        for stick, ch in zip(STICKS, channels, strict=True):
            if ch is None:
                continue
            sense = "a low pulse is forward, nose down" if (conv.autopilot == "ardupilot") != ch.reversed else \
                "a high pulse is forward, nose down"  # fmt: skip
            notes.append(f"sticks: {stick} from RC {ch.describe()}" + (f": {sense}" if stick == "pitch" else ""))
    if unread:
        notes.append(f"sticks: not read from the autopilot: {', '.join(unread)}; its documented defaults used")
    return StickMap(conv.autopilot, pitch, yaw, rc_in_use, manual, tuple(notes), unread)
