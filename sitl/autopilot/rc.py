"""RC input as each emulated autopilot reads it: its RC parameters (the real SITLs' stock values) and its own
normalisation, written from the autopilots' code, apart from the service's (``pvtol_mav.link.dialects.sticks``) so
that the closed-loop tests check one against the other.

- ArduCopter 4.7: ``RC_Channel::norm_input_dz`` (``libraries/RC_Channel/RC_Channel.cpp``) of the RCMAP_* channels;
  the lean angle of ``rc_input_to_roll_pitch_rad`` is ``angle_max * norm``, pitch + nose up, so a low channel-2
  pulse is forward; MANUAL_CONTROL becomes RC overrides (``GCS_MAVLINK::manual_override``, x reversed for pitch).
  Stock: copter.parm's RC1-4 1000/1500/2000, RC5-16 RC_Channel's 1100/1500/1900, dead zones 20 (roll, pitch, yaw)
  and 30 (throttle) from ``Copter::default_dead_zones``, RCMAP 1, 2, 3, 4.
- PX4 v1.15: ``rc_update``'s ``interpolateNXY(value, {min, trim - dz, trim + dz, max}, {-1, 0, 0, 1})``, negated
  for RCn_REV < 0, of the RC_MAP_* channels (``manual_control_setpoint.pitch``: forward +, nose down); RC is used
  only with a calibration (RC_CHAN_CNT > 0) and COM_RC_IN_MODE 0, 2 or 3; a joystick's MANUAL_CONTROL with 1, 2
  or 3. Stock SITL: RC_MAP_* 0 (unassigned), RC_CHAN_CNT 0, COM_RC_IN_MODE 1 (rcS: joystick only), RCn
  1000/1500/2000, REV 1, DZ 10 (RC1-8) or 0.
"""

from __future__ import annotations

import math

from sitl.params import ParamSpec

ARDUPILOT_RC_CHANNELS = 16
PX4_RC_CHANNELS = 18
ROLL, PITCH, THROTTLE, YAW = "ROLL", "PITCH", "THROTTLE", "YAW"


def ardupilot_rc_params() -> list[ParamSpec]:
    specs = [ParamSpec(f"RCMAP_{f}", n, is_int=True, lo=1, hi=ARDUPILOT_RC_CHANNELS, doc=f"{f.lower()} channel")
             for n, f in enumerate((ROLL, PITCH, THROTTLE, YAW), start=1)]  # fmt: skip
    dead_zone = {1: 20, 2: 20, 3: 30, 4: 20}
    for n in range(1, ARDUPILOT_RC_CHANNELS + 1):
        lo, hi = (1000.0, 2000.0) if n <= 4 else (1100.0, 1900.0)
        specs += [
            ParamSpec(f"RC{n}_MIN", lo, is_int=True, lo=800, hi=2200, doc="[us]"),
            ParamSpec(f"RC{n}_TRIM", 1500, is_int=True, lo=800, hi=2200, doc="[us]"),
            ParamSpec(f"RC{n}_MAX", hi, is_int=True, lo=800, hi=2200, doc="[us]"),
            ParamSpec(f"RC{n}_REVERSED", 0, is_int=True, lo=0, hi=1),
            ParamSpec(f"RC{n}_DZ", dead_zone.get(n, 0), is_int=True, lo=0, hi=200, doc="[us]"),
        ]
    return specs


def px4_rc_params() -> list[ParamSpec]:
    specs = [ParamSpec(f"RC_MAP_{f}", 0, is_int=True, lo=0, hi=PX4_RC_CHANNELS, doc="0: unassigned")
             for f in (ROLL, PITCH, THROTTLE, YAW)]  # fmt: skip
    specs += [
        ParamSpec("RC_CHAN_CNT", 0, is_int=True, lo=0, hi=PX4_RC_CHANNELS, doc="0: RC not calibrated"),
        ParamSpec("COM_RC_IN_MODE", 1, is_int=True, lo=0, hi=4, doc="0 RC, 1 joystick, 2/3 either, 4 none"),
        ParamSpec("MPC_MAN_TILT_MAX", 35.0, lo=1.0, hi=90.0, doc="stabilised modes' max tilt [deg]"),
    ]
    for n in range(1, PX4_RC_CHANNELS + 1):
        specs += [
            ParamSpec(f"RC{n}_MIN", 1000.0, lo=800.0, hi=1500.0, doc="[us]"),
            ParamSpec(f"RC{n}_TRIM", 1500.0, lo=800.0, hi=2200.0, doc="[us]"),
            ParamSpec(f"RC{n}_MAX", 2000.0, lo=1500.0, hi=2200.0, doc="[us]"),
            ParamSpec(f"RC{n}_REV", 1.0, lo=-1.0, hi=1.0, doc="< 0: reversed"),
            ParamSpec(f"RC{n}_DZ", 10.0 if n <= 8 else 0.0, lo=0.0, hi=100.0, doc="[us]"),
        ]
    return specs


def norm_input_dz(radio_in: int, radio_min: int, radio_max: int, radio_trim: int, reversed_: bool,
                  dead_zone: int) -> float:  # fmt: skip
    """ArduPilot ``RC_Channel::norm_input_dz``."""
    dz_min, dz_max = radio_trim - dead_zone, radio_trim + dead_zone
    reverse_mul = -1 if reversed_ else 1
    if radio_in < dz_min and dz_min > radio_min:
        ret = reverse_mul * float(radio_in - dz_min) / float(dz_min - radio_min)
    elif radio_in > dz_max and radio_max > dz_max:
        ret = reverse_mul * float(radio_in - dz_max) / float(radio_max - dz_max)
    else:
        ret = 0.0
    return max(-1.0, min(1.0, ret))


def manual_override(value_in: int, offset: int, scaler: float, radio_min: int, radio_max: int,
                    reversed_: bool = False) -> int:  # fmt: skip
    """ArduPilot ``GCS_MAVLINK::manual_override``: a MANUAL_CONTROL axis as the channel's override pulse [us]."""
    if reversed_:
        value_in = -value_in
    return int(radio_min + (radio_max - radio_min) * (value_in + offset) / scaler)


def px4_channel(value: float, lo: float, trim: float, hi: float, rev: float, dz: float) -> float:
    """PX4 ``rc_update``: the calibrated channel [-1, 1] (``get_rc_value``'s limit included)."""
    xs, ys = (lo, trim - dz, trim + dz, hi), (-1.0, 0.0, 0.0, 1.0)
    i = 0
    while value > xs[i + 1] and i < 2:
        i += 1
    if value <= xs[i]:
        out = ys[i]
    elif value > xs[i + 1]:
        out = ys[i + 1]
    else:
        a = (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i])
        out = a * value + (ys[i] - a * xs[i])
    if rev < 0:
        out = -out
    return max(-1.0, min(1.0, out)) if math.isfinite(out) else 0.0
