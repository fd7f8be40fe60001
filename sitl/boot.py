"""The autopilot's boot as the real SITLs go through it: the estimator's flags, what the autopilot says, why it
refuses to arm, from when it has a position, and (PX4) the dead-reckoned estimate before GPS fusion.

Each flavour's stages are the real SITL's timeline at speed-up 1 from a cold boot with default parameters,
measured with ``python -m benchmarks.fidelity`` (``docs/fidelity.md``). ``boot_s`` scales the timeline so that its
last stage (the estimator converged, GPS in use) starts at ``boot_s``; ``boot_s = 0`` fast-forwards the boot: the
vehicle is ready at t = 0, as CI wants.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass

from sitl.geometry import Vec3


@dataclass(frozen=True)
class Stage:
    """A stage of the boot from ``t_s`` [s, at speed-up 1] on."""

    t_s: float
    flags: int  # EKF_STATUS_REPORT / ESTIMATOR_STATUS flags
    arm_refusal: str | None  # the pre-arm failure (None: arming allowed)
    texts: tuple[str, ...] = ()  # STATUSTEXT at the start of the stage
    position: bool = False  # the estimate has a position in the local frame (GUIDED, LOITER... allowed)
    gps: bool = False  # GPS fused: the estimate no longer dead-reckons
    checks: str | None = None  # PX4: the arming checks' results (a report of sitl.px4_events.REPORTS)


# ArduCopter 4.7-dev SITL, quad, copter.parm defaults (benchmarks.fidelity, docs/fidelity.md). EKF_STATUS_REPORT:
# 0x400 (uninitialised) until the EKF starts, 0 while it initialises, 0xa7 once tilt and yaw are aligned, 0x33f
# once it uses GPS (never POS_VERT_AGL 0x40 without a rangefinder). No LOCAL_POSITION_NED until "is using GPS";
# GUIDED_NOGPS arms once the IMU consistency checks pass (after "origin set").
ARDUPILOT_STAGES = (
    Stage(0.0, 0x400, "Arm: System not initialised"),
    Stage(2.5, 0x400, "Arm: AHRS: EKF3 not started"),
    Stage(4.45, 0x0, "Arm: AHRS: EKF3 still initialising",
          ("EKF3 IMU0 initialised", "EKF3 IMU1 initialised", "AHRS: EKF3 active")),
    Stage(5.5, 0x0, "Arm: EKF attitude is bad"),
    Stage(5.9, 0xA7, "Arm: Accels inconsistent",
          ("EKF3 IMU0 tilt alignment complete", "EKF3 IMU0 MAG0 initial yaw alignment complete")),
    Stage(9.8, 0xA7, "Arm: Accels inconsistent", ("GPS 1: detected u-blox",)),
    Stage(12.5, 0xA7, "Arm: Gyros inconsistent"),
    Stage(20.0, 0xA7, "Arm: Gyros inconsistent", ("EKF3 IMU0 origin set", "EKF3 IMU1 origin set")),
    Stage(22.6, 0xA7, None),
    Stage(41.0, 0x33F, None, ("EKF3 IMU0 is using GPS", "EKF3 IMU1 is using GPS"), position=True, gps=True),
)  # fmt: skip

# PX4 v1.15.4 SITL with SIH (benchmarks.fidelity, docs/fidelity.md, four cold boots): its first messages at
# 1.1-1.2 s, LOCAL_POSITION_NED from then on while EKF2 dead-reckons (ESTIMATOR_STATUS 0xe4: no attitude bit,
# constant-position mode), the estimate drifting; GPS fused at 29.9, 33.2, 33.5 and ~36 s (the local position
# jumping 35-42 m back to the GPS fix); arming refused (TEMPORARILY_REJECTED) until 30.2, 33.4, 35.2 and 36.2 s.
# The stages take the medians. Its arming-check reports (EVENTs, sitl.px4_events) in two more boots: at 2.0 s
# "Vertical velocity unstable" (in one; gone at 4.0 s), "No valid attitude estimate" and no position until GPS
# fusion, then "Horizontal velocity unstable" until arming is allowed. The refusals' texts are what an older PX4
# said in STATUSTEXT (the flavour's --px4-statustext).
PX4_STAGES = (
    Stage(0.0, 0xE4, "Preflight Fail: ekf2 missing data"),
    Stage(1.2, 0xE4, "Preflight Fail: ekf2 missing data", position=True),
    Stage(2.0, 0xE4, "Preflight Fail: ekf2 missing data", position=True, checks="vertical velocity unstable"),
    Stage(3.5, 0xE4, "Preflight Fail: vertical velocity unstable", ("GPS: 3D fix",), position=True,
          checks="vertical velocity unstable"),
    Stage(4.0, 0xE4, "Preflight Fail: vertical velocity unstable", position=True, checks="no attitude"),
    Stage(33.3, 0x37F, "Preflight Fail: horizontal velocity unstable", position=True, gps=True,
          checks="horizontal velocity unstable"),
    Stage(34.3, 0x37F, None, position=True, gps=True, checks="ready"),
)  # fmt: skip
STAGES = {"ardupilot": ARDUPILOT_STAGES, "px4": PX4_STAGES}
# ArduCopter's EKF3 uses GPS only once it has learned the gyro biases (NavEKF3_core::readyToUseGPS needs
# delAngBiasLearned, checkGyroCalStatus), and before GPS (AID_NONE) it learns them from a synthetic position fused
# with 0.5 m noise while disarmed but EK3_NOAID_M_NSE (10 m) while armed (NavEKF3_core::FuseVelPosNED): a vehicle
# armed before "using GPS" starts it only this long after disarming [s, at speed-up 1]. Measured on ArduCopter's
# SITL (docs/fidelity.md): disarmed at 47.1 s after a GUIDED_NOGPS flight, "using GPS" at 68.4 s; on the ground
# 21.0 s after "origin set".
ARDUPILOT_GPS_AFTER_DISARM_S = 21.3
# and at that disarming its EKF_STATUS_REPORT said 0x400 (uninitialised) for 0.2 s (47.1-47.3 s), then 0xa7 again
ARDUPILOT_DISARM_UNINIT_S = 0.2
# PX4's dead-reckoned estimate before GPS fusion [m/s, NED]: the real SIH's jumped 35.5 m at fusion after 29.9 s
# and 42.3 m after 33.2 s (~1.2 m/s), mostly along y (notes/real-sitl.md: y = -15 m by 15 s)
PX4_DRIFT_NED_M_S: Vec3 = (0.3, -1.15, 0.0)


class BootTimeline:
    """Where the boot is at time ``t_s`` [sim s]; ``boot_s`` None: the real timeline, 0: ready at once."""

    def __init__(self, flavour: str, boot_s: float | None = None) -> None:
        if flavour not in STAGES:
            raise ValueError(f"flavour must be one of {', '.join(STAGES)}; got {flavour!r}")
        stages = STAGES[flavour]
        real_s = stages[-1].t_s
        if boot_s is None:
            boot_s = real_s
        if not (math.isfinite(boot_s) and boot_s >= 0):
            raise ValueError(f"boot_s must be >= 0 (0: fast-forward), got {boot_s!r}")
        self.flavour = flavour
        self.boot_s = boot_s
        scale = boot_s / real_s
        self.stages = stages
        self.times = [s.t_s * scale for s in stages]
        self.drift: Vec3 = PX4_DRIFT_NED_M_S if flavour == "px4" else (0.0, 0.0, 0.0)
        self._said = 0  # stages whose texts are said
        self.end_s = boot_s  # when the last stage starts: boot_s, later if armed before it (ArduPilot)
        self.rearm_delay_s = ARDUPILOT_GPS_AFTER_DISARM_S * scale if flavour == "ardupilot" else 0.0
        self._uninit = (-math.inf, -math.inf)  # ArduPilot: EKF flags 0x400 over this span after a disarming

    def stage(self, t_s: float) -> Stage:
        if t_s >= self.end_s:
            return self.stages[-1]
        stage = self.stages[bisect.bisect_right(self.times, t_s) - 1]
        if self._uninit[0] <= t_s < self._uninit[1]:
            return dataclasses.replace(stage, flags=0x400)
        return stage

    def done(self, t_s: float) -> bool:
        return t_s >= self.end_s

    def armed_changed(self, t_s: float, armed: bool) -> None:
        """ArduPilot: arming before the last stage (GPS in use) holds it off until ``rearm_delay_s`` after the
        disarming (ARDUPILOT_GPS_AFTER_DISARM_S), not before ``boot_s``, and the disarming reads uninitialised for a
        moment (ARDUPILOT_DISARM_UNINIT_S). PX4: no effect."""
        if self.rearm_delay_s <= 0.0 or self.done(t_s):
            return
        self.end_s = math.inf if armed else max(self.boot_s, t_s + self.rearm_delay_s)
        self.times[-1] = self.end_s
        if not armed:
            self._uninit = (t_s, t_s + ARDUPILOT_DISARM_UNINIT_S * self.rearm_delay_s / ARDUPILOT_GPS_AFTER_DISARM_S)

    def texts_due(self, t_s: float) -> list[str]:
        """The STATUSTEXTs of the stages reached by ``t_s`` not said yet."""
        out: list[str] = []
        while self._said < len(self.stages) and self.times[self._said] <= t_s:
            out.extend(self.stages[self._said].texts)
            self._said += 1
        return out

    def next_text_s(self) -> float:
        return self.times[self._said] if self._said < len(self.stages) else math.inf

    def position_offset(self, t_s: float) -> Vec3:
        """What the estimate adds to the true position [m, NED]: the dead-reckoning drift before GPS fusion."""
        if self.stage(t_s).gps or self.drift == (0.0, 0.0, 0.0):
            return (0.0, 0.0, 0.0)
        return (self.drift[0] * t_s, self.drift[1] * t_s, self.drift[2] * t_s)
