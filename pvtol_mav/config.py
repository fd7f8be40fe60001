"""The flight configuration file (TOML), validated: every error names the key and what is allowed.

Sections: ``[link]``, ``[vehicle]``, ``[gains]``, ``[control]``, ``[mission]``, ``[pilot]``, ``[failsafe]``,
``[readiness]``, ``[takeoff]``, ``[trim]``, ``[serve]`` (``pvtol-mav serve`` only). All
keys are optional; ``examples/`` has commented files. Gains outside the chapter's proof must say
``tuned = true`` (a warning is logged); certified ones may say ``tuned = false`` and are then checked.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvtol_mav.control.gains import Gains
from pvtol_mav.errors import PvtolError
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
        if not 1 <= self.sysid <= 255 or not 1 <= self.compid <= 255:
            raise ConfigError(f"link.sysid and link.compid must be in 1..255, got {self.sysid}, {self.compid}")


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


def _keys(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _check_keys(section: str, data: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = set(data) - allowed
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) [{section}] {', '.join(sorted(unknown))}; "
                          f"allowed: {', '.join(sorted(allowed))}")  # fmt: skip


def _build(cls: Callable[..., Any], data: dict[str, Any], section: str, where: str) -> Any:
    try:
        return cls(**data)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: [{section}] {exc}") from exc


def load_config(path: str | Path | None, overrides: dict[str, dict[str, Any]] | None = None) -> Config:
    """Read and validate ``path`` (None: the defaults); ``overrides`` replace keys per section."""
    where = str(path) if path else "defaults"
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except OSError as exc:
            raise ConfigError(f"cannot read configuration {path}: {exc.strerror}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    for sec, values in (overrides or {}).items():
        data.setdefault(sec, {}).update(values)
    unknown = set(data) - set(_SECTIONS)
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(sorted(unknown))}; allowed: {', '.join(_SECTIONS)}")
    for sec in _SECTIONS:
        if not isinstance(data.get(sec, {}), dict):
            raise ConfigError(f"{where}: [{sec}] must be a table")

    link_d = dict(data.get("link", {}))
    _check_keys("link", link_d, _keys(LinkSpec), where)
    link = _build(LinkSpec, link_d, "link", where)

    veh_d = dict(data.get("vehicle", {}))
    _check_keys("vehicle", veh_d, (_keys(VehicleSpec) - {"limits", "inner"}) | _VEHICLE_EXTRA, where)
    lim = {k: veh_d.pop(k) for k in ("tilt_max_deg", "thrust_min", "thrust_max") if k in veh_d}
    if "tilt_max_deg" in lim:
        lim["tilt_max_rad"] = math.radians(float(lim.pop("tilt_max_deg")))
    inner = {}
    if "inner_att_p" in veh_d:
        inner["att_p"] = veh_d.pop("inner_att_p")
    if "inner_rate_bandwidth" in veh_d:
        inner["rate_bandwidth"] = veh_d.pop("inner_rate_bandwidth")
    limits = _build(Limits, lim, "vehicle", where)
    inner_model = _build(InnerLoopModel, inner, "vehicle", where)
    vehicle = _build(VehicleSpec, {**veh_d, "limits": limits, "inner": inner_model}, "vehicle", where)

    gains_d = dict(data.get("gains", {}))
    _check_keys("gains", gains_d, {"a", "b", "c", "d", "p", "a1", "a2", "tuned", "delta", "design_c"}, where)
    tuned = gains_d.pop("tuned", None)
    delta = float(gains_d.pop("delta", 1e-3))
    if "design_c" in gains_d:
        c = gains_d.pop("design_c")
        loop = {k: gains_d.pop(k) for k in ("p", "a1", "a2") if k in gains_d}
        if gains_d:
            raise ConfigError(f"{where}: [gains] design_c designs a, b, c, d: do not give {', '.join(gains_d)}")
        gains = _build(lambda **kw: Gains.design(c, delta, **kw), loop, "gains", where)
    elif gains_d:
        base = ControlSpec().gains
        gains = _build(Gains, {**dataclasses.asdict(base), **gains_d}, "gains", where)
    else:
        gains = ControlSpec().gains
    violations = gains.violations(delta)
    if tuned is None:
        tuned = bool(violations)
    if violations and tuned:
        log.warning("gains are tuned, outside the chapter's proof: %s fail for delta=%g", ", ".join(violations), delta)

    ctl_d = dict(data.get("control", {}))
    _check_keys("control", ctl_d, {"period_s", "estimator", "eps"}, where)
    control = _build(ControlSpec, {**ctl_d, "gains": gains, "gains_tuned": bool(tuned), "delta": delta}, "control",
                     where)  # fmt: skip

    mis_d = dict(data.get("mission", {}))
    _check_keys("mission", mis_d, _keys(MissionSpec), where)
    if "waypoints" in mis_d:
        mis_d["waypoints"] = tuple(tuple(w) for w in mis_d["waypoints"])
    mission = _build(MissionSpec, mis_d, "mission", where)
    plain: dict[str, Any] = {}
    for sec, cls in _PLAIN.items():
        d = dict(data.get(sec, {}))
        _check_keys(sec, d, _keys(cls), where)
        plain[sec] = _build(cls, d, sec, where)
    serve = plain.pop("serve")
    flight = _build(FlightSpec, {"vehicle": vehicle, "mission": mission, "control": control, **plain,
                                 "time_scale": link.time_scale, "vehicle_clock": link.vehicle_clock}, "link",
                    where)  # fmt: skip
    return Config(link, flight, serve)
