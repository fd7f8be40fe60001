"""The pilot's sticks as the autopilots read them (``pvtol_mav/link/dialects/sticks.py``): the normalisation of each
against its own formula worked by hand (ArduPilot ``RC_Channel::norm_input_dz``, PX4 ``rc_update``'s
``interpolateNXY``) for reversal, a trim off centre, the dead zone and the range; the same against the built-in
SITL's independent code (``sitl/autopilot/rc.py``) over a grid; the sign convention (ArduPilot: a low channel 2 is
forward; PX4: a high one); the map read from an autopilot's parameters, its documented defaults where it does not
answer; PX4's own MANUAL_CONTROL winning over RC_CHANNELS; and stale sticks reading centred."""

from __future__ import annotations

import asyncio
import itertools
import math
from types import SimpleNamespace
from typing import Any

import pytest

from pvtol_mav.link.dialects import dialect_for
from pvtol_mav.link.dialects.sticks import (
    ARDUPILOT_RC,
    PX4_RC,
    RcCalibrationError,
    RcChannel,
    StickMap,
    StickReader,
    ardupilot_norm,
    build_stick_map,
    px4_norm,
)
from pvtol_mav.offboard.controller import STICKS_STALE_S, Controller
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.spec import FlightSpec, PilotSpec, SpecError
from sitl.autopilot.rc import norm_input_dz, px4_channel

COPTER_SITL = RcChannel(2, 1000, 2000, 1500, False, 20)  # copter.parm's RC2, Copter's default dead zone
PX4_STOCK = RcChannel(2, 1000, 2000, 1500, False, 10)


@pytest.mark.parametrize(
    ("ch", "pulse", "expected"),
    [
        (COPTER_SITL, 1400, (1400 - 1480) / (1480 - 1000)),  # below the dead zone: from its edge to the min
        (COPTER_SITL, 1600, (1600 - 1520) / (2000 - 1520)),
        (COPTER_SITL, 1480, 0.0),  # the dead zone's edge
        (COPTER_SITL, 1515, 0.0),
        (COPTER_SITL, 1000, -1.0),
        (COPTER_SITL, 900, -1.0),  # below the min: limited to -1
        (COPTER_SITL, 2150, 1.0),
        (RcChannel(2, 1000, 2000, 1500, True, 20), 1400, (1480 - 1400) / 480),  # RC2_REVERSED 1
        (RcChannel(2, 1100, 1900, 1550, False, 0), 1500, (1500 - 1550) / (1550 - 1100)),  # trim off centre
        (RcChannel(2, 1100, 1900, 1550, False, 0), 1700, (1700 - 1550) / (1900 - 1550)),
        (RcChannel(2, 1480, 2000, 1500, False, 20), 1400, 0.0),  # the dead zone down to the min: no low side
        (RcChannel(2, 1100, 1900, 1500, False, 0), 1500, 0.0),
    ],
)
def test_ardupilot_norm_input_dz(ch: RcChannel, pulse: int, expected: float) -> None:
    assert ardupilot_norm(pulse, ch) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(
    ("ch", "pulse", "expected"),
    [
        (PX4_STOCK, 1400, (1400 - 1490) / (1490 - 1000)),  # interpolateNXY through (min,-1), (trim-dz,0), (max,1)
        (PX4_STOCK, 1600, (1600 - 1510) / (2000 - 1510)),
        (PX4_STOCK, 1495, 0.0),
        (PX4_STOCK, 1000, -1.0),
        (PX4_STOCK, 850, -1.0),
        (PX4_STOCK, 2100, 1.0),
        (RcChannel(2, 1000, 2000, 1500, True, 10), 1600, -(1600 - 1510) / 490),  # RC2_REV -1
        (RcChannel(2, 1100, 1900, 1450, False, 0), 1700, (1700 - 1450) / (1900 - 1450)),  # trim off centre
        (RcChannel(2, 1100, 1900, 1450, False, 0), 1300, (1300 - 1450) / (1450 - 1100)),
        (RcChannel(2, 1000, 2000, 1500, False, 100), 1550, 0.0),
    ],
)
def test_px4_rc_update(ch: RcChannel, pulse: int, expected: float) -> None:
    assert px4_norm(pulse, ch) == pytest.approx(expected, abs=1e-9)


CHANNELS = [RcChannel(2, lo, hi, trim, rev, dz) for lo, hi, trim, rev, dz in itertools.product(
    (1000, 1100), (1900, 2000), (1450, 1500, 1560), (False, True), (0, 10, 20, 35))]  # fmt: skip


def test_the_service_and_the_sitl_read_a_channel_alike() -> None:
    """Two codings of each autopilot's formula, the service's and the built-in SITL's, agree to 1e-9 over pulses
    800..2200 us and 96 calibrations (reversal, trims off centre, dead zones, ranges)."""
    for ch, pulse in itertools.product(CHANNELS, range(800, 2201, 7)):
        ap = norm_input_dz(pulse, int(ch.min_us), int(ch.max_us), int(ch.trim_us), ch.reversed, int(ch.dead_zone_us))
        px = px4_channel(pulse, ch.min_us, ch.trim_us, ch.max_us, -1.0 if ch.reversed else 1.0, ch.dead_zone_us)
        assert ardupilot_norm(pulse, ch) == pytest.approx(ap, abs=1e-9), (ch, pulse)
        assert px4_norm(pulse, ch) == pytest.approx(px, abs=1e-9), (ch, pulse)
        assert -1.0 <= ap <= 1.0 and -1.0 <= px <= 1.0


def rc_channels(**chans: int) -> Any:
    fields = {f"chan{n}_raw": 1500 for n in range(1, 19)} | {"chancount": 18} | chans
    return SimpleNamespace(get_type=lambda: "RC_CHANNELS", **fields)


def manual_control(x: int, r: int) -> Any:
    return SimpleNamespace(get_type=lambda: "MANUAL_CONTROL", x=x, y=0, z=500, r=r)


def test_a_low_channel_2_is_forward_on_ardupilot_and_a_high_one_on_px4() -> None:
    """ArduCopter's pitch is + nose up for a + channel 2, so its forward (the service's +) is a low pulse; PX4's
    manual_control_setpoint.pitch is + forward for a high pulse. 1400 us on ArduCopter's SITL: a sixth of full
    stick forward (its ALT_HOLD: -5 deg of its 30)."""
    ap = build_stick_map(ARDUPILOT_RC, {"RC2_MIN": 1000, "RC2_MAX": 2000, "RC4_MIN": 1000, "RC4_MAX": 2000},
                         (None, None))  # fmt: skip
    r = ap.from_rc_channels(rc_channels(chan2_raw=1400, chan4_raw=1620))
    assert r.pitch == pytest.approx(1 / 6) and r.yaw == pytest.approx(100 / 480)
    assert ap.from_rc_channels(rc_channels(chan2_raw=1600)).pitch == pytest.approx(-1 / 6)
    px = build_stick_map(PX4_RC, {"RC_MAP_PITCH": 2, "RC_MAP_YAW": 4, "RC_CHAN_CNT": 8, "COM_RC_IN_MODE": 0},
                         (None, None))  # fmt: skip
    assert px.rc_in_use
    assert px.from_rc_channels(rc_channels(chan2_raw=1600)).pitch == pytest.approx(90 / 490)


def test_invalid_pulses_read_centred_and_unused_channels_too() -> None:
    ap = build_stick_map(ARDUPILOT_RC, {}, (None, None))
    for raw in (0, 65535, 700, 2300):
        assert ap.from_rc_channels(rc_channels(chan2_raw=raw)).pitch == 0.0
    assert ap.from_rc_channels(rc_channels(chan2_raw=1100, chancount=1)).pitch == 0.0  # beyond chancount


def test_the_autopilots_documented_defaults_where_it_does_not_answer() -> None:
    """Nothing answered: ArduCopter's RCMAP_PITCH 2 / RCMAP_YAW 4 and RC_Channel's 1100/1500/1900 with Copter's
    dead zone 20; PX4's RC_MAP_* 0 (no RC stick) and no RC calibration: its MANUAL_CONTROL only. Each parameter not
    read is named in a note."""
    ap = build_stick_map(ARDUPILOT_RC, {}, (None, None))
    assert ap.pitch == RcChannel(2, 1100, 1900, 1500, False, 20) and ap.yaw == RcChannel(4, 1100, 1900, 1500, False, 20)
    assert {"RCMAP_PITCH", "RC2_MIN", "RC2_DZ", "RC4_REVERSED"} <= set(ap.unread)
    assert any("not read from the autopilot" in n and "RC2_TRIM" in n for n in ap.notes)
    px = build_stick_map(PX4_RC, {}, (None, None))
    assert px.pitch is None and px.yaw is None and not px.rc_in_use and px.manual_control
    assert px.from_rc_channels(rc_channels(chan2_raw=2000)) == px.from_rc_channels(rc_channels())
    assert px.from_rc_channels(rc_channels(chan2_raw=2000)).pitch is None
    # PX4 joystick-only (its SITL) with an RC map and calibration: RC is still not read, as PX4 does not
    joy = build_stick_map(PX4_RC, {"RC_MAP_PITCH": 2, "RC_CHAN_CNT": 8, "COM_RC_IN_MODE": 1}, (None, None))
    assert not joy.rc_in_use and any("COM_RC_IN_MODE 1" in n for n in joy.notes)


def test_the_configuration_overrides_the_channel_and_says_so() -> None:
    read = {"RCMAP_PITCH": 2.0, "RCMAP_YAW": 4.0, "RC6_MIN": 1000, "RC6_MAX": 2000, "RC6_TRIM": 1500,
            "RC6_REVERSED": 1, "RC6_DZ": 0}  # fmt: skip
    m = build_stick_map(ARDUPILOT_RC, read, (6, None))
    assert m.pitch == RcChannel(6, 1000, 2000, 1500, True, 0)
    assert any("pilot.pitch_channel 6 overrides the autopilot's RCMAP_PITCH 2" in n for n in m.notes)
    assert m.from_rc_channels(rc_channels(chan6_raw=1600)).pitch == pytest.approx(0.2)  # reversed: high forward


def test_an_unusable_calibration_reads_centred() -> None:
    m = build_stick_map(ARDUPILOT_RC, {"RC2_MIN": 0.0}, (None, None))
    assert m.pitch is None and any("not usable" in n for n in m.notes)
    with pytest.raises(RcCalibrationError, match="RC2 min_us"):
        RcChannel(2, math.nan, 2000, 1500)
    with pytest.raises(RcCalibrationError, match=r"1\.\.18"):
        RcChannel(19, 1000, 2000, 1500)


def test_px4s_own_manual_control_wins_over_rc_once_it_comes() -> None:
    m = build_stick_map(PX4_RC, {"RC_MAP_PITCH": 2, "RC_MAP_YAW": 4, "RC_CHAN_CNT": 8, "COM_RC_IN_MODE": 3},
                        (None, None))  # fmt: skip
    reader = StickReader(m)
    assert reader.read(rc_channels(chan2_raw=2000)).pitch == pytest.approx(1.0)
    r = reader.read(manual_control(200, -250))
    assert (r.pitch, r.yaw) == (pytest.approx(0.2), pytest.approx(-0.25))
    assert reader.read(rc_channels(chan2_raw=2000)).pitch is None  # PX4's choice is what its modes fly
    ap = StickReader(build_stick_map(ARDUPILOT_RC, {}, (None, None)))
    assert ap.read(manual_control(1000, 0)).pitch is None  # ArduPilot streams none; a ground station's is not it


class FakeLink:
    """Answers PARAM_REQUEST_READ from a table; silence (LinkError) for the rest."""

    def __init__(self, params: dict[str, float]) -> None:
        self.params = params
        self.asked: list[str] = []

    async def read_param(self, name: str, timeout_s: float = 2.0, tries: int = 3) -> float:
        self.asked.append(name)
        if name not in self.params:
            raise RuntimeError(f"parameter {name}: no PARAM_VALUE")
        return self.params[name]


def test_the_dialects_read_the_map_then_its_channels() -> None:
    link = FakeLink({"RCMAP_PITCH": 6, "RCMAP_YAW": 4, "RC6_MIN": 1000, "RC6_MAX": 2000, "RC6_TRIM": 1500,
                     "RC6_REVERSED": 0, "RC6_DZ": 20})  # fmt: skip
    m = asyncio.run(dialect_for("ardupilot").stick_map(link))
    assert m.pitch == RcChannel(6, 1000, 2000, 1500, False, 20)
    assert "RC6_DZ" in link.asked and "RC2_DZ" not in link.asked
    assert m.yaw == RcChannel(4, 1100, 1900, 1500, False, 20) and "RC4_MIN" in m.unread  # not answered: defaults
    link = FakeLink({"RC_MAP_PITCH": 0, "RC_MAP_YAW": 0, "RC_CHAN_CNT": 0, "COM_RC_IN_MODE": 1})
    m = asyncio.run(dialect_for("px4").stick_map(link))
    assert m.pitch is None and not m.rc_in_use and m.manual_control and not m.unread
    assert not any(n.startswith("RC2_") for n in link.asked)
    assert 69 in dialect_for("px4").stick_messages and 69 not in dialect_for("ardupilot").stick_messages


def test_pilot_channels_default_to_the_autopilots_map() -> None:
    assert PilotSpec().pitch_channel is None and PilotSpec().yaw_channel is None
    assert PilotSpec(pitch_channel=3).pitch_channel == 3
    for bad in (0, 19, True, 2.0):
        with pytest.raises(SpecError, match=r"pilot\.pitch_channel"):
            PilotSpec(pitch_channel=bad)  # type: ignore[arg-type]


def test_stale_sticks_read_centred() -> None:
    """Sticks not heard of for STICKS_STALE_S [vehicle s]: no pitch, no yaw rate (a lost stream holds nothing)."""
    spec = FlightSpec(pilot=PilotSpec(mode="sticks"))
    c = Controller(spec, 0.5, level_thrust=False)
    st = PlaneState(t_s=10.0, lat_m=0.0, v_lat_m_s=0.0, up_m=1.0, v_up_m_s=0.0, along_m=0.0, v_along_m_s=0.0,
                    roll_rad=0.0, roll_rate_rad_s=0.0, pitch_rad=0.0, yaw_rad=0.3)  # fmt: skip
    c.sticks.pitch, c.sticks.yaw, c.sticks.t_s = 0.5, 0.0, 10.0 - STICKS_STALE_S + 0.01
    assert c.pitch_yaw(st, 0.02)[0] == pytest.approx(-math.radians(15.0) * 0.5)  # forward: nose down
    c.sticks.t_s = 10.0 - STICKS_STALE_S - 0.01
    assert c.pitch_yaw(st, 0.02) == (0.0, pytest.approx(0.3))


def test_stick_map_rejects_an_unknown_autopilot() -> None:
    with pytest.raises(RcCalibrationError, match="ardupilot or px4"):
        StickMap("inav", None, None)
