"""The built-in SITL's RC input as each real autopilot has it (``sitl/autopilot/rc.py``): the stock RC parameters
answered over the parameter protocol, RC_CHANNELS the raw input, the sticks read through the flavour's own map and
calibration (ArduCopter: a low channel 2 is forward, MANUAL_CONTROL becomes RC overrides; PX4 SITL: joystick
only, RC not read without a map and a calibration), PX4's MANUAL_CONTROL stream of what it flies."""

from __future__ import annotations

import struct
from typing import Any

import pytest

from tests.sitl.harness import Client, in_process, run_for

GCS = Client(sysid=255, compid=190)
KEEP = 65535  # RC_CHANNELS_OVERRIDE: this channel left alone


def param(sitl: Any, ep: Any, name: str) -> float:
    sitl.handle(GCS.msg("param_request_read", 1, 1, name.encode(), -1), ep)
    pv = ep.of("PARAM_VALUE")[-1]
    assert pv.param_id == name
    if pv.param_type == 6 and sitl.autopilot.params.bytewise_ints:
        return float(struct.unpack("<i", struct.pack("<f", pv.param_value))[0])
    return float(pv.param_value)


def override(sitl: Any, ep: Any, **chans: int) -> None:
    rc = [KEEP] * 18
    for k, v in chans.items():
        rc[int(k[2:]) - 1] = v
    sitl.handle(GCS.msg("rc_channels_override", 1, 1, *rc), ep)


def rc_channels(sitl: Any, ep: Any) -> Any:
    n = len(ep.of("RC_CHANNELS"))
    run_for(sitl, 0.25)
    assert len(ep.of("RC_CHANNELS")) > n
    return ep.of("RC_CHANNELS")[-1]


@pytest.mark.parametrize(("name", "value"), [("RCMAP_PITCH", 2), ("RCMAP_YAW", 4), ("RC2_MIN", 1000),
                                             ("RC2_MAX", 2000), ("RC2_TRIM", 1500), ("RC2_REVERSED", 0),
                                             ("RC2_DZ", 20), ("RC3_DZ", 30), ("RC4_DZ", 20), ("RC5_MIN", 1100),
                                             ("RC16_MAX", 1900), ("ANGLE_MAX", 3000)])  # fmt: skip
def test_ardupilot_answers_its_sitls_stock_rc_parameters(name: str, value: float) -> None:
    sitl, ep = in_process(autopilot="ardupilot")
    assert param(sitl, ep, name) == value


@pytest.mark.parametrize(("name", "value"), [("RC_MAP_PITCH", 0), ("RC_MAP_YAW", 0), ("RC_CHAN_CNT", 0),
                                             ("COM_RC_IN_MODE", 1), ("RC2_MIN", 1000), ("RC2_TRIM", 1500),
                                             ("RC2_MAX", 2000), ("RC2_REV", 1.0), ("RC2_DZ", 10.0),
                                             ("RC12_DZ", 0.0), ("MPC_MAN_TILT_MAX", 35.0)])  # fmt: skip
def test_px4_answers_its_sitls_stock_rc_parameters(name: str, value: float) -> None:
    sitl, ep = in_process(autopilot="px4")
    assert param(sitl, ep, name) == value


def test_ardupilot_reads_a_low_channel_2_as_forward_and_manual_control_as_overrides() -> None:
    sitl, ep = in_process(autopilot="ardupilot")
    ap = sitl.autopilot
    override(sitl, ep, ch2=1400, ch4=1620)
    assert ap.pilot.pitch == pytest.approx((1480 - 1400) / 480) and ap.pilot.yaw == pytest.approx(100 / 480)
    rc = rc_channels(sitl, ep)
    assert (rc.chan2_raw, rc.chan4_raw, rc.chan1_raw, rc.chan3_raw) == (1400, 1620, 1500, 1000)  # raw input
    override(sitl, ep, ch2=0)  # 0 releases channels 1-8 to the receiver
    assert rc_channels(sitl, ep).chan2_raw == 1500 and ap.pilot.pitch == 0.0
    # GCS_MAVLINK::manual_override: x forward 500 -> 1000 + 1000 (-500 + 1000) / 2000 = 1250 us on channel 2
    sitl.handle(GCS.msg("manual_control", 1, 500, 0, 500, 0, 0), ep)
    rc = rc_channels(sitl, ep)
    assert (rc.chan2_raw, rc.chan3_raw) == (1250, 1500) and ap.pilot.pitch == pytest.approx((1480 - 1250) / 480)


def test_px4_reads_the_joystick_and_not_an_rc_it_has_no_map_for() -> None:
    sitl, ep = in_process(autopilot="px4")
    ap = sitl.autopilot
    override(sitl, ep, ch2=2000)
    assert ap.pilot.pitch == 0.0 and rc_channels(sitl, ep).chan2_raw == 2000  # RC_CHANNELS carries it all the same
    sitl.handle(GCS.msg("command_long", 1, 1, 511, 0, 69, 50_000, 0, 0, 0, 0, 0), ep)  # MANUAL_CONTROL at 20 Hz
    sitl.handle(GCS.msg("manual_control", 1, 300, 0, 500, -200, 0), ep)
    assert ap.pilot.pitch == pytest.approx(0.3)
    run_for(sitl, 0.2)
    mc = ep.of("MANUAL_CONTROL")[-1]
    assert (mc.x, mc.r, mc.z) == (300, -200, 500)  # PX4's manual_control_setpoint as it streams it
    run_for(sitl, 1.0)  # no stick input for 0.5 s: it publishes none
    n = len(ep.of("MANUAL_CONTROL"))
    run_for(sitl, 0.5)
    assert len(ep.of("MANUAL_CONTROL")) == n


def test_px4_reads_rc_with_a_map_a_calibration_and_rc_allowed() -> None:
    sitl, ep = in_process(autopilot="px4")
    for name, value in (("RC_MAP_PITCH", 2), ("RC_CHAN_CNT", 8), ("COM_RC_IN_MODE", 0)):
        sitl.handle(GCS.msg("param_set", 1, 1, name.encode(), struct.unpack("<f", struct.pack("<i", value))[0], 6), ep)
    sitl.handle(GCS.msg("param_set", 1, 1, b"RC2_REV", -1.0, 9), ep)
    override(sitl, ep, ch2=1600)
    assert sitl.autopilot.pilot.pitch == pytest.approx(-(1600 - 1510) / 490)  # RC2_REV -1: high is back
    sitl.handle(GCS.msg("manual_control", 1, 300, 0, 500, 0, 0), ep)  # COM_RC_IN_MODE 0: RC only
    assert sitl.autopilot.pilot.pitch == pytest.approx(-(1600 - 1510) / 490)
