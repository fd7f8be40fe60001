"""``pvtol-mav serve`` soaked: many missions in one service process against the built-in SITL, the resident memory
read from the service's own status file after each, and the SITL killed and restarted between missions if asked.

    python -m benchmarks.serve_soak --missions 50                 # one SITL for all missions
    python -m benchmarks.serve_soak --missions 10 --restart-sitl  # a new SITL process (a reboot) before each

Missions are commanded over MQTT (an amqtt broker in this process), as a user would. The service is one
subprocess from start to end: a restart of it would show as a new pid in its status and is counted. RSS growth is
measured from the end of mission 1 (imports, first-flight caches and the broker connection are then in place) to
the end of the last.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import machine, markdown_table, median
from pvtol_mav.procs import free_port, start_child, start_sitl, stop_process

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 4.0
CONFIG = f"""[link]
time_scale = {SPEEDUP}
vehicle_clock = true
[mission]
hover_s = 3.0
step_m = 0.5
trajectory_s = 3.0
[readiness]
settle_s = 1.0
"""


def _sitl(port: int) -> subprocess.Popen[bytes]:
    return start_sitl(["--autopilot", "px4", "--connect", f"udpout://127.0.0.1:{port}", "--speedup", str(SPEEDUP),
                       "--boot-s", "0", "-q"],
                      cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip


def _status(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


async def _soak(missions: int, restart_sitl: bool, keep: Path | None = None) -> dict[str, Any]:
    import aiomqtt

    from pvtol_mav.telemetry.mqtt import EmbeddedBroker

    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        conf, status = Path(tmp) / "soak.toml", Path(tmp) / "status.json"
        conf.write_text(CONFIG)
        async with EmbeddedBroker() as broker:
            serve = start_child([sys.executable, "-m", "pvtol_mav", "serve", "--connect",
                                      f"udpin://127.0.0.1:{port}", "--autopilot", "px4", "--config", str(conf),
                                      "--status-file", str(status), "--log", str(keep or Path(tmp) / "logs"), "--mqtt",
                                      f"mqtt://127.0.0.1:{broker.port}", "--mqtt-id", "soak", "--quiet"],
                                     cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
            sitl = _sitl(port)
            rows: list[dict[str, Any]] = []
            pids: set[int] = set()
            t0 = time.monotonic()
            try:
                async with aiomqtt.Client("127.0.0.1", broker.port) as client:
                    for n in range(1, missions + 1):
                        if restart_sitl and n > 1:
                            stop_process(sitl, 10.0)
                            await _until(lambda: _status(status).get("service") == "link_lost", serve, 60)
                            sitl = _sitl(port)
                        # idle, and the vehicle disarmed (after a failsafe the autopilot lands it first)
                        await _until(lambda: _status(status).get("service") == "idle"
                                     and not _status(status).get("armed"), serve, 180)  # fmt: skip
                        t_m = time.monotonic()
                        for _ in range(10):  # a take-off refused (the vehicle not ready yet) is asked again
                            await client.publish("pvtol/soak/cmd", b'{"v":1,"cmd":"takeoff"}', qos=1)
                            try:
                                await _until(lambda n=n: _status(status).get("missions") == n, serve, 10)  # type: ignore[misc]
                                break
                            except TimeoutError:
                                continue
                        await _until(lambda n=n: _status(status).get("missions") == n  # type: ignore[misc]
                                     and _status(status).get("service") != "flying", serve, 180)  # fmt: skip
                        st = _status(status)
                        pids.add(int(st["pid"]))
                        last = st["last_mission"]
                        rows.append({"mission": n, "ok": last["ok"], "reason": last["reason"], "rss_mb": st["rss_mb"],
                                     "wall_s": time.monotonic() - t_m})  # fmt: skip
                        print(f"mission {n}: {'ok' if last['ok'] else 'FAILED ' + last['reason']}, "
                              f"RSS {st['rss_mb']:.1f} MB", flush=True)  # fmt: skip
            finally:
                stop_process(sitl, 10.0)
                stop_process(serve, 10.0)
    rss = [r["rss_mb"] for r in rows]
    return {
        "machine": machine(), "speedup": SPEEDUP, "missions": len(rows), "ok": sum(r["ok"] for r in rows),
        "service_processes": len(pids), "service_restarts": len(pids) - 1, "restart_sitl": restart_sitl,
        "rss_after_first_mb": rss[0] if rss else None, "rss_after_last_mb": rss[-1] if rss else None,
        "rss_growth_mb": (rss[-1] - rss[0]) if rss else None, "rss_max_mb": max(rss, default=None),
        "median_mission_wall_s": median([r["wall_s"] for r in rows]) if rows else None,
        "total_wall_s": time.monotonic() - t0, "failures": [r for r in rows if not r["ok"]],
    }  # fmt: skip


async def _until(cond: Any, serve: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if serve.poll() is not None:
            raise RuntimeError(f"the service exited ({serve.returncode})")
        if time.monotonic() > deadline:
            raise TimeoutError("timed out waiting on the service's status")
        await asyncio.sleep(0.1)


def run(missions: int = 50, restart_sitl: bool = False, keep: Path | None = None) -> dict[str, Any]:
    return asyncio.run(_soak(missions, restart_sitl, keep))


def table(res: dict[str, Any]) -> str:
    return markdown_table(
        ["missions", "ok", "service restarts", "SITL restarted", "RSS after 1st [MB]", "after last [MB]",
         "growth [MB]", "median mission wall [s]"],
        [[res["missions"], res["ok"], res["service_restarts"], "each mission" if res["restart_sitl"] else "no",
          f"{res['rss_after_first_mb']:.1f}", f"{res['rss_after_last_mb']:.1f}", f"{res['rss_growth_mb']:+.1f}",
          f"{res['median_mission_wall_s']:.1f}"]],
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--missions", type=int, default=50)
    ap.add_argument("--restart-sitl", action="store_true", help="kill and restart the SITL before each mission")
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--log", type=Path, metavar="DIR", help="keep the missions' logs and reports here")
    args = ap.parse_args()
    res = run(args.missions, args.restart_sitl, args.log)
    print(f"\n{res['machine']}, SITL speed-up {res['speedup']:g}\n\n" + table(res))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    sys.exit(0 if res["ok"] == res["missions"] and res["service_restarts"] == 0 else 1)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
