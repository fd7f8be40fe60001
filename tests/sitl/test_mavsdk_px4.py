"""An independent client, MAVSDK 4.x, flies the PX4 flavour over UDP on loopback, as it would fly PX4's own SITL:
connect, telemetry, a parameter, arm, attitude setpoints, offboard, hover, roll, and the offboard-loss failsafe."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from pvtol_mav.procs import free_port
from tests.sitl.harness import observer, sitl_process, wait_for

pytestmark = pytest.mark.integration

SPEEDUP = 2.0
PX4_AUTO_LAND = (4 << 16) | (6 << 24)


async def _fly(port: int, record: dict[str, object]) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=10)
        assert system is not None
        tel, act, off, par = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), ParamAsync(system)
        hover = await par.get_param_float("MPC_THR_HOVER")
        record["hover"] = hover
        for _ in range(100):
            pv = await tel.position_velocity_ned()
            if not math.isnan(pv.position.down_m):
                break
            await asyncio.sleep(0.05)
        record["start_down_m"] = pv.position.down_m

        async def altitude_hold(target_up_m: float, seconds_sim: float, roll_deg: float = 0.0) -> list[tuple]:
            """A small P-D loop on thrust around hover, run by the client at 20 Hz of wall time."""
            samples = []
            t_end = time.monotonic() + seconds_sim / SPEEDUP
            while time.monotonic() < t_end:
                pv = await tel.position_velocity_ned()
                up, v_up = -pv.position.down_m, -pv.velocity.down_m_s
                thrust = hover * (1.0 + 0.25 * (target_up_m - up) - 0.35 * v_up)
                thrust = min(0.9, max(0.1, thrust)) / max(0.5, math.cos(math.radians(roll_deg)))
                await off.set_attitude(Attitude(roll_deg, 0.0, 0.0, thrust))
                samples.append((up, pv.velocity.north_m_s, pv.velocity.east_m_s))
                await asyncio.sleep(0.05)
            return samples

        await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
        await act.arm()
        await off.start()
        await altitude_hold(2.0, 10.0)  # climb and settle
        record["hold"] = await altitude_hold(2.0, 10.0)  # 10 s of simulated time, measured
        record["roll"] = await altitude_hold(2.0, 2.0, roll_deg=10.0)
        record["level"] = await altitude_hold(2.0, 3.0)
        # leaving the context destroys MAVSDK: its 20 Hz re-send stops with it, so setpoints stop


def test_mavsdk_flies_px4_flavour_and_offboard_loss_lands() -> None:
    port, obs_port = free_port(), free_port()
    obs = observer(f"udpin:127.0.0.1:{obs_port}")
    record: dict[str, object] = {}
    with sitl_process(
        "--connect", f"udpout://127.0.0.1:{port}", "--connect", f"udpout://127.0.0.1:{obs_port}",
        "--speedup", str(SPEEDUP), "--seed", "1", "--sensors", "gps",  # its estimate starts within 5 cm of the truth
    ):  # fmt: skip
        wait_for(obs, "HEARTBEAT", 10.0)
        asyncio.run(asyncio.wait_for(_fly(port, record), timeout=120))
        assert record["hover"] == pytest.approx(0.490, abs=0.01)  # the SIH quad: SIH_MASS g / (4 SIH_T_MAX)
        assert abs(record["start_down_m"]) < 0.05  # type: ignore[arg-type]
        ups = [s[0] for s in record["hold"]]  # type: ignore[union-attr]
        assert len(ups) > 50
        assert max(abs(u - 2.0) for u in ups) <= 0.2
        # rolling right (positive roll, FRD) accelerates a quad east, as a real one does
        roll = record["roll"]
        # east, not north: within 14 deg (the gps estimate's velocity carries its horizontal wander's rate, 0.08
        # m/s std; north alone once read 0.201 m/s against 1.41 east)
        assert roll[-1][2] > 0.5 and abs(roll[-1][1]) < 0.25 * roll[-1][2]  # type: ignore[index]
        # setpoints stopped: COM_OF_LOSS_T (1 s) later PX4 lands, then disarms
        hb = wait_for(obs, "HEARTBEAT", 10.0, lambda m: m.custom_mode == PX4_AUTO_LAND)
        assert hb.base_mode & 128
        wait_for(obs, "EXTENDED_SYS_STATE", 30.0, lambda m: m.landed_state == 1)
        wait_for(obs, "HEARTBEAT", 10.0, lambda m: not m.base_mode & 128)
