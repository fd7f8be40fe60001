"""A ground station beside the service on a real autopilot's SITL, as a pilot moves the pitch stick: the same stick
first while the service flies (``pilot.mode = "sticks"``), then in the autopilot's own altitude-holding stick mode
(ArduCopter ALT_HOLD, PX4 ALTCTL) after switching to it, then LAND. In the autopilot's terms: ArduCopter takes a
ground station's RC_CHANNELS_OVERRIDE (from SYSID_MYGCS 255, resent well within RC_OVERRIDE_TIME); PX4's SITL
(COM_RC_IN_MODE 1, joystick only) its MANUAL_CONTROL. What the vehicle did comes from its own telemetry on the ground
station's link, in its time (time_boot_ms)."""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

HOLD_MODES = {"ardupilot": ("ALT_HOLD", (1, 2, 0)), "px4": ("ALTCTL", (1, 2, 0))}  # DO_SET_MODE params
LAND = {"ardupilot": (1, 9, 0), "px4": (1, 4, 6)}


@dataclass
class Window:
    """A stick held from ``t0_s`` to ``t1_s`` [vehicle s]."""

    t0_s: float
    t1_s: float = math.nan


@dataclass
class Flown:
    """What the ground station saw: (t [s], pitch [rad]), (t, forward speed [m/s]) and the stick's windows."""

    pitch: list[tuple[float, float]] = field(default_factory=list)
    forward: list[tuple[float, float]] = field(default_factory=list)
    service: Window | None = None
    own: Window | None = None
    mode_seen: str = ""
    error: str = ""
    log: list[str] = field(default_factory=list)

    def mean_pitch_deg(self, w: Window, last_s: float = 0.5) -> float:
        """The vehicle's mean pitch [deg] over the window's last ``last_s``."""
        v = [p for t, p in self.pitch if w.t1_s - last_s <= t <= w.t1_s]
        return math.degrees(sum(v) / len(v)) if v else math.nan

    def speed_gain(self, w: Window) -> float:
        """The forward speed's change over the window [m/s]."""
        v = [s for t, s in self.forward if w.t0_s <= t <= w.t1_s]
        return v[-1] - v[0] if len(v) > 1 else math.nan


class GroundStation:
    """``stick``/``centre``: the pitch stick forward and centred (ArduCopter channel 2 [us]; PX4 MANUAL_CONTROL
    x); ``throttle_centre`` likewise for the own mode (channel 3 [us]; z). The stick goes forward once the vehicle
    has been ``settle_s`` 0.8 m above where it armed, for ``hold_s``: by the downward rangefinder where the autopilot
    streams one (PX4 SIH: its GPS-grade height estimate sank 5 m in a minute's hover while the service held 1 m on
    the range, and a stick that waited for the estimate never came), else by the height estimate."""

    def __init__(self, url: str, flavour: str, stick: int, centre: int, throttle_centre: int, hold_s: float = 1.5,
                 settle_s: float = 6.0, timeout_s: float = 360.0) -> None:  # fmt: skip
        self.url, self.flavour = url, flavour
        self.stick, self.centre, self.throttle_centre = stick, centre, throttle_centre
        self.hold_s, self.settle_s, self.timeout_s = hold_s, settle_s, timeout_s
        self.flown = Flown()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="ground-station", daemon=True)

    def __enter__(self) -> GroundStation:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=10)

    def wait(self, timeout_s: float) -> Flown:
        self.thread.join(timeout_s)
        return self.flown

    # ---- the link ------------------------------------------------------------------------------------------
    def _connect(self) -> Any:
        deadline = time.monotonic() + 120.0
        while not self.stop.is_set():
            try:  # ArduCopter's SITL opens its second port only once something is on its first (the service)
                m = mavutil.mavlink_connection(self.url, source_system=255, source_component=190, autoreconnect=True)
                return m
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        return None

    def _sticks(self, m: Any, pitch: int, own: bool) -> None:
        if self.flavour == "px4":  # x pitch, y roll, z throttle (500: hold), r yaw
            m.mav.manual_control_send(m.target_system or 1, pitch, 0, self.throttle_centre, 0, 0)
            return
        rc = [65535] * 18  # UINT16_MAX: left alone
        rc[1] = pitch
        if own:  # the throttle stick only from the switch on (centred: ALT_HOLD holds the altitude)
            rc[2] = self.throttle_centre
        m.mav.rc_channels_override_send(m.target_system or 1, 1, *rc)

    def _run(self) -> None:
        try:
            self._fly()
        except Exception as exc:  # the test reads it
            self.flown.error = f"{type(exc).__name__}: {exc}"

    def _fly(self) -> None:
        f = self.flown
        m = self._connect()
        if m is None:
            return
        hb = m.wait_heartbeat(timeout=60)
        if hb is None:
            raise RuntimeError("no HEARTBEAT on the ground station's link")
        # ATTITUDE, LOCAL_POSITION_NED, EXTENDED_SYS_STATE, DISTANCE_SENSOR (where there is one)
        for msg_id, hz in ((30, 50), (32, 20), (245, 5), (132, 10)):
            m.mav.command_long_send(m.target_system, m.target_component, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
        stage, t, z_armed, up_since, armed = "wait", 0.0, None, None, False
        rng: tuple[float, float] | None = None  # the last downward range: (its time [s], distance [m])
        rng_armed: float | None = None
        t_stage, next_hb, next_stick, custom = 0.0, 0.0, 0.0, -1
        deadline = time.monotonic() + self.timeout_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                m.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            forward = stage in ("service", "own")
            if now >= next_stick:
                next_stick = now + 0.05
                self._sticks(m, self.stick if forward else self.centre, stage in ("switch", "settle", "own", "land"))
            msg = m.recv_match(blocking=True, timeout=0.02)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.type != 6:
                armed, custom = bool(msg.base_mode & 128), msg.custom_mode
                if stage == "switch" and self._in_hold(custom):
                    f.mode_seen = HOLD_MODES[self.flavour][0]
                    stage, t_stage = "settle", t
                    f.log.append(f"t={t:.2f}s in {f.mode_seen}")
                if stage == "land" and not armed:
                    f.log.append(f"t={t:.2f}s disarmed")
                    return
            elif kind == "ATTITUDE":
                t = msg.time_boot_ms / 1000.0
                f.pitch.append((t, msg.pitch))
                self._yaw = msg.yaw
            elif kind == "DISTANCE_SENSOR" and msg.orientation == 25:  # MAV_SENSOR_ROTATION_PITCH_270: down
                rng = (msg.time_boot_ms / 1000.0, msg.current_distance / 100.0)
            elif kind == "LOCAL_POSITION_NED":
                t = msg.time_boot_ms / 1000.0
                yaw = getattr(self, "_yaw", 0.0)
                f.forward.append((t, math.cos(yaw) * msg.vx + math.sin(yaw) * msg.vy))
                ranged = rng is not None and abs(t - rng[0]) < 0.5
                if armed and z_armed is None:
                    z_armed = msg.z
                    rng_armed = rng[1] if rng is not None and ranged else None
                up = math.nan
                if z_armed is not None:
                    up = rng[1] - rng_armed if ranged and rng is not None and rng_armed is not None else z_armed - msg.z
                if stage == "wait" and up > 0.8:
                    up_since = t if up_since is None else up_since
                    if t - up_since >= self.settle_s:
                        stage, f.service = "service", Window(t)
                        f.log.append(f"t={t:.2f}s stick forward (the service flies)")
                elif stage == "service" and t - f.service.t0_s >= self.hold_s:  # type: ignore[union-attr]
                    f.service.t1_s, stage, t_stage = t, "centre", t  # type: ignore[union-attr]
                    f.log.append(f"t={t:.2f}s stick centred")
                elif stage == "centre" and t - t_stage >= 4.0:
                    stage, t_stage = "switch", t
                    m.mav.command_long_send(m.target_system, 1, 176, 0, *HOLD_MODES[self.flavour][1], 0, 0, 0, 0)
                    f.log.append(f"t={t:.2f}s switching to {HOLD_MODES[self.flavour][0]}")
                elif stage == "switch" and t - t_stage >= 2.0:  # asked again: a lost command
                    t_stage = t
                    m.mav.command_long_send(m.target_system, 1, 176, 0, *HOLD_MODES[self.flavour][1], 0, 0, 0, 0)
                elif stage == "settle" and t - t_stage >= 3.0:
                    stage, f.own = "own", Window(t)
                    f.log.append(f"t={t:.2f}s stick forward ({f.mode_seen})")
                elif stage == "own" and t - f.own.t0_s >= self.hold_s:  # type: ignore[union-attr]
                    f.own.t1_s, stage, t_stage = t, "after", t  # type: ignore[union-attr]
                    f.log.append(f"t={t:.2f}s stick centred")
                elif stage in ("after", "land") and t - t_stage >= 2.0:
                    stage, t_stage = "land", t
                    m.mav.command_long_send(m.target_system, 1, 176, 0, *LAND[self.flavour], 0, 0, 0, 0)
        m.close()

    def _in_hold(self, custom: int) -> bool:
        return custom == 2 if self.flavour == "ardupilot" else (custom >> 16) & 0xFF == 2
