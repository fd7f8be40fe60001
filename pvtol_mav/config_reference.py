"""The configuration's keys as one table: section, key, type, unit, default, what is allowed, what it does.

Types and defaults are read from the spec dataclasses the loader builds (``pvtol_mav.config``); units, allowed
values and descriptions are the table ``_DOC`` below. Every field of those dataclasses must have a row here, and
every row a field: :func:`keys` raises otherwise, so that the generated pages (``docs/gen_reference.py``), the
shipped ``examples/default.toml`` and the ``flight.toml`` that ``pvtol-mav install-service`` writes cannot drift
from what the loader takes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from pvtol_mav.config import LinkSpec
from pvtol_mav.control.gains import Gains
from pvtol_mav.link.urls import FORMS
from pvtol_mav.offboard.setpoint import InnerLoopModel, Limits
from pvtol_mav.offboard.spec import (
    ControlSpec,
    FailsafeSpec,
    MissionSpec,
    PilotSpec,
    ReadinessSpec,
    TakeoffSpec,
    TrimSpec,
    VehicleSpec,
)
from pvtol_mav.serve.spec import ServeSpec

__all__ = ["SECTIONS", "Key", "default_toml", "keys", "markdown"]


@dataclass(frozen=True)
class Key:
    """One key of the configuration file. ``default`` None: left out by default (``example`` shows a value);
    ``bounds``: the inclusive range the loader enforces, where it is one."""

    section: str
    name: str
    type: str
    default: Any
    unit: str
    allowed: str
    text: str
    bounds: tuple[float, float] | None = None
    example: Any = None


@dataclass(frozen=True)
class _Doc:
    unit: str
    allowed: str
    text: str
    bounds: tuple[float, float] | None = None
    example: Any = None


def _d(unit: str, allowed: str, text: str, bounds: tuple[float, float] | None = None, example: Any = None) -> _Doc:
    return _Doc(unit, allowed, text, bounds, example)


#: What each section is for, in the file's order (the loader's ``_SECTIONS``).
SECTIONS: dict[str, str] = {
    "link": "The MAVLink connection to the autopilot, the service's own ids, signing and the arming confirmation.",
    "vehicle": "The vehicle as the laws see it: hover thrust, thrust model, the length scale L0, the setpoint "
    "limits and the autopilot's roll loop.",
    "gains": "The saturation levels of (2.63) and the altitude law (2.8)-(2.10), in the chapter's normalised "
    "units. Gains outside the chapter's proof must say `tuned = true` (a warning is logged); certified ones may "
    "say `tuned = false` and are then checked.",
    "control": "The control period, the derivative estimator and the plant's epsilon.",
    "mission": "Take-off by a smooth ramp, hover, a lateral trajectory, landing.",
    "pilot": "Pitch and yaw: held by loops, or flown by the pilot's sticks as the autopilot reads them.",
    "failsafe": "Timeouts (vehicle seconds at speed-up 1), the geofence around the take-off point, estimator "
    "resets, ground contact and spoofed streams.",
    "readiness": "When the vehicle is fit to fly: the autopilot's own verdict (pre-arm health, estimator flags) "
    "held for a while, and the arming retries.",
    "takeoff": "Lift-off before the take-off ramp: the spool-up, the lift-off height, the re-plan of a vehicle "
    "that leaps off the ground.",
    "trim": "Slow integral (trim) action beyond the chapter's law: a roll trim on the lateral axis and the hover "
    "thrust (or a climb-rate trim) on the altitude. `enabled = false` is the chapter's pure law.",
    "serve": "`pvtol-mav serve` only (`fly` reads and ignores it): how the long-running service keeps its link "
    "and what starts a mission.",
}

_DOC: dict[str, dict[str, _Doc]] = {
    "link": {
        "connect": _d("", FORMS, "the autopilot's MAVLink (`--connect` overrides it): PX4's offboard port; "
                      "ArduPilot's SITL: `tcp://127.0.0.1:5760`; a companion computer: `serial:///dev/serial0:921600`"),
        "autopilot": _d("", "`auto`, `px4`, `ardupilot`", "the autopilot's dialect (auto: from its HEARTBEAT)"),
        "backend": _d("", "`pymavlink`, `mavsdk`", "what carries the link: pymavlink, or MAVSDK 4.x "
                      "(mavlink_direct; signing and tlogs through a proxy on loopback)"),
        "sysid": _d("", "1..255", "the service's own MAVLink system id (the vehicle's)", (1, 255)),
        "compid": _d("", "1..255", "the service's own component id (191: MAV_COMP_ID_ONBOARD_COMPUTER)", (1, 255)),
        "signing_key": _d("", "a file of 64 hex characters, mode 0600", "MAVLink 2 signing: both ends then refuse "
                          "every frame not signed with the key", example="/etc/pvtol-mav/mavlink.key"),
        "time_scale": _d("", "[0.1, 1000]", "vehicle seconds per wall second (a sped-up SITL); timeouts scale "
                         "with it", (0.1, 1000.0)),
        "vehicle_clock": _d("", "true, false", "a lockstep SITL: the service runs on the vehicle's clock "
                            "(deadlines in vehicle time, the wall clock only bounds a silent vehicle)"),
        "confirm_arm": _d("", "`remote`, `always`", "a real vehicle arms only with `--arm` or a typed `arm`: "
                          "remote = on a serial line or a non-loopback address; always = on loopback too (a "
                          "router on the companion: mavlink-router, MAVProxy)"),
    },
    "vehicle": {
        "hover_thrust": _d("collective [0..1]", "a number in [0.05, 0.95], `param` or `estimate`",
                           "the hover collective: a number, the autopilot's parameter (MPC_THR_HOVER / "
                           "MOT_THST_HOVER), or `estimate` (starts from the parameter, corrected online from "
                           "the altitude error)"),
        "inner_from_autopilot": _d("", "true, false", "read the roll loop's attitude gain from the autopilot's "
                                   "parameters (PX4 MC_ROLL_P, ArduCopter 1/ATC_INPUT_TC)"),
        "thrust_model_factor": _d("", "a number in [0, 1] or `auto`", "PX4's THR_MDL_FAC meaning: 0 raw (thrust ~ "
                                  "command^2), 1 linear; auto: 1 where ArduPilot takes `thrust` as a thrust, else 0"),
        "length_scale_m": _d("m", "[0.05, 100]", "the chapter's L0 (T0 = sqrt(L0 / g)): it sets the loops' "
                             "bandwidth; choose it for the link's delay", (0.05, 100.0)),
        "tilt_max_deg": _d("deg", "(0, 90)", "tilt limit enforced on every setpoint"),
        "thrust_min": _d("collective [0..1]", "0 <= thrust_min < thrust_max <= 1", "lowest collective sent"),
        "thrust_max": _d("collective [0..1]", "0 <= thrust_min < thrust_max <= 1", "highest collective sent"),
        "inner_att_p": _d("1/s", "a number > 0", "the autopilot's roll attitude gain K_att (PX4 MC_ROLL_P), "
                          "when not read from the autopilot"),
        "inner_rate_bandwidth": _d("1/s", "a number > 0", "the bandwidth K_r of the autopilot's roll-rate loop"),
    },
    "gains": {
        "a": _d("normalised", "a number > 0", "saturation level of (2.63); bounds |u2|"),
        "b": _d("normalised", "a number > 0", "saturation level of (2.63)"),
        "c": _d("normalised", "a number > 0", "saturation level of (2.63); bounds the roll demand"),
        "d": _d("normalised", "a number > 0", "saturation level of (2.63); bounds the lateral speed far away"),
        "p": _d("rad", "0 < p < pi/2", "roll saturation inside the altitude law (2.8)"),
        "a1": _d("normalised", "a number > 0", "altitude gain of (2.10): s^2 + a1 s + a2"),
        "a2": _d("normalised", "a number > 0", "altitude gain of (2.10)"),
        "tuned": _d("", "true, false", "true: the gains are outside the chapter's proof (a warning lists the "
                    "constraints that fail); false: they are checked against (2.53)-(2.57) and refused if they "
                    "fail. Left out: true exactly when they fail"),
        "delta": _d("normalised", "a number > 0", "the delta of the constraints (2.53)-(2.57)"),
        "design_c": _d("normalised", "a number > 0 (then give no a, b, c, d)", "design the smallest certified a, "
                       "b, d for this c (Gains.design) instead of giving them", example=0.13),
    },
    "control": {
        "period_s": _d("s", "[0.004, 0.5]", "the control period; the telemetry interval asked of the autopilot",
                       (0.004, 0.5)),
        "estimator": _d("", "`auto`, `autopilot`, `backward`, `filtered`, `alpha-beta`", "the velocities: "
                        "auto: the autopilot's while they agree with its positions' rate (within 0.2 m over 2 s), "
                        "else the positions' (filtered) for the rest of the flight; the autopilot's always; or "
                        "differentiated positions (backward: the chapter's; filtered: low-pass; alpha-beta: a "
                        "constant-velocity Kalman filter)"),
        "eps": _d("normalised", "a number", "epsilon of (2.1), for the Olfati-Saber coordinates"),
        "unused_streams": _d("", "`auto`, `keep`, `off`", "off: the autopilot's streams on this link that no flight "
                             "reads (ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, VFR_HUD, BATTERY_STATUS, HOME_POSITION; "
                             "on PX4 HIGHRES_IMU, ODOMETRY, ALTITUDE and the rest it streams unasked) are turned off "
                             "at the set-up: each costs the receive path as much as a position sample (the intervals "
                             "are per link: a ground station's own link keeps them); auto: off on PX4, kept on "
                             "ArduPilot, where it changes how the real ArduCopter flies (docs/guide/flight.md)"),
        "range_height_m": _d("m", "0 or [0.1, 100]", "below this height the height flown is the downward "
                             "rangefinder's (DISTANCE_SENSOR, asked at the control period) where the autopilot has "
                             "one (PX4 SIH does): the estimate's height corrected by what the range sees of it, "
                             "tracked at 1 Hz, held while the range is away; the estimate's height resets taken out "
                             "(offboard/rangeheight.py). A GPS-grade height wanders 0.2 m, which a 20 cm hover "
                             "flies into the ground; over uneven ground the height follows the ground. 0: the "
                             "estimate's height always", (0.0, 100.0)),
        "velocity_bias_s": _d("s", "0 or [0.2, 60]", "the autopilot's lateral velocity is used less its slow "
                              "disagreement with its positions' rate, found with this time constant (learnt while "
                              "the vehicle moves slower than 0.15 m/s, at most 0.1 m/s): ArduCopter's EKF3 reads "
                              "+2 cm/s in a still hover, which the law would balance 2 cm off the reference; 0: the "
                              "velocity as it is", (0.2, 60.0)),
        "gain_schedule": _d("", "`auto`, `on`, `off`", "the gains for the link measured in flight (its round trip "
                            "and loss; docs/guide/schedule.md): on: the schedule's sets replace the gains and L0, "
                            "chosen at arming and changed in the hover as the link changes; off: the gains as "
                            "configured, always; auto: on unless the configuration's gains or L0 are not the "
                            "defaults"),
        "gain_schedule_file": _d("", "a path, or empty", "the schedule's sets (`pvtol-mav tune --schedule`); empty: "
                                 "the shipped one (pvtol_mav/control/schedule.py)"),
    },
    "mission": {
        "takeoff_alt_m": _d("m", "[0.1, 50]", "the hover height above the take-off point", (0.1, 50.0)),
        "takeoff_ramp_s": _d("s", "[0.5, 120]", "duration of the take-off ramp", (0.5, 120.0)),
        "hover_s": _d("s", "[0, 3600]", "hover before the trajectory", (0.0, 3600.0)),
        "trajectory": _d("", "`step`, `waypoints`, `sinusoid`, `none`", "the lateral trajectory after the hover"),
        "step_m": _d("m", "within ±100", "step: the lateral step, to the right of the take-off heading",
                     (-100.0, 100.0)),
        "step_ramp_s": _d("s", "[0, 3600]", "step: 0 is a raw step, absorbed by the saturations; else a smooth "
                          "ramp of this duration", (0.0, 3600.0)),
        "waypoints": _d("[s, m]", "a list of [t_s, lateral_m] pairs (needed by `waypoints`)", "waypoints: times "
                        "from the trajectory's start and lateral positions"),
        "sine_amplitude_m": _d("m", "a number", "sinusoid: the amplitude"),
        "sine_period_s": _d("s", "> 0.5", "sinusoid: the period; whole periods are flown within trajectory_s"),
        "sine_fade_s": _d("s", "[0, half the whole periods flown]", "sinusoid: the amplitude fades in and out "
                          "over this (continuous velocity and acceleration)"),
        "trajectory_s": _d("s", "[0, 3600]", "duration of the trajectory, then its end is held",
                           (0.0, 3600.0)),
        "land_ramp_s": _d("s", "[0.5, 120]", "duration of the landing ramp", (0.5, 120.0)),
        "autostart": _d("", "true, false", "false: wait for a take-off command (MQTT, or with `serve` the next "
                        "mission's trigger) after streaming starts"),
    },
    "pilot": {
        "mode": _d("", "`hold`, `sticks`", "hold: pitch holds the plane, yaw the take-off heading; sticks: the "
                   "pilot's sticks as the autopilot reads them (its RC map and calibration from its parameters; "
                   "PX4: also its own MANUAL_CONTROL), nose down for stick forward"),
        "pitch_channel": _d("", "a channel in 1..18", "overrides the autopilot's RCMAP_PITCH / RC_MAP_PITCH (left "
                            "out: its map)", example=2),
        "yaw_channel": _d("", "a channel in 1..18", "overrides RCMAP_YAW / RC_MAP_YAW (left out: its map)",
                          example=4),
        "max_pitch_deg": _d("deg", "a number", "pitch at full stick"),
        "max_yaw_rate_deg_s": _d("deg/s", "a number", "yaw rate at full stick, right +"),
        "along_kp": _d("1/m (acceleration / g per m)", "a number", "pitch demand per along-track error (hold)"),
        "along_kd": _d("s/m (acceleration / g per m/s)", "a number", "pitch demand per along-track speed (hold)"),
    },
    "failsafe": {
        "telemetry_timeout_s": _d("s", "[0.05, 5]", "no position sample this long: no more setpoints, LAND "
                                  "commanded", (0.05, 5.0)),
        "heartbeat_timeout_s": _d("s", "[0.5, 30]", "nothing at all from the autopilot this long: the heartbeat "
                                  "failsafe", (0.5, 30.0)),
        "fence_lateral_m": _d("m", "[0.5, 1000]", "geofence across the take-off heading: beyond it, LAND",
                              (0.5, 1000.0)),
        "fence_along_m": _d("m", "[0.5, 1000]", "geofence along the take-off heading", (0.5, 1000.0)),
        "fence_alt_m": _d("m", "[0.5, 1000]", "geofence in altitude above the take-off point", (0.5, 1000.0)),
        "reset_jump_m": _d("m", "[0.05, 100]", "a position step this much beyond what the velocity explains is "
                           "an estimator reset (re-anchored before take-off, shifted and landed in flight)",
                           (0.05, 100.0)),
        "ground_contact_s": _d("s", "[0.2, 30]", "below a fifth of the reference this long in flight (the "
                               "autopilot's landed state: at once), on the ground: lift off again (`takeoff.relifts`), "
                               "then land", (0.2, 30.0)),
        "on_spoof": _d("", "`land`, `hold`", "a second stream claiming to be the autopilot (unsigned link): land, "
                       "or hand the vehicle to the autopilot's hold mode"),
    },
    "readiness": {
        "timeout_s": _d("s (vehicle)", "[1, 3600]", "the autopilot's verdict and the arming must come within this "
                        "from connection", (1.0, 3600.0)),
        "settle_s": _d("s (vehicle)", "[0, 60]", "the verdict held this long with no estimator reset",
                       (0.0, 60.0)),
        "arm_retry_s": _d("s (vehicle)", "[0.2, 30]", "arming refused is retried this often", (0.2, 30.0)),
        "require_prearm": _d("", "true, false", "false: ignore SYS_STATUS's pre-arm bit (an autopilot that never "
                             "sets it)"),
        "require_estimator": _d("", "true, false", "false: ignore the estimator flags (only LOCAL_POSITION_NED is "
                                "needed)"),
        "px4_events": _d("", "a path, or empty", "PX4's event metadata (its build's "
                         "`events/all_events.json.xz`) for its events' texts; empty: the bundled subset (the "
                         "events the built-in SITL sends), others shown by their id"),
    },
    "takeoff": {
        "liftoff_height_m": _d("m", "[0.005, 1]", "up this much, the vehicle has lifted off and the take-off ramp "
                               "starts from where it is", (0.005, 1.0)),
        "spool_u1_start": _d("thrust / weight", "0 <= spool_u1_start <= spool_u1_max <= 2.5",
                             "the collective's ramp after arming starts here"),
        "spool_u1_rate": _d("thrust / weight per s", "[0.01, 5]", "how fast the collective ramps", (0.01, 5.0)),
        "spool_u1_max": _d("thrust / weight", "0 <= spool_u1_start <= spool_u1_max <= 2.5", "the ramp's end"),
        "liftoff_climb_m_s": _d("m/s", "[0.05, 2]", "climb-rate autopilots: the gentle climb demanded until "
                                "lift-off", (0.05, 2.0)),
        "liftoff_timeout_s": _d("s", "[1, 120]", "no lift-off within this after arming: the flight fails",
                                (1.0, 120.0)),
        "relifts": _d("", "0..5", "ground contact in flight: lift off again this many times, then land and fail",
                      (0, 5)),
        "replan_dv_m_s": _d("m/s", "[0.05, 10]", "climbing this much faster than the ramp: the rest of the "
                            "take-off is re-planned from the vehicle's height and climb rate", (0.05, 10.0)),
        "replan_decel_m_s2": _d("m/s²", "[0.5, 20]", "the re-planned take-off's deceleration bound",
                                (0.5, 20.0)),
        "brake_decel_m_s2": _d("m/s²", "[0.5, 9]", "a leap no such re-plan could stop at the take-off height (a low "
                               "take-off) is braked first, up to this", (0.5, 9.0)),
        "unwind_s": _d("s", "[0.05, 10]", "climb-rate meaning: the climb asked for on the ground and not climbed "
                       "is taken back within this after lift-off", (0.05, 10.0)),
    },
    "trim": {
        "enabled": _d("", "true, false", "false: the chapter's pure law, no integral action"),
        "lateral_time_s": _d("s", "[0.2, 600]", "time constant with which a roll trim or estimate bias is taken "
                             "out", (0.2, 600.0)),
        "altitude_time_s": _d("s", "[0.2, 600]", "time constant of the hover-thrust estimate (or climb-rate "
                              "trim)", (0.2, 600.0)),
        "max_roll_deg": _d("deg", "(0, 15]", "the roll trim's clamp"),
        "window_m": _d("m", "[0.01, 10]", "the trims integrate only within this of the reference",
                       (0.01, 10.0)),
    },
    "serve": {
        "link_silence_s": _d("s (vehicle)", "[0.05, 600]", "no autopilot HEARTBEAT this long: the link is lost",
                             (0.05, 600.0)),
        "reconnect_min_s": _d("s", "[0.05, 600]", "backoff reopening a device that failed, doubling...",
                              (0.05, 600.0)),
        "reconnect_max_s": _d("s", "[0.05, 600], at least reconnect_min_s", "...up to this", (0.05, 600.0)),
        "mavlink_trigger": _d("", "true, false", "MISSION_START / NAV_LAND addressed to component 191 start / "
                              "land a mission..."),
        "gcs_sysids": _d("", "a non-empty list of system ids in 1..255", "...from these ground-station system ids "
                         "only (others: DENIED, counted)"),
        "rc_channel": _d("", "0, or a channel in 5..18", "an RC switch: high (>= 1700 us) takes off, low "
                         "(<= 1300 us) lands; 0: none"),
        "max_missions": _d("", "0..1000000", "exit after this many missions (0: never); for test rigs and soaks",
                           (0, 1_000_000)),
        "status_file": _d("", "a path", "JSON that `pvtol-mav health` reads, rewritten every second",
                          example="/run/pvtol-mav/status.json"),
    },
}

# the [vehicle] keys that the loader maps onto Limits and InnerLoopModel, and the [gains] keys beyond Gains
_VEHICLE_MAPPED = {
    "tilt_max_deg": (Limits, "tilt_max_rad"),
    "thrust_min": (Limits, "thrust_min"),
    "thrust_max": (Limits, "thrust_max"),
    "inner_att_p": (InnerLoopModel, "att_p"),
    "inner_rate_bandwidth": (InnerLoopModel, "rate_bandwidth"),
}
_TYPES = {"float": "float", "int": "integer", "bool": "boolean", "str": "string"}


def _type_name(annotation: str) -> str:
    parts = [p.strip() for p in str(annotation).split("|")]
    out = []
    for p in parts:
        if p == "None":
            continue
        if p.startswith("tuple[tuple[float, float]"):
            out.append("list of [float, float]")
        elif p.startswith("tuple[int"):
            out.append("list of integers")
        else:
            out.append(_TYPES.get(p, p))
    return " or ".join(out)


def _fields(cls: type, skip: tuple[str, ...] = ()) -> list[tuple[str, str, Any]]:
    inst = cls() if cls is not Gains else ControlSpec().gains
    return [(f.name, str(f.type), getattr(inst, f.name)) for f in dataclasses.fields(cls) if f.name not in skip]


def _section_fields(section: str) -> list[tuple[str, str, Any]]:
    """(key, type annotation, default) of each key of ``section``, as the loader reads them."""
    if section == "link":
        return _fields(LinkSpec)
    if section == "vehicle":
        rows = _fields(VehicleSpec, skip=("limits", "inner"))
        for key, (cls, attr) in _VEHICLE_MAPPED.items():
            ftype = {f.name: str(f.type) for f in dataclasses.fields(cls)}[attr]
            value = getattr(cls(), attr)
            rows.append((key, ftype, round(math.degrees(value), 9) if attr == "tilt_max_rad" else value))
        return rows
    if section == "gains":
        delta = ControlSpec().delta
        gains = ControlSpec().gains
        return [*_fields(Gains), ("tuned", "bool", bool(gains.violations(delta))), ("delta", "float", delta),
                ("design_c", "float | None", None)]  # fmt: skip
    if section == "control":
        return _fields(ControlSpec, skip=("gains", "gains_tuned", "delta", "own_gains"))
    cls = {"mission": MissionSpec, "pilot": PilotSpec, "failsafe": FailsafeSpec, "readiness": ReadinessSpec,
           "takeoff": TakeoffSpec, "trim": TrimSpec, "serve": ServeSpec}[section]  # fmt: skip
    return _fields(cls)


def _range_text(key: str) -> tuple[str, tuple[float, float] | None] | None:
    """The allowed range of a key the loader translates, from the loader's own table where it has one."""
    import pvtol_mav.config as config

    spec = getattr(config, "_RANGES", {}).get(key)
    if spec is None:
        return None
    lo, hi, lo_open, hi_open = spec
    text = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    return text, (None if lo_open or hi_open else (lo, hi))


def keys() -> list[Key]:
    """Every key of every section, in the file's order; raises if the table and the dataclasses disagree."""
    out: list[Key] = []
    for section in SECTIONS:
        docs = _DOC[section]
        fields = _section_fields(section)
        names = [f[0] for f in fields]
        missing, extra = set(names) - set(docs), set(docs) - set(names)
        if missing or extra:
            raise RuntimeError(f"config_reference: [{section}] undocumented {sorted(missing)}, "
                               f"documented but unknown {sorted(extra)}")  # fmt: skip
        for name, ftype, default in fields:
            doc = docs[name]
            ranged = _range_text(f"{section}.{name}")
            if ranged is not None:
                allowed = ranged[0] + (f"; {doc.allowed}" if "thrust_min <" in doc.allowed else "")
                doc = dataclasses.replace(doc, allowed=allowed, bounds=ranged[1])
            if isinstance(default, tuple):
                default = [list(v) if isinstance(v, tuple) else v for v in default]
            out.append(Key(section, name, _type_name(ftype), default, doc.unit, doc.allowed, doc.text, doc.bounds,
                           doc.example))  # fmt: skip
    return out


def toml_value(v: Any) -> str:
    """A Python value as a TOML literal."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v) if not v.is_integer() or abs(v) >= 1e16 else f"{v:.1f}"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML literal for {v!r}")


def _wrap(text: str, width: int) -> list[str]:
    lines: list[str] = []
    line = ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*lines, line] if line else lines


def _plain(text: str) -> str:
    return text.replace("`", "")


def default_toml() -> str:
    """The configuration file with every section and key at its default, each commented; keys left out by
    default are shown commented out with an example value. ``load_config`` of it equals the defaults."""
    out = ["# pvtol-mav flight configuration: every section and key, at its default (every key is optional).",
           "# Generated from the configuration's specification: python -m pvtol_mav.config_reference > FILE;",
           "# types, units and ranges: the documentation's configuration reference.", ""]  # fmt: skip
    by_section: dict[str, list[Key]] = {}
    for k in keys():
        by_section.setdefault(k.section, []).append(k)
    for section, about in SECTIONS.items():
        out += [f"# {line}" for line in _wrap(_plain(about), 110)]
        out.append(f"[{section}]")
        for k in by_section[section]:
            unit = f" [{k.unit}]" if k.unit else ""
            note = f"{_plain(k.text)}{unit}; allowed: {_plain(k.allowed)}"
            out += [f"# {line}" for line in _wrap(note, 110)]
            if k.default is None:
                out.append(f"# {k.name} = {toml_value(k.example)}")
            else:
                out.append(f"{k.name} = {toml_value(k.default)}")
        out.append("")
    return "\n".join(out)


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def markdown() -> str:
    """The configuration reference as a Markdown page: a table per section."""
    out = ["# Configuration reference", "",
           "The flight configuration is a TOML file (`--config FILE`); every section and key is optional, and a "
           "key left out takes its default. An unknown section or key, or a value outside what is allowed, is "
           "an error naming the file and the key. This page is generated from the configuration's "
           "specification when the site is built; "
           "`examples/default.toml` and the `flight.toml` that `pvtol-mav install-service` writes come from the "
           "same source.", ""]
    by_section: dict[str, list[Key]] = {}
    for k in keys():
        by_section.setdefault(k.section, []).append(k)
    for section, about in SECTIONS.items():
        out += [f"## `[{section}]`", "", about, "",
                "| key | type | unit | default | allowed | what it does |", "|---|---|---|---|---|---|"]  # fmt: skip
        for k in by_section[section]:
            default = "left out" if k.default is None else f"`{toml_value(k.default)}`"
            if k.default is None:
                default += f" (e.g. `{toml_value(k.example)}`)"
            out.append(f"| `{k.name}` | {k.type} | {_md(k.unit) or '-'} | {_md(default)} | {_md(k.allowed)} | "
                       f"{_md(k.text)} |")  # fmt: skip
        out.append("")
    out += ["## The whole file at its defaults", "", "```toml", default_toml().rstrip(), "```", ""]
    return "\n".join(out)


if __name__ == "__main__":
    print(default_toml(), end="")
