"""ArduCopter's numbers: its parameters as the SITL exposes them, and its inner loop on its SITL quad (the plant's
``sitl.plants.quad.ARDUPILOT_QUAD``)."""

from __future__ import annotations

import math

from sitl.autopilot.rc import ardupilot_rc_params
from sitl.inner_loop import InnerLoopParams
from sitl.params import ParamSpec, ParamTable
from sitl.plants.quad import ARDUPILOT_QUAD

# ArduCopter's inner loop on its SITL quad, in the built-in loop's units (angular acceleration per rate error):
# AC_AttitudeControl_Multi's defaults ATC_RAT_RLL_P 0.135, _I 0.135, _D 0.0036 act on a roll output that
# AP_MotorsMatrix mixes in thrust units. The SITL's ``--model quad`` is a plus frame (SIM_Frame.cpp: "quad" ->
# quad_plus_motors; copter.parm FRAME_TYPE 0, its log says "Frame: QUAD/PLUS"): roll is the two side motors at
# +-0.5 each (normalise_rpy_factors), each diagonal_size = 0.35 m from the centre (SIM_Motor.cpp setup_params:
# position = diagonal_size (cos, sin) of the motor's angle; SIM_Frame's inertia estimate uses half of it), i.e.
# 2 * 0.5 * T_max * 0.35 m = 6.6 N m with the SIM_Frame quad's T_max (sitl.plants.quad.ARDUPILOT_QUAD), 287 rad/s^2
# on its Ixx. ATC_ANG_RLL_P 4.5. The rate PID as AC_PID::update_all runs it: the rate target through a first-order
# low-pass ATC_RAT_RLL_FLTT 20 Hz, the D term on the error's derivative through ATC_RAT_RLL_FLTD 20 Hz
# (ATC_RAT_RLL_FLTE 0: no error filter), the gyro through INS_GYRO_FILTER 20 Hz, a two-pole LowPassFilter2p
# (AP_InertialSensor_Backend). (AC_ATC_MULTI_RATE_RPY_FILT_HZ in AC_AttitudeControl_Multi.h, DEFAULT_GYRO_FILTER in
# AP_InertialSensor.cpp.) With these on the lag-free motors of sitl.plants.quad the 10 deg roll step rises in
# 0.29 s with < 1 % overshoot, as on ArduCopter's SITL (docs/fidelity.md).
# the SIM_Frame quad's numbers from the plant: its diagonal_size is the X-frame arm times sqrt(2)
_Q = ARDUPILOT_QUAD
_ARDUPILOT_TORQUE_PER_UNIT = 2 * 0.5 * _Q.thrust_max_n * (_Q.arm_m * math.sqrt(2.0)) / _Q.inertia_kg_m2[0]
ARDUPILOT_INNER_LOOP = InnerLoopParams.from_autopilot(
    4.5, (0.135, 0.135, 0.0036), _ARDUPILOT_TORQUE_PER_UNIT, 20.0, 20.0,
    gyro_filter_poles=2, target_cutoff_hz=20.0, d_on_error=True,
)  # fmt: skip


def ardupilot_params(hover: float) -> ParamTable:
    return ParamTable(
        [
            ParamSpec("MOT_THST_HOVER", round(hover, 3), lo=0.125, hi=0.6875, doc="hover thrust"),
            ParamSpec("GUID_TIMEOUT", 3.0, lo=0.1, hi=5.0, doc="attitude target timeout [s]"),
            ParamSpec("GUID_OPTIONS", 0, is_int=True, lo=0, hi=1023, doc="bit 3 (8): thrust, not climb rate"),
            ParamSpec("WPNAV_SPEED_UP", 250.0, lo=10.0, hi=1000.0, doc="[cm/s]"),
            ParamSpec("WPNAV_SPEED_DN", 150.0, lo=10.0, hi=500.0, doc="[cm/s]"),
            ParamSpec("WPNAV_ACCEL_Z", 100.0, lo=50.0, hi=500.0, doc="vertical acceleration [cm/s/s]"),
            ParamSpec("LAND_SPEED", 50.0, lo=30.0, hi=200.0, doc="[cm/s]"),
            ParamSpec("LAND_SPEED_HIGH", 0.0, lo=0.0, hi=2500.0, doc="[cm/s], 0: WPNAV_SPEED_DN"),
            ParamSpec("LAND_ALT_LOW", 1000.0, lo=100.0, hi=10000.0, doc="final descent from [cm]"),
            ParamSpec("DISARM_DELAY", 10, is_int=True, lo=0, hi=127, doc="[s]"),
            ParamSpec("ANGLE_MAX", 3000, is_int=True, lo=1000, hi=8000, doc="[cdeg]"),
            ParamSpec("MOT_SPOOL_TIME", 0.5, lo=0.05, hi=2.0, doc="spool-up to full throttle range [s]"),
            # the roll loop as ArduCopter's defaults have it (AC_AttitudeControl_Multi); the inner loop here is
            # a P -> PID of its own: these are reported, as a real ArduCopter reports them
            ParamSpec("ATC_INPUT_TC", 0.15, lo=0.0, hi=1.0, doc="attitude input shaping time constant [s]"),
            ParamSpec("ATC_ACCEL_R_MAX", 110000.0, lo=0.0, hi=180000.0, doc="[cdeg/s/s]"),
            ParamSpec("ATC_ACCEL_P_MAX", 110000.0, lo=0.0, hi=180000.0, doc="[cdeg/s/s]"),
            ParamSpec("ATC_ACCEL_Y_MAX", 27000.0, lo=0.0, hi=72000.0, doc="[cdeg/s/s]"),
            ParamSpec("ATC_ANG_RLL_P", 4.5, lo=3.0, hi=12.0),
            ParamSpec("ATC_RAT_RLL_P", 0.135, lo=0.01, hi=0.5),
            ParamSpec("ATC_RAT_RLL_I", 0.135, lo=0.01, hi=2.0),
            ParamSpec("ATC_RAT_RLL_D", 0.0036, lo=0.0, hi=0.05),
            ParamSpec("ATC_RATE_FF_ENAB", 1, is_int=True, lo=0, hi=1),
            ParamSpec("SYSID_THISMAV", 1, is_int=True, lo=1, hi=255),
            *ardupilot_rc_params(),  # the RC map and calibration as its SITL has them (sitl.autopilot.rc)
        ],
        bytewise_ints=False,
    )
