"""The ArduPilot flavour serves SERIAL0, SERIAL1 and SERIAL2 on TCP base + 0, + 2 and + 3 (5760, 5762, 5763), as
ArduPilot's SITL does: each a MAVLink channel with the autopilot's streams, whose commands are answered on it; the
clock starts when SERIAL0 has a connection. Each test its own base port (``--base-port``), never 5760."""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

import pytest

from pvtol_mav.procs import free_port
from sitl.runner import SitlConfig, ardupilot_urls
from tests.offboard.harness import config, fly_once
from tests.sitl.harness import observer, sitl_process, wait_for

pytestmark = pytest.mark.integration
MAV_CMD_REQUEST_MESSAGE = 512


def free_base() -> int:
    """A TCP port whose + 2 and + 3 are free too (SERIAL1 and SERIAL2)."""
    for _ in range(200):
        base = free_port(socket.SOCK_STREAM)
        if base + 3 > 65535:
            continue
        try:
            for k in (2, 3):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", base + k))
        except OSError:
            continue
        return base
    raise RuntimeError("no three free TCP ports")


def client(port: int) -> Any:
    deadline = time.monotonic() + 30
    while True:
        try:
            return observer(f"tcp:127.0.0.1:{port}")
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_ports_follow_ardupilots_base_port_and_instance() -> None:
    assert ardupilot_urls() == ("tcpin://127.0.0.1:5760", "tcpin://127.0.0.1:5762", "tcpin://127.0.0.1:5763")
    assert SitlConfig(autopilot="ardupilot").urls == ardupilot_urls(5760)
    assert SitlConfig(autopilot="ardupilot", instance=2).urls == ardupilot_urls(5780)
    assert SitlConfig(autopilot="ardupilot", base_port=6000, instance=2).urls == ardupilot_urls(6000)
    assert SitlConfig(autopilot="ardupilot", mavlink=("tcpin://127.0.0.1:7000",)).urls == ("tcpin://127.0.0.1:7000",)
    assert SitlConfig(autopilot="ardupilot").waits_for_serial0
    assert not SitlConfig(autopilot="ardupilot", mavlink=("tcpin://127.0.0.1:7000",)).waits_for_serial0
    assert SitlConfig(autopilot="px4", instance=3).urls == ("udpout://127.0.0.1:14540", "udpout://127.0.0.1:14550")
    with pytest.raises(ValueError, match="base port"):
        SitlConfig(autopilot="ardupilot", base_port=65534)


def test_serial1_and_serial2_wait_for_serial0() -> None:
    base = free_base()
    with sitl_process("--autopilot", "ardupilot", "--base-port", str(base)):
        gcs = client(base + 2)
        with pytest.raises(AssertionError):
            wait_for(gcs, "HEARTBEAT", 1.5)  # the clock stands: ArduPilot's "Waiting for connection"
        primary = client(base)
        assert wait_for(primary, "HEARTBEAT", 30.0).autopilot == 3
        assert wait_for(gcs, "HEARTBEAT", 30.0).autopilot == 3
        gcs.close()
        primary.close()


def test_a_ground_station_on_5762_and_5763_while_the_service_flies_on_5760() -> None:
    base = free_base()
    with sitl_process("--autopilot", "ardupilot", "--base-port", str(base), "--lockstep", "--speedup", "0",
                      "--lockstep-timeout", "2"):  # fmt: skip
        result: dict[str, Any] = {}
        short = {"hover_s": 2.0, "trajectory": "none", "takeoff_ramp_s": 2.0, "land_ramp_s": 2.0}
        cfg = config(f"tcp://127.0.0.1:{base}", "ardupilot", mission=short)

        def flight() -> None:
            result["report"] = fly_once(cfg)

        t = threading.Thread(target=flight, name="flight", daemon=True)
        t.start()
        serial1, serial2 = client(base + 2), client(base + 3)
        seen: dict[int, set[str]] = {base + 2: set(), base + 3: set()}
        acks: dict[int, list[Any]] = {base + 2: [], base + 3: []}
        asked = False
        deadline = time.monotonic() + 240
        while t.is_alive() and time.monotonic() < deadline:
            for port, conn in ((base + 2, serial1), (base + 3, serial2)):
                while (m := conn.recv_match(blocking=False)) is not None:
                    seen[port].add(m.get_type())
                    if m.get_type() == "COMMAND_ACK":
                        acks[port].append(m)
            if not asked and "HEARTBEAT" in seen[base + 2]:
                serial1.mav.heartbeat_send(6, 8, 0, 0, 0)  # a ground station
                serial1.mav.command_long_send(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
                asked = True
            time.sleep(0.01)
        t.join(timeout=5)
        report = result.get("report")
        assert report is not None and report.ok, report
        for port in (base + 2, base + 3):
            assert {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE"} <= seen[port], (port, seen[port])
        # the command from SERIAL1 is answered on SERIAL1 only, and so are the service's on SERIAL0
        assert [a.command for a in acks[base + 2]] == [MAV_CMD_REQUEST_MESSAGE] and acks[base + 2][0].result == 0
        assert "AUTOPILOT_VERSION" in seen[base + 2]
        assert acks[base + 3] == []
        serial1.close()
        serial2.close()
