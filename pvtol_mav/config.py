"""The flight configuration file (TOML), validated: every error names the key and what is allowed.

Sections: ``[link]``, ``[vehicle]``, ``[gains]``, ``[control]``, ``[mission]``, ``[pilot]``, ``[failsafe]``,
``[readiness]``, ``[takeoff]``, ``[trim]``, ``[serve]`` (``pvtol-mav serve`` only). All
keys are optional; ``examples/`` has commented files. Gains outside the chapter's proof must say
``tuned = true`` (a warning is logged); certified ones may say ``tuned = false`` and are then checked.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import logging
import math
import numbers
import tomllib
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvtol_mav.control.gains import Gains
from pvtol_mav.errors import PvtolError
from pvtol_mav.link.urls import parse_url
from pvtol_mav.offboard.setpoint import InnerLoopModel, Limits
from pvtol_mav.offboard.spec import (
    ControlSpec,
    FailsafeSpec,
    FlightSpec,
    MissionSpec,
    PilotSpec,
    ReadinessSpec,
    TakeoffSpec,
    TrimSpec,
    VehicleSpec,
)
from pvtol_mav.serve.spec import ServeSpec

log = logging.getLogger(__name__)


class ConfigError(PvtolError, ValueError):
    """A configuration file that cannot be used; the message names the file, the key and what is allowed."""


@dataclass(frozen=True)
class LinkSpec:
    connect: str = "udpin://0.0.0.0:14540"
    autopilot: str = "auto"
    backend: str = "pymavlink"
    sysid: int = 1
    compid: int = 191
    signing_key: str | None = None
    time_scale: float = 1.0
    vehicle_clock: bool = False  # a lockstep SITL: the service runs on vehicle time (offboard/clock.py)
    # a real vehicle is armed only with --arm or a typed confirmation: "remote" judges it real on a serial line or
    # a non-loopback address; "always" on loopback too (a router on the companion: mavlink-router, MAVProxy)
    confirm_arm: str = "remote"

    def __post_init__(self) -> None:
        if self.confirm_arm not in ("remote", "always"):
            raise ConfigError(f"link.confirm_arm must be remote or always, got {self.confirm_arm!r}")
        if self.autopilot not in ("auto", "px4", "ardupilot"):
            raise ConfigError(f"link.autopilot must be auto, px4 or ardupilot, got {self.autopilot!r}")
        if self.backend not in ("pymavlink", "mavsdk"):
            raise ConfigError(f"link.backend must be pymavlink or mavsdk, got {self.backend!r}")
        for key in ("sysid", "compid"):
            if not 1 <= getattr(self, key) <= 255:
                raise ConfigError(f"link.{key} must be in 1..255, got {getattr(self, key)!r}")
        if not (math.isfinite(self.time_scale) and 0.1 <= self.time_scale <= 1000.0):
            raise ConfigError(f"link.time_scale must be in [0.1, 1000], got {self.time_scale!r}")
        try:
            parse_url(self.connect)
        except ValueError as exc:
            raise ConfigError(f"link.connect: {exc}") from exc


@dataclass(frozen=True)
class Config:
    link: LinkSpec = field(default_factory=LinkSpec)
    flight: FlightSpec = field(default_factory=FlightSpec)
    serve: ServeSpec = field(default_factory=ServeSpec)


_SECTIONS = ("link", "vehicle", "gains", "control", "mission", "pilot", "failsafe", "readiness", "takeoff", "trim",
             "serve")  # fmt: skip
_PLAIN = {
    "pilot": PilotSpec,
    "failsafe": FailsafeSpec,
    "readiness": ReadinessSpec,
    "takeoff": TakeoffSpec,
    "trim": TrimSpec,
    "serve": ServeSpec,
}
_VEHICLE_EXTRA = {"tilt_max_deg", "thrust_min", "thrust_max", "inner_att_p", "inner_rate_bandwidth"}
_GAIN_KEYS = ("a", "b", "c", "d", "p", "a1", "a2")
_GAIN_MAX = 1e6  # saturation levels and gains, normalised units: far beyond anything that flies
# ranges of the keys the configuration translates (the spec dataclasses check their own): (low, high, low open,
# high open)
_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    **{f"gains.{k}": (0.0, _GAIN_MAX, True, False) for k in ("a", "b", "c", "d", "a1", "a2")},
    "gains.p": (0.0, math.pi / 2, True, True),
    "gains.delta": (0.0, 1.0, True, False),
    "gains.design_c": (0.0, 1.0, True, False),
    "vehicle.tilt_max_deg": (0.0, 90.0, True, True),
    "vehicle.thrust_min": (0.0, 1.0, False, True),
    "vehicle.thrust_max": (0.0, 1.0, True, False),
    "vehicle.inner_att_p": (0.1, 1000.0, False, False),
    "vehicle.inner_rate_bandwidth": (0.1, 1000.0, False, False),
}


def _keys(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _hints(cls: type, keys: typing.Iterable[str] | None = None) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {k: hints[k] for k in (keys if keys is not None else [f.name for f in dataclasses.fields(cls)])}


def schema() -> dict[str, dict[str, Any]]:
    """Every section's keys and the Python type each takes (``float``, ``int``, ``bool``, ``str``, unions of them,
    ``tuple[int, ...]``...): what a TOML file may say, in the order of :data:`_SECTIONS`."""
    veh = _hints(VehicleSpec, [k for k in _hints(VehicleSpec) if k not in ("limits", "inner")])
    return {
        "link": _hints(LinkSpec),
        "vehicle": {**veh, **dict.fromkeys(sorted(_VEHICLE_EXTRA), float)},
        "gains": {**_hints(Gains), "tuned": bool, "delta": float, "design_c": float},
        "control": _hints(ControlSpec, ("period_s", "estimator", "eps", "unused_streams", "range_height_m",
                                         "velocity_bias_s", "gain_schedule", "gain_schedule_file")),
        "mission": _hints(MissionSpec),
        **{sec: _hints(cls) for sec, cls in _PLAIN.items()},
    }


def _describe(hint: Any) -> str:
    """What a key of this type takes, in the words of a TOML file."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if typing.get_origin(hint) is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            inner = args[0]
            if typing.get_origin(inner) is tuple:
                return f"a list of [{', '.join(_describe(a).removeprefix('a ') for a in typing.get_args(inner))}]"
            return f"a list of {_describe(inner).removeprefix('a ').removeprefix('an ')}s"
        return f"a list [{', '.join(_describe(a) for a in args)}]"
    return {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}.get(hint, str(hint))


def _toml(value: Any) -> str:
    """A value as the TOML file spells it, shortened."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = repr(value) if math.isfinite(value) else "nan" if value != value else "inf" if value > 0 else "-inf"
    elif isinstance(value, str):
        text = json.dumps(value)
    elif isinstance(value, dict):
        text = "a table {" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(_toml(v) for v in value) + "]"
    else:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class _MismatchError(Exception):
    """A value of another type than its key takes."""


def _conform(value: Any, hint: Any) -> Any:
    """``value`` as a key of type ``hint`` holds it (a list as a tuple, an integer as a float); _MismatchError when it
    is of another type. A boolean is never a number, a string never a number, a number never a string."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arm in args:
            if arm is type(None):
                continue
            try:
                return _conform(value, arm)
            except _MismatchError:
                pass
        raise _MismatchError
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _MismatchError
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_conform(v, args[0]) for v in value)
        if len(value) != len(args):
            raise _MismatchError
        return tuple(_conform(v, a) for v, a in zip(value, args, strict=True))
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise _MismatchError
    if hint is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
        raise _MismatchError
    if hint is float:
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            try:
                v = float(value)
            except (OverflowError, ValueError) as exc:
                raise _MismatchError from exc
            if math.isfinite(v):
                return v
        raise _MismatchError
    if hint is str:
        if isinstance(value, str):
            return value
        raise _MismatchError
    raise _MismatchError


def _typed(section: str, data: dict[str, Any], where: str) -> dict[str, Any]:
    """The section's keys checked against the schema: names, types, and the ranges of :data:`_RANGES`."""
    hints = schema()[section]
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key not in hints:
            near = difflib.get_close_matches(key, list(hints), n=1)
            hint = f" (did you mean {section}.{near[0]}?)" if near else ""
            raise ConfigError(f"{where}: unknown key {section}.{key}{hint}; [{section}] takes "
                              f"{', '.join(hints)}")  # fmt: skip
        try:
            v = _conform(value, hints[key])
        except _MismatchError:
            raise ConfigError(f"{where}: {section}.{key} must be {_describe(hints[key])}, got {_toml(value)}") from None
        rng = _RANGES.get(f"{section}.{key}")
        if rng is not None:
            lo, hi, lo_open, hi_open = rng
            if not ((lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)):
                text = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}".replace("e+0", "e")
                raise ConfigError(f"{where}: {section}.{key} must be in {text}, got {_toml(value)}")
        out[key] = v
    return out


def _build(cls: Callable[..., Any], data: dict[str, Any], section: str, where: str, key: str = "") -> Any:
    """``cls(**data)``, its errors as ConfigError naming the file (and ``key``, the key they are about)."""
    try:
        return cls(**data)
    except (PvtolError, TypeError, ValueError, ArithmeticError) as exc:
        said = str(exc)
        named = said.startswith(f"{section}.")  # the message names its key already (``link.connect: ...``)
        raise ConfigError(f"{where}: {'' if named else f'[{section}] '}{key + ': ' if key else ''}{said}") from exc


def _read(path: str | Path) -> dict[str, Any]:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read configuration {path}: {exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not a TOML file: byte 0x{raw[exc.start]:02x} at offset {exc.start} (line "
                          f"{line}) is not UTF-8 text") from exc  # fmt: skip
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def load_config(path: str | Path | None, overrides: dict[str, dict[str, Any]] | None = None) -> Config:
    """Read and validate ``path`` (None: the defaults); ``overrides`` replace keys per section."""
    where = str(path) if path else ("the command line" if overrides else "defaults")
    data: dict[str, Any] = _read(path) if path is not None else {}
    for sec, values in (overrides or {}).items():
        if not isinstance(data.get(sec, {}), dict):
            raise ConfigError(f"{where}: [{sec}] must be a table, got {_toml(data[sec])}")
        data.setdefault(sec, {}).update(values)
    for sec in data:
        if sec not in _SECTIONS:
            near = difflib.get_close_matches(sec, _SECTIONS, n=1)
            hint = f" (did you mean [{near[0]}]?)" if near else ""
            raise ConfigError(f"{where}: unknown section [{sec}]{hint}; sections: {', '.join(_SECTIONS)}")
        if not isinstance(data[sec], dict):
            raise ConfigError(f"{where}: [{sec}] must be a table, got {sec} = {_toml(data[sec])}")
    d = {sec: _typed(sec, data.get(sec, {}), where) for sec in _SECTIONS}

    link = _build(LinkSpec, d["link"], "link", where)

    veh_d = d["vehicle"]
    lim: dict[str, Any] = {k: veh_d.pop(k) for k in ("tilt_max_deg", "thrust_min", "thrust_max") if k in veh_d}
    lo, hi = lim.get("thrust_min", Limits().thrust_min), lim.get("thrust_max", Limits().thrust_max)
    if lo >= hi:
        raise ConfigError(f"{where}: vehicle.thrust_min must be below vehicle.thrust_max, got {lo:g} and {hi:g}")
    if "tilt_max_deg" in lim:
        lim["tilt_max_rad"] = math.radians(lim.pop("tilt_max_deg"))
    inner = {}
    if "inner_att_p" in veh_d:
        inner["att_p"] = veh_d.pop("inner_att_p")
    if "inner_rate_bandwidth" in veh_d:
        inner["rate_bandwidth"] = veh_d.pop("inner_rate_bandwidth")
    limits = _build(Limits, lim, "vehicle", where, "vehicle.tilt_max_deg")  # the thrust limits: checked above
    inner_model = _build(InnerLoopModel, inner, "vehicle", where)
    vehicle = _build(VehicleSpec, {**veh_d, "limits": limits, "inner": inner_model}, "vehicle", where)

    gains_d = d["gains"]
    tuned = gains_d.pop("tuned", None)
    delta = gains_d.pop("delta", 1e-3)
    if "design_c" in gains_d:
        c = gains_d.pop("design_c")
        loop: dict[str, Any] = {k: gains_d.pop(k) for k in ("p", "a1", "a2") if k in gains_d}
        if gains_d:
            raise ConfigError(f"{where}: gains.design_c designs gains.a, b, c, d: do not give "
                              f"{', '.join(f'gains.{k}' for k in gains_d)}")  # fmt: skip
        gains = _build(lambda **kw: Gains.design(c, delta, **kw), loop, "gains", where,
                       f"gains.design_c = {_toml(c)} (with gains.delta = {_toml(delta)})")  # fmt: skip
    elif gains_d:
        base = ControlSpec().gains
        gains = _build(Gains, {**dataclasses.asdict(base), **gains_d}, "gains", where)
    else:
        gains = ControlSpec().gains
    # gains or L0 of the user's own (not the defaults): a gain schedule "auto" leaves them as they are
    own_gains = gains != ControlSpec().gains or vehicle.length_scale_m != VehicleSpec().length_scale_m
    violations = _build(gains.violations, {"delta": delta}, "gains", where)
    if tuned is None:
        tuned = bool(violations)
    if violations and tuned:
        log.warning("gains are tuned, outside the chapter's proof: %s fail for delta=%g", ", ".join(violations), delta)

    control = _build(ControlSpec, {**d["control"], "gains": gains, "gains_tuned": bool(tuned), "delta": delta,
                                   "own_gains": own_gains},
                     "control", where)  # fmt: skip
    if control.gain_schedule_file:  # read now: a bad schedule is the configuration's error, not the flight's
        from pvtol_mav.offboard.schedule import read_schedule

        _build(read_schedule, {"path": control.gain_schedule_file}, "control", where, "control.gain_schedule_file")
    mission = _build(MissionSpec, d["mission"], "mission", where)
    plain = {sec: _build(cls, d[sec], sec, where) for sec, cls in _PLAIN.items()}
    serve = plain.pop("serve")
    flight = _build(FlightSpec, {"vehicle": vehicle, "mission": mission, "control": control, **plain,
                                 "time_scale": link.time_scale, "vehicle_clock": link.vehicle_clock}, "link",
                    where)  # fmt: skip
    return Config(link, flight, serve)
