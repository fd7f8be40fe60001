"""A plain pymavlink client flies the ArduPilot flavour over TCP, as it would fly ArduCopter's SITL on port 5760:
EKF readiness, GUIDED_NOGPS, SET_ATTITUDE_TARGET with thrust as a climb rate, then as thrust (GUID_OPTIONS=8)."""

from __future__ import annotations

import time
from typing import Any

import pytest

from tests.sitl.harness import free_port, observer, sitl_process, wait_for

pytestmark = pytest.mark.integration
SPEEDUP = 4.0


class Client:
    def __init__(self, url: str) -> None:
        deadline = time.monotonic() + 10
        while True:
            try:
                self.conn = observer(url)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.pos: Any = None
        self.ap: Any = None

    def pump(self) -> None:
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if m.get_type() == "LOCAL_POSITION_NED":
                self.pos = m
            elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.ap = m

    def command(self, cmd: int, *params: float) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        return wait_for(self.conn, "COMMAND_ACK", 5.0, lambda m: m.command == cmd)

    def fly(self, seconds_sim: float, thrust_of: Any) -> list[tuple[float, float]]:
        """Stream SET_ATTITUDE_TARGET (level, type_mask 7) at 25 Hz wall; (up, v_up) samples."""
        out = []
        end = time.monotonic() + seconds_sim / SPEEDUP
        while time.monotonic() < end:
            self.pump()
            if self.pos is not None:
                up, v_up = -self.pos.z, -self.pos.vz
                out.append((up, v_up))
                self.conn.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, thrust_of(up, v_up))
            time.sleep(0.04)
        return out


def test_pymavlink_flies_ardupilot_flavour_in_both_thrust_meanings() -> None:
    port = free_port(kind=1)  # SOCK_STREAM
    with sitl_process("--autopilot", "ardupilot", "--mavlink", f"tcpin://127.0.0.1:{port}",
                      "--speedup", str(SPEEDUP), "--ekf-ready", "12"):  # fmt: skip
        c = Client(f"tcp:127.0.0.1:{port}")
        hb = wait_for(c.conn, "HEARTBEAT", 10.0)
        assert hb.autopilot == 3 and hb.base_mode == 0x59
        assert c.command(400, 1).result != 0  # EKF not ready (12 s of sim time, 3 s wall: room for a slow connect)
        wait_for(c.conn, "EKF_STATUS_REPORT", 10.0, lambda m: m.flags == 0x33F)  # as ArduCopter: no AGL bit
        c.conn.mav.set_mode_send(1, 1, 20)  # GUIDED_NOGPS
        wait_for(c.conn, "HEARTBEAT", 5.0, lambda m: m.custom_mode == 20)
        assert c.command(400, 1).result == 0
        # climb-rate meaning: 0.7 climbs at (0.7 - 0.5) * 2 * WPNAV_SPEED_UP = 1 m/s
        climb = c.fly(6.0, lambda up, v: 0.7)
        assert climb[-1][1] == pytest.approx(1.0, abs=0.15)
        c.fly(3.0, lambda up, v: 0.5)
        hold = c.fly(10.0, lambda up, v: 0.5)
        assert max(u for u, _ in hold) - min(u for u, _ in hold) <= 0.4
        assert all(abs(v) < 0.15 for _, v in hold)
        down = c.fly(2.0, lambda up, v: 0.3)
        assert down[-1][1] == pytest.approx(-0.6, abs=0.15)
        # thrust meaning (GUID_OPTIONS bit 3): the client closes its own altitude loop around MOT_THST_HOVER
        c.conn.mav.param_request_read_send(1, 1, b"MOT_THST_HOVER", -1)
        hover = wait_for(c.conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == "MOT_THST_HOVER").param_value
        c.conn.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8, 6)
        wait_for(c.conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == "GUID_OPTIONS" and m.param_value == 8)
        target = hold[-1][0]

        def thrust(up: float, v: float) -> float:
            return max(0.05, min(0.9, hover * (1.0 + 0.3 * (target - up) - 0.4 * v)))

        c.fly(4.0, thrust)
        held = c.fly(10.0, thrust)
        assert max(abs(u - target) for u, _ in held) <= 0.2
        # LAND: down at LAND_SPEED, then ArduPilot disarms on touchdown
        c.conn.mav.set_mode_send(1, 1, 9)
        wait_for(c.conn, "HEARTBEAT", 60.0, lambda m: m.base_mode == 0x59 and m.custom_mode == 9)
