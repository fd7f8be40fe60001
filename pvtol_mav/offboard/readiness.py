"""Is the vehicle fit to fly on? The autopilot's own verdict, as each autopilot really reports it.

- Pre-arm health: SYS_STATUS ``onboard_control_sensors_health`` bit MAV_SYS_STATUS_PREARM_CHECK (0x10000000).
  PX4 sets it when arming is allowed in the current navigation state (``SYS_STATUS.hpp``: ``can_arm_mode_flags``);
  ArduPilot sets it when its pre-arm checks pass (``GCS_MAVLINK::send_sys_status``, "present/enabled" too).
- The estimator: PX4's ESTIMATOR_STATUS ``flags`` and ArduPilot's EKF_STATUS_REPORT ``flags`` share their low
  bits (attitude 0x1, horizontal and vertical velocity 0x2 and 0x4, relative horizontal position 0x8, absolute
  horizontal 0x10, absolute vertical 0x20, AGL 0x40, constant-position mode 0x80). Required here: 0x2F (attitude,
  velocities, relative horizontal and absolute vertical position), with the constant-position mode clear and, on
  ArduPilot, not "uninitialised" (0x400). Not required: AGL (0x40) — ArduPilot sets it only with a rangefinder —
  and the absolute horizontal position, which a motion-capture or vision set-up does not have.

PX4 streams LOCAL_POSITION_NED while it dead-reckons without GPS (flags 0xe4: no attitude bit, constant-position
mode) and its pre-arm bit flickers for a while after GPS fusion starts; so the verdict must hold for ``settle_s``
of vehicle time, and an estimator reset (``resets.py``) starts that wait again.
"""

from __future__ import annotations

from dataclasses import dataclass

PREARM_CHECK = 0x10000000
REQUIRED_FLAGS = 0x1 | 0x2 | 0x4 | 0x8 | 0x20
CONST_POS_MODE = 0x80
ARDUPILOT_UNINITIALIZED = 0x400


@dataclass(frozen=True)
class Verdict:
    ready: bool
    reason: str  # why not ready ("" when ready)


class Readiness:
    """Fed by the vehicle view with the messages that carry the autopilot's verdict; pure (vehicle time)."""

    def __init__(self, estimator_message: str, settle_s: float, require_prearm: bool = True,
                 require_estimator: bool = True) -> None:  # fmt: skip
        """``estimator_message``: the dialect's (ESTIMATOR_STATUS on PX4, EKF_STATUS_REPORT on ArduPilot)."""
        self.estimator_message = estimator_message
        self.settle_s = settle_s
        self.require_prearm = require_prearm
        self.require_estimator = require_estimator
        self.prearm: bool | None = None  # None: no SYS_STATUS seen yet
        self.estimator_flags: int | None = None
        self.has_position = False
        self._good_since: float | None = None
        self.ready_at_s: float | None = None

    def sys_status(self, present: int, enabled: int, health: int) -> None:
        """ArduPilot marks the bit present always and enabled only when arming checks are on (ARMING_CHECK != 0:
        with none, nothing to wait for); PX4 sets only the health bit."""
        if present & PREARM_CHECK and not enabled & PREARM_CHECK:
            self.prearm = True
        else:
            self.prearm = bool(health & PREARM_CHECK)

    def estimator(self, flags: int) -> None:
        self.estimator_flags = int(flags)

    def position(self) -> None:
        self.has_position = True

    def restart(self) -> None:
        """An estimator reset: the verdict must hold ``settle_s`` again."""
        self._good_since = None
        self.ready_at_s = None

    def instant(self) -> Verdict:
        """The autopilot's verdict now, without the settling time."""
        if not self.has_position:
            return Verdict(False, "no LOCAL_POSITION_NED yet")
        if self.require_estimator:
            f = self.estimator_flags
            name = self.estimator_message
            if f is None:
                return Verdict(False, f"no {name} yet")
            if f & REQUIRED_FLAGS != REQUIRED_FLAGS:
                return Verdict(False, f"{name} flags {f:#x}: missing {REQUIRED_FLAGS & ~f:#x} of {REQUIRED_FLAGS:#x}")
            if f & CONST_POS_MODE:
                return Verdict(False, f"{name} flags {f:#x}: constant-position mode (no position aiding)")
            if name == "EKF_STATUS_REPORT" and f & ARDUPILOT_UNINITIALIZED:
                return Verdict(False, f"{name} flags {f:#x}: EKF uninitialised")
        if self.require_prearm:
            if self.prearm is None:
                return Verdict(False, "no SYS_STATUS yet")
            if not self.prearm:
                return Verdict(False, "SYS_STATUS: pre-arm checks failing")
        return Verdict(True, "")

    def update(self, t_s: float) -> Verdict:
        """The verdict at vehicle time ``t_s`` [s], held for ``settle_s``."""
        v = self.instant()
        if not v.ready:
            self._good_since = None
            self.ready_at_s = None
            return v
        if self._good_since is None:
            self._good_since = t_s
        if t_s - self._good_since < self.settle_s:
            return Verdict(False, f"settling ({t_s - self._good_since:.1f} of {self.settle_s:g} s)")
        if self.ready_at_s is None:
            self.ready_at_s = t_s
        return v
