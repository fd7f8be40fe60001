"""A plain pymavlink client flies the ArduPilot flavour over TCP, as it would fly ArduCopter's SITL on port 5760:
EKF readiness, GUIDED_NOGPS, SET_ATTITUDE_TARGET with thrust as a climb rate, then as thrust (GUID_OPTIONS=8).

In lockstep: the clock stands still until the client's first setpoint, so the refusal to arm before the EKF has
converged does not race the connection, and every phase is measured in simulated time (time_boot_ms)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest

from pvtol_mav.procs import free_port
from tests.sitl.harness import observer, sitl_process, wait_for

pytestmark = pytest.mark.integration
WALL_BOUND_S = 120.0  # a bound for a hung SITL, not a measure: everything below waits on a condition


class Client:
    def __init__(self, url: str) -> None:
        deadline = time.monotonic() + 30
        while True:
            try:
                self.conn = observer(url)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.thrust_of: Callable[[float, float], float] | None = None
        self.t_ms = -1
        self.samples: list[tuple[float, float]] = []

    def answer(self, m: Any) -> None:
        """Lockstep: each new state frame is answered with one setpoint (level, type_mask 7)."""
        if m.get_type() != "LOCAL_POSITION_NED" or m.time_boot_ms <= self.t_ms:
            return
        self.t_ms = m.time_boot_ms
        up, v_up = -m.z, -m.vz
        self.samples.append((up, v_up))
        thrust = 0.5 if self.thrust_of is None else self.thrust_of(up, v_up)
        self.conn.mav.set_attitude_target_send(m.time_boot_ms, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, thrust)

    def wait(self, kind: str, cond: Callable[[Any], bool] = lambda m: True) -> Any:
        """The first ``kind`` satisfying ``cond``, answering frames meanwhile."""
        deadline = time.monotonic() + WALL_BOUND_S
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            self.answer(m)
            if m.get_type() == kind and cond(m):
                return m
        raise AssertionError(f"no {kind} within {WALL_BOUND_S}s")

    def command(self, cmd: int, *params: float) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)

    def fly(self, seconds_sim: float, thrust_of: Callable[[float, float], float]) -> list[tuple[float, float]]:
        """Answer frames with ``thrust_of(up, v_up)`` for ``seconds_sim`` of simulated time; (up, v_up) samples."""
        self.thrust_of = thrust_of
        self.wait("LOCAL_POSITION_NED")
        start, n0 = self.t_ms, len(self.samples)
        self.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms >= start + seconds_sim * 1000)
        return self.samples[n0:]


def test_pymavlink_flies_ardupilot_flavour_in_both_thrust_meanings() -> None:
    port = free_port(kind=1)  # SOCK_STREAM
    with sitl_process("--autopilot", "ardupilot", "--connect", f"tcpin://127.0.0.1:{port}",
                      "--lockstep", "--speedup", "4", "--boot-s", "4"):  # fmt: skip
        c = Client(f"tcp:127.0.0.1:{port}")
        hb = wait_for(c.conn, "HEARTBEAT", 30.0)
        assert hb.autopilot == 3 and hb.base_mode == 0x59
        # the clock waits for the first setpoint: t = 0, the EKF (ready at 4 s) has not converged
        assert c.command(400, 1).result != 0
        c.conn.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)  # starts the clock
        wait_for(c.conn, "EKF_STATUS_REPORT", WALL_BOUND_S, lambda m: m.flags == 0x33F)  # as ArduCopter: no AGL bit
        c.conn.mav.set_mode_send(1, 1, 20)  # GUIDED_NOGPS
        c.wait("HEARTBEAT", lambda m: m.custom_mode == 20)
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
        target = down[-1][0]
        c.thrust_of = lambda up, v: 0.5  # holds while the parameters are read and set
        c.conn.mav.param_request_read_send(1, 1, b"MOT_THST_HOVER", -1)
        hover = c.wait("PARAM_VALUE", lambda m: m.param_id == "MOT_THST_HOVER").param_value

        def thrust(up: float, v: float) -> float:
            return max(0.05, min(0.9, hover * (1.0 + 0.3 * (target - up) - 0.4 * v)))

        c.thrust_of = thrust  # from the frame after GUID_OPTIONS changes, the same loop in the new meaning
        c.conn.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8, 6)
        c.wait("PARAM_VALUE", lambda m: m.param_id == "GUID_OPTIONS" and m.param_value == 8)
        c.fly(4.0, thrust)
        held = c.fly(10.0, thrust)
        assert max(abs(u - target) for u, _ in held) <= 0.2
        # LAND: down at LAND_SPEED, then ArduPilot disarms on touchdown
        c.conn.mav.set_mode_send(1, 1, 9)
        c.wait("HEARTBEAT", lambda m: m.base_mode == 0x59 and m.custom_mode == 9)
