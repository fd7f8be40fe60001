"""The emulated autopilots, in-process and stepped by hand: modes and their encoding, arming, offboard entry and
loss, SET_ATTITUDE_TARGET masks and refusals, the parameter protocol, message intervals, ArduPilot's thrust."""

from __future__ import annotations

import math

import pytest

from sitl.autopilot.px4 import MODES
from sitl.geometry import euler_from_quat, quat_from_euler
from tests.sitl.harness import Client, in_process, px4_events, run_for

GCS = Client()
Q_LEVEL = [1.0, 0.0, 0.0, 0.0]


def attitude_target(mask: int, thrust: float, q: list[float] | None = None, target: int = 1, **kw: float) -> object:
    q = q if q is not None else Q_LEVEL
    rates = (kw.get("roll_rate", 0.0), kw.get("pitch_rate", 0.0), kw.get("yaw_rate", 0.0))
    return GCS.msg("set_attitude_target", 0, target, 1, mask, q, *rates, thrust)


def command(cmd: int, *params: float) -> object:
    p = list(params) + [0.0] * (7 - len(params))
    return GCS.msg("command_long", 1, 1, cmd, 0, *p)


def acks(ep: object, cmd: int) -> list[object]:
    return [m for m in ep.of("COMMAND_ACK") if m.command == cmd]  # type: ignore[attr-defined]


def stream(sitl: object, seconds: float, thrust: float, rate_hz: float = 50.0, mask: int = 7, q=None) -> None:
    period = round(1.0 / rate_hz / sitl.dt_s)  # type: ignore[attr-defined]

    def each(s: object) -> None:
        if s.steps % period == 0:  # type: ignore[attr-defined]
            s.handle(attitude_target(mask, thrust, q), s.endpoints[0])  # type: ignore[attr-defined]

    run_for(sitl, seconds, each)  # type: ignore[arg-type]


# ---------------------------------------------------------------- PX4


def test_px4_heartbeat_encodes_mode_and_arming() -> None:
    sitl, ep = in_process(autopilot="px4")
    run_for(sitl, 1.1)
    hb = ep.of("HEARTBEAT")[-1]
    assert hb.autopilot == 12 and hb.type == 2
    assert hb.custom_mode == 3 << 16 and hb.base_mode & 1 and not hb.base_mode & 128
    ap = sitl.autopilot
    ap.force_mode("AUTO.LAND", sitl.t_s, "test")
    assert ap.custom_mode() == (4 << 16) | (6 << 24)
    assert {name: (m << 16) | (s << 24) for name, (m, s) in MODES.items()}["OFFBOARD"] == 6 << 16


def test_px4_offboard_needs_a_stream_and_ack_goes_to_the_sender() -> None:
    sitl, ep = in_process(autopilot="px4")
    sitl.handle(command(176, 1, 6, 0), ep)
    ack = acks(ep, 176)[-1]
    assert ack.result == 1 and (ack.target_system, ack.target_component) == (245, 190)  # TEMPORARILY_REJECTED
    assert sitl.autopilot.mode == "POSCTL"
    assert px4_events(ep)[-1][2] == "Switching to mode 'Offboard' is currently not possible"  # PX4 v1.15's event
    stream(sitl, 1.0, 0.3)
    sitl.handle(command(176, 1, 6, 0), ep)
    assert acks(ep, 176)[-1].result == 0 and sitl.autopilot.mode == "OFFBOARD"
    sitl.handle(command(400, 1), ep)
    assert acks(ep, 400)[-1].result == 0 and sitl.autopilot.armed


def test_px4_offboard_available_with_one_recent_setpoint_as_px4_decides() -> None:
    """PX4 v1.15's offboardCheck.cpp: the last setpoint younger than COM_OF_LOSS_T, no rate over a window; so
    MAVSDK's own pattern, one set_attitude then start(), is taken, and a setpoint older than 1 s is not."""
    sitl, ep = in_process(autopilot="px4")
    run_for(sitl, 0.5)
    sitl.handle(attitude_target(7, 0.0), ep)  # one setpoint
    run_for(sitl, 0.9)
    sitl.handle(command(176, 1, 6, 0), ep)
    assert acks(ep, 176)[-1].result == 0 and sitl.autopilot.mode == "OFFBOARD"
    sitl.autopilot.force_mode("POSCTL", sitl.t_s, "test")
    run_for(sitl, 0.2)  # the setpoint is 1.1 s old now
    sitl.handle(command(176, 1, 6, 0), ep)
    assert acks(ep, 176)[-1].result == 1 and sitl.autopilot.mode == "POSCTL"


def test_px4_offboard_loss_lands_then_disarms() -> None:
    sitl, ep = in_process(autopilot="px4", sensors=_no_noise())
    hover = sitl.plant.hover_collective()
    stream(sitl, 1.0, 0.0)
    sitl.handle(command(176, 1, 6, 0), ep)
    sitl.handle(command(400, 1), ep)
    stream(sitl, 1.0, hover * 1.1)
    stream(sitl, 1.0, hover)
    assert sitl.plant.state.pos_ned_m[2] < -0.5 and sitl.autopilot.mode == "OFFBOARD"
    t_stop = sitl.autopilot.offboard_sp_t  # the last setpoint
    run_for(sitl, 0.9)
    assert sitl.autopilot.mode == "OFFBOARD"  # COM_OF_LOSS_T = 1 s not yet elapsed
    t_stop = sitl.autopilot.offboard_sp_t
    run_for(sitl, 0.2)
    assert sitl.autopilot.mode == "AUTO.LAND"
    fs = [e for e in sitl.autopilot.events if e.kind == "failsafe"]
    assert fs and 1.0 <= fs[0].t_s - t_stop <= 1.0 + 2 * sitl.dt_s
    run_for(sitl, 20.0)
    assert sitl.landed() and not sitl.autopilot.armed
    assert ep.of("EXTENDED_SYS_STATE")[-1].landed_state == 1


def test_px4_attitude_target_masks() -> None:
    sitl, ep = in_process(autopilot="px4")
    ap = sitl.autopilot
    sitl.handle(attitude_target(7 | 64, 0.5), ep)  # THROTTLE_IGNORE without thrust_body: does not count
    assert ap.offboard_sp is None and ap.counters["attitude_target_rejected"] == 1
    sitl.handle(attitude_target(7, 0.42), ep)
    assert ap.offboard_sp is not None and ap.offboard_sp.collective == pytest.approx(0.42)  # raw, unscaled
    sitl.handle(attitude_target(7, 0.5, q=[0.9, 0.1, 0.0, 0.0]), ep)  # not unit
    sitl.handle(attitude_target(7, 0.5, target=42), ep)  # another system
    sitl.handle(attitude_target(7, math.nan), ep)  # NaN thrust
    assert ap.counters["attitude_target_rejected"] == 4
    sitl.handle(attitude_target(128 | 6, 0.5, roll_rate=0.3), ep)  # rates only (roll)
    assert ap.offboard_sp.q is None and ap.offboard_sp.rates_frd_rad_s == pytest.approx((0.3, 0.0, 0.0))


def test_px4_parameters_bytewise_ints_and_ranges() -> None:
    sitl, ep = in_process(autopilot="px4")
    sitl.handle(GCS.msg("param_set", 1, 1, b"COM_OF_LOSS_T", 0.5, 9), ep)
    pv = ep.of("PARAM_VALUE")[-1]
    assert pv.param_id == "COM_OF_LOSS_T" and pv.param_value == pytest.approx(0.5)
    assert sitl.autopilot.offboard_timeout_s() == pytest.approx(0.5)
    sitl.handle(GCS.msg("param_request_read", 1, 1, b"COM_OBL_RC_ACT", -1), ep)
    pv = ep.of("PARAM_VALUE")[-1]
    import struct

    assert pv.param_type == 6 and struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    sitl.handle(GCS.msg("param_set", 1, 1, b"COM_OF_LOSS_T", 1e9, 9), ep)  # out of range: refused, unchanged
    assert sitl.autopilot.offboard_timeout_s() == pytest.approx(0.5)
    n = len(ep.of("PARAM_VALUE"))
    sitl.handle(GCS.msg("param_request_list", 1, 1), ep)
    assert len(ep.of("PARAM_VALUE")) - n == len(sitl.autopilot.params.order)


def test_message_interval_and_request_message() -> None:
    sitl, ep = in_process(autopilot="px4")
    sitl.handle(command(511, 32, 10_000), ep)  # LOCAL_POSITION_NED at 100 Hz
    assert acks(ep, 511)[-1].result == 0
    n0 = len(ep.of("LOCAL_POSITION_NED"))
    run_for(sitl, 1.0)
    assert 98 <= len(ep.of("LOCAL_POSITION_NED")) - n0 <= 102
    sitl.handle(command(511, 30, -1), ep)  # ATTITUDE off
    n1 = len(ep.of("ATTITUDE"))
    run_for(sitl, 0.5)
    assert len(ep.of("ATTITUDE")) == n1
    sitl.handle(command(512, 148), ep)
    assert ep.of("AUTOPILOT_VERSION") and acks(ep, 512)[-1].result == 0
    assert ep.of("AUTOPILOT_VERSION")[-1].capabilities & 8192  # MAVLink 2
    sitl.handle(command(31000), ep)
    assert acks(ep, 31000)[-1].result == 3  # UNSUPPORTED


def test_time_boot_ms_is_simulated_time() -> None:
    sitl, ep = in_process(autopilot="px4")
    run_for(sitl, 3.0)
    assert ep.of("ATTITUDE")[-1].time_boot_ms == pytest.approx(3000, abs=21)


# ---------------------------------------------------------------- ArduPilot


def _ardupilot(boot_s: float = 2.0, **kw: object):  # type: ignore[no-untyped-def]
    sitl, ep = in_process(autopilot="ardupilot", boot_s=boot_s, sensors=_no_noise(), **kw)
    return sitl, ep


def _no_noise():  # type: ignore[no-untyped-def]
    from sitl.sensors import PRESETS

    return PRESETS["none"]


def test_ardupilot_arming_waits_for_the_ekf() -> None:
    sitl, ep = _ardupilot(boot_s=5.0)  # ArduCopter's 41 s boot (sitl.boot) scaled to 5 s
    run_for(sitl, 1.2)
    hb = ep.of("HEARTBEAT")[-1]
    assert hb.autopilot == 3 and hb.base_mode == 0x59 and hb.custom_mode == 0
    assert not ep.of("LOCAL_POSITION_NED")  # no origin yet
    sitl.handle(command(400, 1), ep)
    assert acks(ep, 400)[-1].result == 4 and not sitl.autopilot.armed  # MAV_RESULT_FAILED, as ArduCopter
    assert any("EKF" in m.text for m in ep.of("STATUSTEXT"))
    flags = [m.flags for m in ep.of("EKF_STATUS_REPORT")]
    assert flags[0] == 0x400 and flags[-1] == 0xA7  # uninitialised, then aligning, as ArduCopter's EKF3 reports it
    assert not ep.of("SYS_STATUS")[-1].onboard_control_sensors_health & 0x10000000  # pre-arm failing
    run_for(sitl, 4.5)
    # ArduCopter's steady state without a rangefinder: 0x33f, never POS_VERT_AGL (0x40)
    assert ep.of("EKF_STATUS_REPORT")[-1].flags == 0x33F and ep.of("LOCAL_POSITION_NED")
    assert ep.of("SYS_STATUS")[-1].onboard_control_sensors_health & 0x10000000  # pre-arm passing
    sitl.handle(GCS.msg("set_mode", 1, 1, 20), ep)
    sitl.handle(command(400, 1), ep)
    assert sitl.autopilot.armed and sitl.autopilot.mode == "GUIDED_NOGPS"
    run_for(sitl, 1.1)
    assert ep.of("HEARTBEAT")[-1].base_mode == 0xD9 and ep.of("HEARTBEAT")[-1].custom_mode == 20


def _airborne_guided(sitl, ep, climb_to_m: float = 2.0) -> None:  # type: ignore[no-untyped-def]
    run_for(sitl, 2.1)
    sitl.handle(GCS.msg("set_mode", 1, 1, 20), ep)
    sitl.handle(command(400, 1), ep)
    while sitl.plant.state.pos_ned_m[2] > -climb_to_m:
        stream(sitl, 0.1, 0.8)
    stream(sitl, 3.0, 0.5)


@pytest.mark.parametrize(("thrust", "climb_m_s"), [(0.7, 1.0), (0.5, 0.0), (0.3, -0.6)])
def test_ardupilot_thrust_is_a_climb_rate_by_default(thrust: float, climb_m_s: float) -> None:
    sitl, ep = _ardupilot()
    _airborne_guided(sitl, ep)
    stream(sitl, 3.0, thrust)
    assert -sitl.plant.state.vel_ned_m_s[2] == pytest.approx(climb_m_s, abs=0.1)


@pytest.mark.parametrize(("wait_s", "lo_s", "hi_s"), [(0.0, 3.6, 4.3), (3.0, 1.6, 2.3)])
def test_ardupilot_guided_nogps_takeoff_waits_for_the_interlock_spools_up_then_climbs(
    wait_s: float, lo_s: float, hi_s: float
) -> None:
    """ArduCopter (Copter::motors_output, ModeGuided::angle_control_run): the motor interlock stays off for 2 s
    after arming; the first climb demand on the ground then spools up for MOT_SPOOL_TIME (0.5 s) at zero throttle,
    and AC_PosControl's vertical controller starts from zero throttle. On its SITL the quad is 0.2 m up 3.99-4.12 s
    after a demand made at the arming (docs/fidelity.md); a demand made 3 s after it waits for no interlock."""
    sitl, ep = _ardupilot(boot_s=0.0)
    sitl.handle(GCS.msg("set_mode", 1, 1, 20), ep)
    sitl.handle(command(400, 1), ep)
    stream(sitl, wait_s, 0.5)
    assert sitl.plant.state.on_ground
    t0 = sitl.t_s
    while sitl.plant.state.pos_ned_m[2] > -0.2 and sitl.t_s < t0 + 8.0:
        stream(sitl, 0.02, 0.7)
    assert lo_s <= sitl.t_s - t0 <= hi_s


def test_ardupilot_roll_step_as_on_arducopters_sitl() -> None:
    """A 10 deg roll setpoint in GUIDED_NOGPS rises (10-90 %) in 0.30 s with 0.4-0.7 % overshoot on ArduCopter's
    SITL (docs/fidelity.md): ATC_INPUT_TC shaping, then AC_PID's rate loop (target filter FLTT, D on the error, a
    two-pole gyro filter) on the SITL plus frame's side motors 0.35 m out. Within 10 % of that rise, 1.5 points
    of that overshoot (the fidelity goal: 20 %, 2 points)."""
    from benchmarks.fidelity_probe import step_response

    sitl, ep = _ardupilot()
    _airborne_guided(sitl, ep)
    t0, rolls = sitl.t_s, []
    q = list(quat_from_euler(math.radians(10.0), 0.0, 0.0))
    period = round(0.02 / sitl.dt_s)

    def each(s: object) -> None:
        if s.steps % period == 0:  # type: ignore[attr-defined]
            s.handle(attitude_target(7, 0.5, q), s.endpoints[0])  # type: ignore[attr-defined]
        if s.steps % 5 == 0:  # type: ignore[attr-defined]  # sampled at 100 Hz, as the probe's ATTITUDE
            rolls.append((s.t_s - t0, math.degrees(euler_from_quat(s.plant.state.q)[0])))  # type: ignore[attr-defined]

    run_for(sitl, 1.5, each)
    rise, overshoot = step_response(rolls, 10.0)
    assert rise is not None and overshoot is not None
    assert 0.27 <= rise <= 0.33 and overshoot <= 1.5, (rise, overshoot)


def test_ardupilot_thrust_option_with_angle_boost() -> None:
    sitl, ep = _ardupilot()
    _airborne_guided(sitl, ep)
    sitl.handle(GCS.msg("param_set", 1, 1, b"GUID_OPTIONS", 8.0, 6), ep)
    hover = sitl.plant.hover_collective()
    z0 = sitl.plant.state.pos_ned_m[2]
    tilted = list(quat_from_euler(math.radians(15), 0.0, 0.0))
    # the collective is the level hover value: ArduPilot divides by cos(tilt) itself, so height is kept
    stream(sitl, 2.0, hover, q=tilted)
    assert abs(sitl.plant.state.pos_ned_m[2] - z0) < 0.3
    assert sitl.plant.state.vel_ned_m_s[1] > 1.0  # rolled right: moving east


def test_ardupilot_refusals_and_guided_timeout() -> None:
    sitl, ep = _ardupilot()
    run_for(sitl, 2.1)
    ap = sitl.autopilot
    sitl.handle(attitude_target(7, 0.5), ep)  # STABILIZE: not a guided mode
    assert ap.offboard_sp is None
    sitl.handle(GCS.msg("set_mode", 1, 1, 20), ep)
    sitl.handle(attitude_target(7 | 64, 0.5), ep)  # THROTTLE_IGNORE
    sitl.handle(attitude_target(1, 0.5), ep)  # a mix of rate bits
    sitl.handle(attitude_target(7, 0.5, q=[0.99, 0.0, 0.0, 0.0]), ep)  # not unit within 1e-3
    assert ap.counters["attitude_target_rejected"] == 4 and ap.offboard_sp is None
    sitl.handle(command(400, 1), ep)
    while sitl.plant.state.pos_ned_m[2] > -2.0:
        stream(sitl, 0.1, 0.8)
    t_last = ap.offboard_sp_t
    run_for(sitl, 5.0)
    fs = [e for e in ap.events if e.kind == "failsafe"]
    assert fs and fs[0].t_s - t_last == pytest.approx(3.0, abs=0.01)
    assert ap.mode == "GUIDED_NOGPS"  # it stays, levels and holds altitude
    assert abs(sitl.plant.state.vel_ned_m_s[2]) < 0.2


def test_ardupilot_flies_on_its_estimate_attitude_bias() -> None:
    """With the ``ekf3`` preset the estimate reads +0.11 deg roll on a level vehicle, and the autopilot levels the
    estimate: the vehicle hangs at -0.11 deg, reports level (ATTITUDE) and drifts sideways unless trimmed."""
    from sitl.sensors import PRESETS

    sitl, ep = in_process(autopilot="ardupilot", boot_s=2.0, sensors=PRESETS["ekf3"])
    _airborne_guided(sitl, ep)
    true_roll = math.degrees(euler_from_quat(sitl.plant.state.q)[0])
    reported = [math.degrees(m.roll) for m in ep.of("ATTITUDE")[-50:]]
    assert true_roll == pytest.approx(-0.11, abs=0.02)
    assert sum(reported) / len(reported) == pytest.approx(0.0, abs=0.02)
    assert sitl.plant.state.vel_ned_m_s[1] < -0.02  # rolled left: moving west
