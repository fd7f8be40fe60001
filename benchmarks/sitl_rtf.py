"""Real-time factor of the built-in SITL: each plant headless (physics + inner loop + autopilot, no network) and
with MAVLink telemetry streaming to a client on loopback, in one run.

    python -m benchmarks.sitl_rtf [--seconds 10] [--autopilot px4|ardupilot]

A hovering vehicle under an offboard attitude setpoint at 500 Hz physics (ArduPilot: a GUIDED_NOGPS attitude
target climbing at 0.1 m/s, through its AC_PosControl vertical controller); the RTF is simulated time over wall
time, the median of three runs per case. Also the factor the paced clock achieves at ``--speedup 10`` with
MAVLink (goal: 10 within 15 %), a claim about the machine that the tests leave to this benchmark.
"""

from __future__ import annotations

import argparse
import socket
import threading
import time
from typing import Any

from pymavlink.dialects.v20 import common as mav_common

from benchmarks.common import machine, markdown_table, median
from sitl.geometry import quat_from_euler
from sitl.inner_loop import InnerSetpoint
from sitl.runner import Sitl, SitlConfig
from sitl.sensors import PRESETS


def _drain(sock: socket.socket, stop: threading.Event, counter: list[int]) -> None:
    sock.settimeout(0.2)
    while not stop.is_set():
        try:
            sock.recv(65535)
            counter[0] += 1
        except TimeoutError:
            continue
        except OSError:
            return


def rtf(plant: str, seconds: float, mavlink: bool, speedup: float = 0.0, autopilot: str = "px4") -> float:
    sock = None
    stop = threading.Event()
    received = [0]
    urls: tuple[str, ...] = ()
    if mavlink:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sock.bind(("127.0.0.1", 0))
        urls = (f"udpout://127.0.0.1:{sock.getsockname()[1]}",)
        threading.Thread(target=_drain, args=(sock, stop, received), daemon=True).start()
    sitl = Sitl(SitlConfig(plant=plant, mavlink=urls, speedup=speedup, sensors=PRESETS["mocap"], autopilot=autopilot))
    if mavlink:
        sitl.open()
    ap = sitl.autopilot
    ap.force_mode(ap.offboard_modes()[0], 0.0, "benchmark", sitl.plant.state)
    ap.arm(0.0, True, sitl.plant.state)
    q = quat_from_euler(0.0, 0.0, 0.0)
    ap.offboard_sp = InnerSetpoint(q, sitl.plant.hover_collective() * 1.02)
    # ArduPilot: thrust 0.52 is a 0.1 m/s climb rate (WPNAV_SPEED_UP 2.5 m/s)
    target = mav_common.MAVLink_set_attitude_target_message(0, ap.sysid, ap.compid, 7, list(q), 0, 0, 0, 0.52)  # type: ignore[attr-defined]
    n = round(seconds / sitl.dt_s)
    t0 = time.perf_counter()
    sitl._wall0, sitl._sim0 = time.monotonic(), sitl.t_s  # the pacing's origin, as Sitl.run sets it
    for k in range(n):
        ap.offboard_sp_t = sitl.t_s
        if autopilot == "ardupilot" and k % 10 == 0:
            ap.accept_attitude_target(target, sitl.plant.state, sitl.t_s)
        sitl.step()
        if mavlink:
            sitl.receive()
        if speedup > 0:
            sitl.pace()
    wall = time.perf_counter() - t0
    stop.set()
    sitl.close()
    if sock is not None:
        sock.close()
    return sitl.t_s / wall


def run(seconds: float = 10.0, repeats: int = 3, autopilot: str = "px4") -> dict[str, Any]:
    rows: dict[str, Any] = {"autopilot": autopilot}
    for plant in ("quad", "pvtol", "jsbsim"):
        for net in (False, True):
            rows[f"{plant}{'_mavlink' if net else '_headless'}"] = median(
                [rtf(plant, seconds, net, autopilot=autopilot) for _ in range(repeats)]
            )
    rows["quad_paced_10x"] = median(
        [rtf("quad", seconds, True, speedup=10.0, autopilot=autopilot) for _ in range(repeats)]
    )
    rows["machine"] = machine()
    rows["goal"] = "quad >= 50x headless, >= 20x with MAVLink; --speedup 10 paced to 10x within 15 %"
    rows["ok"] = rows["quad_headless"] >= 50 and rows["quad_mavlink"] >= 20 and abs(rows["quad_paced_10x"] - 10) <= 1.5
    return rows


def table(res: dict[str, Any]) -> str:
    return markdown_table(
        ["plant (500 Hz physics)", "real-time factor, headless", "with MAVLink telemetry"],
        [[p, f"{res[f'{p}_headless']:.0f}x", f"{res[f'{p}_mavlink']:.0f}x"] for p in ("quad", "pvtol", "jsbsim")],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4", help="the flavour (default px4)")
    args = ap.parse_args()
    res = run(args.seconds, autopilot=args.autopilot)
    print(table(res))
    print(f"\nquad at --speedup 10 with MAVLink: {res['quad_paced_10x']:.2f}x")
    print(f"\n{res['machine']}; goal: {res['goal']}")


if __name__ == "__main__":
    main()
