"""The service on a serial line (a pty bridged to the SITL at a baud rate's byte budget, the device vanishing and
coming back), and sharing the autopilot with a ground station (MAVLink commands and an RC switch routed to it)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from pvtol_mav.procs import free_port
from pvtol_mav.serve.daemon import Service
from tests.offboard.harness import ROOT
from tests.serve.serial_bridge import SerialBridge
from tests.serve.test_serve import SPEEDUP, hovering, serve_config, serving, sitl_on, until
from tests.sitl.harness import observer

pytestmark = pytest.mark.integration


def serial_config(path: Path, baud: int, **sections: dict[str, Any]) -> Any:
    cfg = serve_config(14540, **sections)  # a placeholder port: the link is the serial line below
    from dataclasses import replace

    return replace(cfg, link=replace(cfg.link, connect=f"serial://{path}:{baud}"))


@pytest.mark.parametrize("baud", [57600, 921600])
def test_missions_over_a_serial_line_within_its_byte_budget(tmp_path: Path, baud: int) -> None:
    """A mission at the baud rate's byte budget with nothing dropped; then the device vanishes (USB unplugged) and
    comes back, and the service reopens it by itself and flies again."""
    path = tmp_path / "ttyFC"
    dropped_in_flight: list[int] = []
    with SerialBridge(path, baud, SPEEDUP) as bridge, sitl_on(bridge.udp_port):
        # 3 s of vehicle time (1 s of wall time at 3x) of telemetry may be lost: a line this full drops frames when
        # the machine stalls the SITL for a moment (1 s of vehicle time failed once with both cores kept busy)
        svc = Service(serial_config(path, baud, serve={"reconnect_min_s": 0.1, "reconnect_max_s": 0.5},
                                    failsafe={"telemetry_timeout_s": 3.0}))  # fmt: skip

        async def body(svc: Service) -> None:
            await until(lambda: svc.state == "idle", "idle on the serial link")
            await asyncio.sleep(1.0)  # the service turns off what it does not use; until then the line overflows
            d0 = bridge.down.dropped
            assert svc.request_takeoff("the test") is None
            await until(lambda: len(svc.missions) == 1 and svc.state == "idle", "mission 1")
            dropped_in_flight.append(bridge.down.dropped - d0)
            if baud != 57600:
                return  # the device unplugged: once is enough
            bridge.unplug()
            await until(lambda: svc.link.state == "down" and svc.state == "link_lost", "the device gone")
            await asyncio.sleep(1.0)  # a few failed reopenings (backoff)
            bridge.plug()
            await until(lambda: svc.state == "idle", "idle again on the new device")
            await asyncio.sleep(1.0)  # what queued while the device was gone drains
            d0 = bridge.down.dropped
            assert svc.request_takeoff("the test") is None
            await until(lambda: len(svc.missions) == 2 and svc.state == "idle", "mission 2")
            dropped_in_flight.append(bridge.down.dropped - d0)

        asyncio.run(serving(svc, body))
        wall = time.monotonic() - bridge.t_open
    assert all(m.ok for m in svc.missions) and len(svc.missions) == (2 if baud == 57600 else 1), svc.missions
    assert svc.link.reconnects == (1 if baud == 57600 else 0)
    budget = baud / 10.0 * SPEEDUP * wall
    assert bridge.down.bytes <= budget and bridge.up.bytes <= budget
    # what the flights ask for fits the line: nothing lost, but for a hiccup of a loaded machine (< 1 %)
    assert all(d <= 0.01 * bridge.down.bytes for d in dropped_in_flight) and bridge.up.dropped == 0, dropped_in_flight
    if baud == 57600:
        # what the flight asks for uses most of 57600 baud, as the README says
        assert bridge.down.bytes / budget > 0.3


def test_bad_serial_device_is_one_clear_line(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "pvtol_mav", "fly", "--connect", "serial:///dev/ttyNOPE0:57600",
                          "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    lines = [ln for ln in (out.stdout + out.stderr).splitlines() if "cannot open" in ln]
    assert out.returncode != 0 and len(lines) == 1, out.stdout + out.stderr
    assert "serial:///dev/ttyNOPE0:57600" in lines[0] and "No such file or directory" in lines[0]


def test_ground_station_commands_and_rc_switch_are_routed_to_the_service() -> None:
    """A ground station on the autopilot's other link: MAV_CMD_MISSION_START / NAV_LAND addressed to component 191
    reach the service (routed by the autopilot) and are acknowledged back; an RC switch flies and lands."""
    port, gcs_port = free_port(), free_port()
    gcs = observer(f"udpin:127.0.0.1:{gcs_port}")
    gcs.mav.srcSystem, gcs.mav.srcComponent = 255, 190
    acks: list[Any] = []
    texts: list[str] = []

    def pump() -> None:
        while (m := gcs.recv_match(blocking=False)) is not None:
            if m.get_type() == "COMMAND_ACK" and m.get_srcComponent() == 191:
                acks.append(m)
            elif m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191:
                texts.append(m.text)

    async def ticking(cond: Any, what: str) -> None:
        t_hb = 0.0

        def check() -> bool:
            nonlocal t_hb
            pump()
            if time.monotonic() - t_hb > 0.5:
                t_hb = time.monotonic()
                gcs.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS: the autopilot learns the route back
            return bool(cond())

        await until(check, what)

    async def command(cmd: int) -> None:
        """As a ground station sends a command: again (confirmation + 1) every half second until its ACK."""
        n = len(acks)
        for confirmation in range(10):
            gcs.mav.command_long_send(1, 191, cmd, confirmation, 0, 0, 0, 0, 0, 0, 0)
            t = time.monotonic()
            while time.monotonic() - t < 0.5 and len(acks) == n:
                pump()
                await asyncio.sleep(0.02)
            if len(acks) > n:
                return
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def switch(us: int) -> None:
        gcs.mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 0, 0, us, 0)

    async def body(svc: Service) -> None:
        await ticking(lambda: svc.state == "idle", "idle")
        await command(300)
        await hovering(svc, 1)
        await command(300)  # while flying: refused, with the reason in a STATUSTEXT
        await ticking(lambda: bool(texts), "the refusal's reason")
        await command(21)
        await ticking(lambda: len(svc.missions) == 1 and svc.state == "idle", "mission 1 landed")
        switch(1000)
        await ticking(lambda: svc.state == "idle" and svc.flight is None and not svc.link.armed, "idle")
        await asyncio.sleep(0.5)
        switch(2000)
        await hovering(svc, 2)
        switch(1000)
        await ticking(lambda: len(svc.missions) == 2 and svc.state == "idle", "mission 2 landed on the switch")

    with sitl_on(port, "--connect", f"udpout://127.0.0.1:{gcs_port}"):
        svc = Service(serve_config(port, serve={"rc_channel": 7}))
        asyncio.run(serving(svc, body))
    gcs.close()
    assert [a.result for a in acks] == [0, 1, 0]
    assert all(a.target_system == 255 and a.target_component == 190 for a in acks)
    assert "is flying" in texts[0]
    assert all(m.landed and m.disarmed for m in svc.missions)
    assert any("landing on MAVLink command from 255/190" in n for n in svc.reports[0].notes)
    assert any("landing on RC switch (channel 7)" in n for n in svc.reports[1].notes)
