"""The boot as the real SITLs go through it (``sitl.boot``), in-process on the real timeline: ArduCopter's EKF
flags, refusals and LOCAL_POSITION_NED only once it uses GPS; PX4's dead-reckoned, drifting estimate, its reset
at GPS fusion and its "Preflight Fail" refusals; and the fast-forward (``boot_s = 0``) CI uses."""

from __future__ import annotations

import itertools
import math

import pytest

from sitl.boot import ARDUPILOT_STAGES, PX4_STAGES, BootTimeline
from sitl.sensors import PRESETS
from tests.sitl.harness import Client, in_process, px4_events, run_for

GCS = Client()


def command(cmd: int, *params: float) -> object:
    return GCS.msg("command_long", 1, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))


def last_ack(ep: object, cmd: int) -> object:
    return [m for m in ep.of("COMMAND_ACK") if m.command == cmd][-1]  # type: ignore[attr-defined]


def run_until(sitl: object, t_s: float) -> None:
    run_for(sitl, t_s - sitl.t_s)  # type: ignore[attr-defined]


def test_timeline_scales_to_boot_s_and_zero_is_ready_at_once() -> None:
    real = BootTimeline("ardupilot")
    assert real.boot_s == ARDUPILOT_STAGES[-1].t_s == pytest.approx(41.0) and BootTimeline(
        "px4"
    ).boot_s == pytest.approx(34.3)
    assert real.stage(10.0).flags == 0xA7 and not real.stage(40.9).position and real.stage(41.0).position
    half = BootTimeline("ardupilot", 20.5)  # every stage at half its time
    assert half.stage(4.9).arm_refusal == real.stage(9.8).arm_refusal
    assert half.stage(11.3).arm_refusal is None and half.stage(11.2).arm_refusal is not None
    fast = BootTimeline("px4", 0.0)
    assert fast.stage(0.0) == PX4_STAGES[-1] and fast.position_offset(0.0) == (0.0, 0.0, 0.0)
    assert fast.texts_due(0.0) == ["GPS: 3D fix"]  # said at once, not lost
    with pytest.raises(ValueError, match="boot_s"):
        BootTimeline("px4", -1.0)
    with pytest.raises(ValueError, match="flavour"):
        BootTimeline("betaflight")


def test_ardupilot_real_boot_flags_refusals_and_position_only_once_using_gps() -> None:
    sitl, ep = in_process(autopilot="ardupilot", boot_s=None, sensors=PRESETS["none"])
    run_until(sitl, 10.0)
    sitl.handle(GCS.msg("set_mode", 1, 1, 20), ep)  # GUIDED_NOGPS needs no position
    sitl.handle(command(400, 1), ep)
    ack = last_ack(ep, 400)
    assert ack.result == 4 and not sitl.autopilot.armed  # MAV_RESULT_FAILED, as ArduCopter answers
    assert ep.of("STATUSTEXT")[-1].text == "Arm: Accels inconsistent"
    run_until(sitl, 30.0)
    sitl.handle(GCS.msg("set_mode", 1, 1, 4), ep)  # GUIDED needs a position: none before "using GPS"
    assert sitl.autopilot.mode == "GUIDED_NOGPS"
    assert not ep.of("LOCAL_POSITION_NED") and not ep.of("GLOBAL_POSITION_INT")
    run_until(sitl, 42.0)
    first_lpn = ep.of("LOCAL_POSITION_NED")[0].time_boot_ms / 1e3
    assert first_lpn == pytest.approx(41.0, abs=0.05)
    flags = [m.flags for m in ep.of("EKF_STATUS_REPORT")]
    seen = [f for i, f in enumerate(flags) if i == 0 or f != flags[i - 1]]
    assert seen == [0x400, 0x0, 0xA7, 0x33F]  # never POS_VERT_AGL (0x40) without a rangefinder
    texts = [m.text for m in ep.of("STATUSTEXT")]
    assert texts.index("EKF3 IMU0 origin set") < texts.index("EKF3 IMU0 is using GPS")
    sitl.handle(command(400, 1), ep)
    assert last_ack(ep, 400).result == 0 and sitl.autopilot.armed


def test_px4_real_boot_dead_reckons_then_resets_at_gps_fusion() -> None:
    sitl, ep = in_process(autopilot="px4", boot_s=None, sensors=PRESETS["none"])
    run_until(sitl, 15.0)
    lpn = ep.of("LOCAL_POSITION_NED")
    assert lpn[0].time_boot_ms == pytest.approx(1200, abs=25)  # from its first messages on, as PX4 dead-reckons
    assert lpn[-1].y < -10.0 and sitl.plant.state.pos_ned_m == (0.0, 0.0, 0.0)  # drifting; the vehicle is not
    assert ep.of("ESTIMATOR_STATUS")[-1].flags == 0xE4
    sitl.handle(command(400, 1), ep)
    assert last_ack(ep, 400).result == 1  # TEMPORARILY_REJECTED
    run_for(sitl, 0.02)
    # as PX4 v1.15 says it on a link without a ground station: events, no STATUSTEXT (sitl.px4_events)
    assert px4_events(ep)[-1][2] == "Arming denied: Resolve system health failures first"
    assert not ep.of("STATUSTEXT")
    run_until(sitl, 34.1)
    ys = [(m.time_boot_ms / 1e3, m.y) for m in ep.of("LOCAL_POSITION_NED")]
    jumps = [(t, b - a) for (_, a), (t, b) in itertools.pairwise(ys) if abs(b - a) > 1.0]
    assert len(jumps) == 1 and jumps[0][0] == pytest.approx(33.3, abs=0.05)  # the reset when GPS is fused
    assert math.isclose(ys[-1][1], 0.0, abs_tol=1e-9)
    assert ep.of("ESTIMATOR_STATUS")[-1].flags == 0x37F
    run_until(sitl, 34.5)
    sitl.handle(command(400, 1), ep)
    assert last_ack(ep, 400).result == 0 and sitl.autopilot.armed


def test_ardupilot_armed_before_gps_use_uses_gps_only_after_disarming() -> None:
    """ArduCopter's EKF3 learns its gyro biases, which GPS use waits for, only while disarmed before it uses GPS
    (sitl.boot.ARDUPILOT_GPS_AFTER_DISARM_S): after a GUIDED_NOGPS flight disarmed at 47.1 s its SITL used GPS at
    68.4 s, not at the 41 s of a vehicle left on the ground."""
    sitl, ep = in_process(autopilot="ardupilot", boot_s=None, sensors=PRESETS["none"])
    sitl.set_message_interval(193, 50_000)  # EKF_STATUS_REPORT at 20 Hz
    run_until(sitl, 23.0)
    sitl.handle(GCS.msg("set_mode", 1, 1, 20), ep)
    sitl.handle(command(400, 1), ep)
    assert sitl.autopilot.armed
    run_until(sitl, 30.0)
    sitl.handle(command(400, 0), ep)
    assert not sitl.autopilot.armed
    # the disarming reads uninitialised (0x400) for 0.2 s, then aligned again, as ArduCopter's EKF3 reported it
    seen = len(ep.of("EKF_STATUS_REPORT"))
    run_until(sitl, 30.19)
    assert {m.flags for m in ep.of("EKF_STATUS_REPORT")[seen:]} == {0x400}
    run_until(sitl, 30.3)
    assert ep.of("EKF_STATUS_REPORT")[-1].flags == 0xA7
    run_until(sitl, 45.0)
    assert not ep.of("LOCAL_POSITION_NED") and ep.of("EKF_STATUS_REPORT")[-1].flags == 0xA7
    run_until(sitl, 52.0)
    assert ep.of("LOCAL_POSITION_NED")[0].time_boot_ms / 1e3 == pytest.approx(30.0 + 21.3, abs=0.05)
    assert ep.of("EKF_STATUS_REPORT")[-1].flags == 0x33F
    # scaled with the boot, and no effect once GPS is in use or on PX4
    half = BootTimeline("ardupilot", 20.5)
    half.armed_changed(12.0, True)
    assert not half.stage(30.0).gps
    half.armed_changed(15.0, False)
    assert half.stage(15.0 + 21.3 / 2).gps and not half.stage(15.0 + 21.3 / 2 - 0.01).gps
    half.armed_changed(30.0, True)
    assert half.stage(30.0).gps
    px4 = BootTimeline("px4")
    px4.armed_changed(10.0, True)
    assert px4.stage(34.3).gps


@pytest.mark.parametrize(
    ("argv", "sensors", "release"),
    [
        (["--autopilot", "ardupilot"], "ekf3", 1.2),  # ArduCopter SITL's EKF3 on its holding ground
        (["--autopilot", "px4"], "gps", 0.0),  # PX4 SIH's GPS-grade EKF2, its range aid off (EKF2_RNG_CTRL 0)
        (["--autopilot", "px4", "--sensors", "auto"], "gps", 0.0),
        (["--autopilot", "px4", "--sensors", "px4-stock"], "px4-stock", 0.0),  # PX4's default: range aid on
        (["--autopilot", "ardupilot", "--plant", "pvtol"], "mocap", 0.0),  # no real SITL flies these plants
        (["--autopilot", "ardupilot", "--generic-quad"], "mocap", 0.0),
        (["--autopilot", "ardupilot", "--sensors", "mocap", "--ground-release", "0"], "mocap", 0.0),
        (["--autopilot", "px4", "--sensors", "polhemus", "--ground-release", "0.5"], "polhemus", 0.5),
    ],
)
def test_the_defaults_are_what_the_real_sitl_flies_on(argv: list[str], sensors: str, release: float) -> None:
    import argparse

    from sitl.cli import add_arguments, config_from_args
    from sitl.sensors import PRESETS

    p = argparse.ArgumentParser()
    add_arguments(p)
    cfg = config_from_args(p.parse_args(argv))
    assert cfg.sensors == PRESETS[sensors] and cfg.ground_release_m_s == release
