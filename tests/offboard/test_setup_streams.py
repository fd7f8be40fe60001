"""What the set-up turns off of the autopilot's own streams (``control.unused_streams``)."""

from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mav

from pvtol_mav.config import load_config
from pvtol_mav.link.dialects import dialect_for
from pvtol_mav.offboard.setup import quiet_unused_streams, streams_to_turn_off, turn_off
from tests.offboard.fakes import MemoryPx4


def test_auto_turns_off_what_px4_streams_unasked_and_keeps_ardupilots() -> None:
    px4, ardupilot = dialect_for("px4"), dialect_for("ardupilot")
    assert load_config(None, {}).flight.control.unused_streams == "auto"  # the default
    off = streams_to_turn_off("auto", px4)
    # what PX4 v1.15 SIH streams on its offboard port from boot and no flight reads
    assert {"HIGHRES_IMU", "ODOMETRY", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "ALTITUDE"} <= set(off.values())
    assert streams_to_turn_off("auto", ardupilot) == {}  # ArduPilot streams next to nothing unasked
    assert streams_to_turn_off("keep", px4) == {}
    assert set(streams_to_turn_off("off", ardupilot).values()) == {
        "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "VFR_HUD", "BATTERY_STATUS", "HOME_POSITION"}  # fmt: skip
    # nothing the flights read is among them
    read = {"LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE", "SYS_STATUS", "ESTIMATOR_STATUS", "HEARTBEAT",
            "RC_CHANNELS", "MANUAL_CONTROL", "TIMESYNC", "ATTITUDE_TARGET", "SYSTEM_TIME"}  # fmt: skip
    assert not read & set(off.values())


def test_the_unused_streams_are_asked_off_twice_each_without_a_wait() -> None:
    link = MemoryPx4()
    unused = streams_to_turn_off("auto", dialect_for("px4"))

    async def run() -> None:
        turn_off(link, unused)  # returns at once: nothing awaited

    asyncio.run(run())
    asked = [(int(m.param1), m.param2) for m in link.sent
             if m.get_type() == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL]  # fmt: skip
    assert sorted(asked) == sorted([(m, -1.0) for m in unused] * 2)


def test_quieting_a_slow_line_waits_for_each_answer_and_says_what_failed() -> None:
    async def run() -> tuple[int, list[str]]:
        link = MemoryPx4()
        failed = await quiet_unused_streams(link, slow=True)
        return len(link.commands()), failed

    sent, failed = asyncio.run(run())
    assert sent == 6 and failed == []  # the five unused and ATTITUDE_TARGET, each answered once
