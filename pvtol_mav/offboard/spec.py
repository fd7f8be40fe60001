"""What a flight needs to know, as validated frozen dataclasses (the TOML configuration builds them)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pvtol_mav.control.gains import Gains
from pvtol_mav.errors import PvtolError
from pvtol_mav.offboard.setpoint import InnerLoopModel, Limits


class SpecError(PvtolError, ValueError):
    """A flight specification value out of range; the message names the key and the allowed values."""


def _check(cond: bool, key: str, allowed: str, value: object) -> None:
    if not cond:
        raise SpecError(f"{key} must be {allowed}, got {value!r}")


@dataclass(frozen=True)
class VehicleSpec:
    """``hover_thrust``: a number, ``"param"`` (MPC_THR_HOVER / MOT_THST_HOVER) or ``"estimate"`` (starts from the
    parameter and corrects it online from the altitude error). ``length_scale_m``: the chapter's L0.
    ``thrust_model_factor``: PX4's THR_MDL_FAC meaning (0: thrust ~ command^2, 1: thrust-linear) or ``"auto"``: 1
    where ArduPilot takes ``thrust`` as a thrust (its throttle is linearised by MOT_THST_EXPO), else 0."""

    hover_thrust: float | str = "estimate"
    inner_from_autopilot: bool = True  # read the roll loop's gains from the autopilot's parameters
    thrust_model_factor: float | str = "auto"
    length_scale_m: float = 1.0
    limits: Limits = field(default_factory=Limits)
    inner: InnerLoopModel = field(default_factory=InnerLoopModel)

    def __post_init__(self) -> None:
        h = self.hover_thrust
        _check(h in ("param", "estimate") or (isinstance(h, (int, float)) and 0.05 <= float(h) <= 0.95),
               "vehicle.hover_thrust", "a number in [0.05, 0.95], 'param' or 'estimate'", h)  # fmt: skip
        f = self.thrust_model_factor
        _check(f == "auto" or (isinstance(f, (int, float)) and not isinstance(f, bool) and 0.0 <= f <= 1.0),
               "vehicle.thrust_model_factor", "in [0, 1] or 'auto'", f)  # fmt: skip
        _check(0.05 <= self.length_scale_m <= 100.0, "vehicle.length_scale_m", "in [0.05, 100]", self.length_scale_m)


@dataclass(frozen=True)
class MissionSpec:
    """Take-off to ``takeoff_alt_m`` by a smooth ramp, hover, a lateral trajectory, land. Times [s]."""

    takeoff_alt_m: float = 1.0
    takeoff_ramp_s: float = 4.0
    hover_s: float = 12.0
    trajectory: str = "step"  # step | waypoints | sinusoid | none
    step_m: float = 2.0
    step_ramp_s: float = 0.0  # 0: a raw step, absorbed by the saturations
    waypoints: tuple[tuple[float, float], ...] = ()  # (time from trajectory start [s], lateral [m])
    sine_amplitude_m: float = 0.5
    sine_period_s: float = 8.0
    sine_fade_s: float = (
        4.0  # the amplitude fades in and out over this, so that velocity and acceleration are continuous
    )
    trajectory_s: float = 12.0
    land_ramp_s: float = 4.0
    autostart: bool = True  # false: wait for a take-off command (MQTT) after streaming starts

    @property
    def sine_whole_periods_s(self) -> float:
        """The sinusoid's duration: the whole periods within ``trajectory_s`` (at least one) [s]."""
        return max(1, int(self.trajectory_s // self.sine_period_s)) * self.sine_period_s

    def __post_init__(self) -> None:
        _check(0.1 <= self.takeoff_alt_m <= 50.0, "mission.takeoff_alt_m", "in [0.1, 50]", self.takeoff_alt_m)
        for key in ("takeoff_ramp_s", "land_ramp_s"):
            _check(0.5 <= getattr(self, key) <= 120.0, f"mission.{key}", "in [0.5, 120]", getattr(self, key))
        for key in ("hover_s", "trajectory_s", "step_ramp_s"):
            _check(0.0 <= getattr(self, key) <= 3600.0, f"mission.{key}", "in [0, 3600]", getattr(self, key))
        _check(self.trajectory in ("step", "waypoints", "sinusoid", "none"), "mission.trajectory",
               "one of step, waypoints, sinusoid, none", self.trajectory)  # fmt: skip
        _check(abs(self.step_m) <= 100.0, "mission.step_m", "within +-100", self.step_m)
        _check(self.sine_period_s > 0.5, "mission.sine_period_s", "> 0.5", self.sine_period_s)
        if self.trajectory == "sinusoid":
            whole = self.sine_whole_periods_s
            _check(0.0 <= self.sine_fade_s <= whole / 2, "mission.sine_fade_s",
                   f"in [0, {whole / 2:g}] (half the whole periods flown)", self.sine_fade_s)  # fmt: skip
        if self.trajectory == "waypoints":
            _check(len(self.waypoints) >= 1, "mission.waypoints", "a list of [t_s, lateral_m] pairs", self.waypoints)


@dataclass(frozen=True)
class FailsafeSpec:
    """Timeouts [s of vehicle time at speed-up 1] and the geofence [m] around the take-off point."""

    telemetry_timeout_s: float = 0.3
    heartbeat_timeout_s: float = 3.0
    fence_lateral_m: float = 10.0
    fence_along_m: float = 10.0
    fence_alt_m: float = 10.0
    reset_jump_m: float = 0.3  # a position step this much beyond what the velocity explains: an estimator reset
    ground_contact_s: float = 1.0  # 80 % below the reference this long in flight (the landed state: at once)
    on_spoof: str = "land"  # a second stream claiming to be the autopilot (link/guard.py): land | hold

    def outside_fence(self, lat_m: float, along_m: float, up_m: float) -> str:
        """Where the plane's position is beyond the geofence, or ""."""
        if abs(lat_m) > self.fence_lateral_m or abs(along_m) > self.fence_along_m or up_m > self.fence_alt_m:
            return f"lateral {lat_m:.2f} m, along {along_m:.2f} m, up {up_m:.2f} m"
        return ""

    def __post_init__(self) -> None:
        _check(0.05 <= self.reset_jump_m <= 100.0, "failsafe.reset_jump_m", "in [0.05, 100]", self.reset_jump_m)
        _check(self.on_spoof in ("land", "hold"), "failsafe.on_spoof", "land or hold", self.on_spoof)
        _check(0.2 <= self.ground_contact_s <= 30.0, "failsafe.ground_contact_s", "in [0.2, 30]",
               self.ground_contact_s)  # fmt: skip
        _check(0.05 <= self.telemetry_timeout_s <= 5.0, "failsafe.telemetry_timeout_s", "in [0.05, 5]",
               self.telemetry_timeout_s)  # fmt: skip
        _check(0.5 <= self.heartbeat_timeout_s <= 30.0, "failsafe.heartbeat_timeout_s", "in [0.5, 30]",
               self.heartbeat_timeout_s)  # fmt: skip
        for key in ("fence_lateral_m", "fence_along_m", "fence_alt_m"):
            _check(0.5 <= getattr(self, key) <= 1000.0, f"failsafe.{key}", "in [0.5, 1000]", getattr(self, key))


@dataclass(frozen=True)
class PilotSpec:
    """Pitch and yaw: ``hold`` (loops) or ``sticks``: the pilot's sticks as the autopilot reads them, its channel
    map and calibration read from its parameters (``link/dialects/sticks.py``), full stick ``max_pitch_deg`` of
    pitch and ``max_yaw_rate_deg_s`` of yaw rate. ``pitch_channel``/``yaw_channel`` (1-based) override the
    autopilot's map (ArduPilot RCMAP_PITCH/RCMAP_YAW, PX4 RC_MAP_PITCH/RC_MAP_YAW); None: its map."""

    mode: str = "hold"
    pitch_channel: int | None = None
    yaw_channel: int | None = None
    max_pitch_deg: float = 15.0
    max_yaw_rate_deg_s: float = 60.0
    along_kp: float = 0.4  # [rad per m]... pitch demand per along-track error, as an acceleration / g
    along_kd: float = 0.6

    def __post_init__(self) -> None:
        _check(self.mode in ("hold", "sticks"), "pilot.mode", "hold or sticks", self.mode)
        for key in ("pitch_channel", "yaw_channel"):
            v = getattr(self, key)
            _check(v is None or (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 18), f"pilot.{key}",
                   "a channel in 1..18 (or left out: the autopilot's map)", v)  # fmt: skip


@dataclass(frozen=True)
class ControlSpec:
    """Control period [s], derivative estimator, gains and whether they are tuned (outside the proof)."""

    period_s: float = 0.02
    # auto: the autopilot's velocities while they agree with its positions' rate, else the positions' (filtered);
    # autopilot | backward | filtered | alpha-beta: always that one
    estimator: str = "auto"
    gains: Gains = field(default_factory=lambda: Gains(a=2.0, b=1.0, c=0.5, d=0.25, p=1.0, a1=2.0, a2=1.0))
    gains_tuned: bool = True
    delta: float = 1e-3
    eps: float = 0.0
    # keep: the autopilot's streams on this link left as they are; off: those no flight uses turned off at the set-up;
    # auto: off where the autopilot streams them unasked (PX4), kept elsewhere
    unused_streams: str = "auto"
    # below this height [m] the height is the downward rangefinder's, where the autopilot streams one
    # (offboard/rangeheight.py); 0: the estimate's always
    range_height_m: float = 5.0
    # the autopilot's lateral velocity less its slow disagreement with its positions' rate, found with this time
    # constant [s] (velbias.py); 0: the velocity as it is
    velocity_bias_s: float = 0.5
    # the gain schedule (offboard/schedule.py): on, off, or auto (on unless the gains or L0 are not the defaults)
    gain_schedule: str = "auto"
    gain_schedule_file: str = ""  # its sets (tune --schedule); "": the shipped one (control/schedule.py)
    own_gains: bool = False  # the configuration's gains or L0 are not the defaults (the loader's)

    @property
    def scheduled(self) -> bool:
        """The gain schedule flies: on, or auto with the service's own gains."""
        return self.gain_schedule == "on" or (self.gain_schedule == "auto" and not self.own_gains)

    def __post_init__(self) -> None:
        _check(self.gain_schedule in ("auto", "on", "off"), "control.gain_schedule", "auto, on or off",
               self.gain_schedule)  # fmt: skip
        _check(0.004 <= self.period_s <= 0.5, "control.period_s", "in [0.004, 0.5]", self.period_s)
        _check(self.velocity_bias_s == 0.0 or 0.2 <= self.velocity_bias_s <= 60.0, "control.velocity_bias_s",
               "0 or in [0.2, 60]", self.velocity_bias_s)  # fmt: skip
        _check(self.range_height_m == 0.0 or 0.1 <= self.range_height_m <= 100.0, "control.range_height_m",
               "0 or in [0.1, 100]", self.range_height_m)  # fmt: skip
        _check(self.unused_streams in ("auto", "off", "keep"), "control.unused_streams", "auto, off or keep",
               self.unused_streams)  # fmt: skip
        _check(self.estimator in ("auto", "autopilot", "backward", "filtered", "alpha-beta"), "control.estimator",
               "one of auto, autopilot, backward, filtered, alpha-beta", self.estimator)  # fmt: skip
        if not self.gains_tuned and self.gains.violations(self.delta):
            raise SpecError(
                f"gains violate {', '.join(self.gains.violations(self.delta))} for delta={self.delta}: "
                "fix them or set gains.tuned = true"
            )


@dataclass(frozen=True)
class ReadinessSpec:
    """When the vehicle is fit to fly on: the autopilot's own verdict (pre-arm health in SYS_STATUS, estimator
    flags as PX4's ESTIMATOR_STATUS / ArduPilot's EKF_STATUS_REPORT set them) held for ``settle_s`` with no
    estimator reset, within ``timeout_s`` [vehicle s] from connection; arming refused is retried every
    ``arm_retry_s`` within the same bound, each refusal logged with the autopilot's STATUSTEXT — or, on PX4, its
    events (MAVLink EVENT), read with PX4's event metadata ``px4_events`` (the build's
    ``events/all_events.json.xz``; link/px4_events.py)."""

    timeout_s: float = 180.0
    settle_s: float = 3.0
    arm_retry_s: float = 2.0
    require_prearm: bool = True  # false: ignore SYS_STATUS's pre-arm bit (an autopilot that never sets it)
    require_estimator: bool = True  # false: ignore the estimator flags (only LOCAL_POSITION_NED is needed)
    # PX4's all_events.json(.xz): its events' texts ("": the subset bundled, the events the built-in SITL sends;
    # others are shown by their id)
    px4_events: str = ""

    def __post_init__(self) -> None:
        _check(1.0 <= self.timeout_s <= 3600.0, "readiness.timeout_s", "in [1, 3600]", self.timeout_s)
        _check(0.0 <= self.settle_s <= 60.0, "readiness.settle_s", "in [0, 60]", self.settle_s)
        _check(0.2 <= self.arm_retry_s <= 30.0, "readiness.arm_retry_s", "in [0.2, 30]", self.arm_retry_s)


@dataclass(frozen=True)
class TakeoffSpec:
    """Lift-off before the take-off ramp. After arming the collective ramps from ``spool_u1_start`` at
    ``spool_u1_rate`` [thrust/weight per s] up to ``spool_u1_max`` (climb-rate autopilots: ``liftoff_climb_m_s``)
    until the vehicle is ``liftoff_height_m`` above the ground; the ramp then starts from where it is, so the
    seconds a real vehicle spends spooling up on the ground do not let the reference run away. A vehicle that
    leaps (climbs ``replan_dv_m_s`` faster than the ramp) gets the rest of the take-off re-planned from its
    height and climb rate (deceleration up to ``replan_decel_m_s2``; one that no such re-plan could stop at the
    take-off height is braked first, up to ``brake_decel_m_s2``); in climb-rate semantics the climb asked
    for on the ground and not climbed is taken back within ``unwind_s`` after lift-off (``takeoff.py``)."""

    liftoff_height_m: float = 0.04
    spool_u1_start: float = 0.8
    spool_u1_rate: float = 0.15
    spool_u1_max: float = 1.4
    liftoff_climb_m_s: float = 0.1  # ArduCopter integrates it into its own target while the vehicle sits
    liftoff_timeout_s: float = 15.0
    relifts: int = 1  # ground contact in flight: lift off again this many times, then land and fail
    replan_dv_m_s: float = 0.25  # climbing this much faster than the take-off reference: re-plan it (takeoff.py)
    replan_decel_m_s2: float = 3.0  # the re-planned take-off's deceleration bound
    brake_decel_m_s2: float = 8.0  # a leap no re-plan could stop at the take-off height: braked up to this first
    unwind_s: float = 1.0  # climb-rate meaning: the climb asked for on the ground is taken back within this

    @property
    def ramp_to_hover_s(self) -> float:
        """How far along its ramp the spool-up reaches the hover's collective [s]."""
        return max(0.0, (min(1.0, self.spool_u1_max) - self.spool_u1_start) / self.spool_u1_rate)

    def __post_init__(self) -> None:
        _check(0.005 <= self.liftoff_height_m <= 1.0, "takeoff.liftoff_height_m", "in [0.005, 1]",
               self.liftoff_height_m)  # fmt: skip
        _check(0.0 <= self.spool_u1_start <= self.spool_u1_max <= 2.5,
               "takeoff.spool_u1_start and takeoff.spool_u1_max", "0 <= start <= max <= 2.5",
               (self.spool_u1_start, self.spool_u1_max))  # fmt: skip
        _check(0.01 <= self.spool_u1_rate <= 5.0, "takeoff.spool_u1_rate", "in [0.01, 5]", self.spool_u1_rate)
        _check(0.05 <= self.liftoff_climb_m_s <= 2.0, "takeoff.liftoff_climb_m_s", "in [0.05, 2]",
               self.liftoff_climb_m_s)  # fmt: skip
        _check(1.0 <= self.liftoff_timeout_s <= 120.0, "takeoff.liftoff_timeout_s", "in [1, 120]",
               self.liftoff_timeout_s)  # fmt: skip
        _check(0 <= self.relifts <= 5, "takeoff.relifts", "in 0..5", self.relifts)
        _check(0.05 <= self.replan_dv_m_s <= 10.0, "takeoff.replan_dv_m_s", "in [0.05, 10]", self.replan_dv_m_s)
        _check(0.5 <= self.replan_decel_m_s2 <= 20.0, "takeoff.replan_decel_m_s2", "in [0.5, 20]",
               self.replan_decel_m_s2)  # fmt: skip
        _check(0.5 <= self.brake_decel_m_s2 <= 9.0, "takeoff.brake_decel_m_s2", "in [0.5, 9]",
               self.brake_decel_m_s2)  # fmt: skip
        _check(0.05 <= self.unwind_s <= 10.0, "takeoff.unwind_s", "in [0.05, 10]", self.unwind_s)


@dataclass(frozen=True)
class TrimSpec:
    """Slow integral (trim) action, beyond the chapter's law: a roll trim on the lateral axis and the hover
    thrust (or, in climb-rate semantics, a climb-rate trim) on the altitude. ``*_time_s``: the time constant [s]
    with which a constant bias (a roll trim or estimate bias, a wrong hover thrust) is taken out. Integrates
    only while airborne, in hover, trajectory or a new target (the hover thrust from the take-off on; none when
    landing), and within ``window_m`` of the reference (the roll trim beyond it too, at the
    window's rate, while the vehicle has stopped short of the reference); ``enabled = false`` is the chapter's
    pure law."""

    enabled: bool = True
    lateral_time_s: float = 4.0
    altitude_time_s: float = 3.0
    max_roll_deg: float = 5.0
    window_m: float = 0.1

    def __post_init__(self) -> None:
        for key in ("lateral_time_s", "altitude_time_s"):
            _check(0.2 <= getattr(self, key) <= 600.0, f"trim.{key}", "in [0.2, 600]", getattr(self, key))
        _check(0.0 < self.max_roll_deg <= 15.0, "trim.max_roll_deg", "in (0, 15]", self.max_roll_deg)
        _check(0.01 <= self.window_m <= 10.0, "trim.window_m", "in [0.01, 10]", self.window_m)


@dataclass(frozen=True)
class FlightSpec:
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    mission: MissionSpec = field(default_factory=MissionSpec)
    control: ControlSpec = field(default_factory=ControlSpec)
    pilot: PilotSpec = field(default_factory=PilotSpec)
    failsafe: FailsafeSpec = field(default_factory=FailsafeSpec)
    readiness: ReadinessSpec = field(default_factory=ReadinessSpec)
    takeoff: TakeoffSpec = field(default_factory=TakeoffSpec)
    trim: TrimSpec = field(default_factory=TrimSpec)
    time_scale: float = 1.0  # vehicle seconds per wall second (the SITL's speed-up); timeouts scale with it
    vehicle_clock: bool = False  # lockstep: timeouts in vehicle time, the wall clock only bounds (clock.py)

    def __post_init__(self) -> None:
        _check(math.isfinite(self.time_scale) and 0.1 <= self.time_scale <= 1000.0, "time_scale", "in [0.1, 1000]",
               self.time_scale)  # fmt: skip
