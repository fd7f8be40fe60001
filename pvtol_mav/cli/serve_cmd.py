"""``pvtol-mav serve`` (the companion-computer daemon) and ``pvtol-mav health`` (its health check)."""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import time
from pathlib import Path
from typing import Any

from pvtol_mav.cli.fly_cmd import _common, _mqtt, _overrides, add_link_options
from pvtol_mav.config import Config, load_config


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser("serve", help="the long-running service: keep the link, fly a mission on each take-off command",
                       description="The companion computer's service: keep the autopilot link up, fly the mission "
                       "on each take-off command (MQTT, an RC switch), land on command or failsafe, and serve "
                       "again; a report per mission under --log. Stops on SIGINT/SIGTERM, landing first.")  # fmt: skip
    add_link_options(s)
    s.add_argument("--status-file", type=Path, metavar="FILE.json",
                   help="for `pvtol-mav health`, rewritten each second (default: none)")  # fmt: skip
    s.add_argument("--missions", type=int, metavar="N", help="exit after N missions (default: serve until stopped)")
    s.add_argument(
        "--rc-channel", type=int, metavar="CH",
        help="an RC switch (5..18) that takes off (high), lands (low) (default: none)",
    )
    _common(s)
    s.set_defaults(func=run_serve)
    h = sub.add_parser("health", help="exit 0 if a running `serve` has a live autopilot link (for Docker, systemd)",
                       description="Read a running serve's status file: exit 0 and say why when it is healthy "
                       "(fresh, its process alive, its autopilot link and MQTT up), 1 otherwise.")  # fmt: skip
    h.add_argument("--status-file", type=Path, required=True, metavar="FILE.json",
                   help="the file serve --status-file writes (required)")  # fmt: skip
    h.add_argument("--max-age", type=float, default=5.0, help="seconds since the service last wrote it (default 5)")
    h.add_argument("--allow-link-lost", action="store_true", help="healthy while the process runs, link or not")
    h.add_argument("--allow-mqtt-down", action="store_true", help="healthy while the MQTT broker is unreachable")
    h.set_defaults(func=run_health)


def serve_config(args: argparse.Namespace) -> Config:
    overrides: dict[str, dict[str, Any]] = _overrides(args)
    serve: dict[str, Any] = {}
    if args.status_file:
        serve["status_file"] = str(args.status_file)
    if args.missions is not None:
        serve["max_missions"] = args.missions
    if args.rc_channel is not None:
        serve["rc_channel"] = args.rc_channel
    if serve:
        overrides["serve"] = serve
    return load_config(args.config, overrides)


def run_serve(args: argparse.Namespace) -> int:
    from pvtol_mav.logs import log_directory
    from pvtol_mav.serve.daemon import Service

    if args.report:
        raise ValueError("serve writes one report per mission under --log DIR; --report is for fly")
    cfg = serve_config(args)
    if args.log is not None:
        args.log = log_directory(args.log)
    print(f"pvtol-mav serve: {cfg.link.connect} ({cfg.link.autopilot}), component {cfg.link.compid}", flush=True)

    def say(line: str) -> None:
        if not args.quiet:
            print(f"  {time.strftime('%H:%M:%S')} {line}", flush=True)

    async def main() -> int:
        mqtt = _mqtt(args)
        if mqtt is not None and mqtt.url == "embedded":
            from pvtol_mav.telemetry.mqtt import EmbeddedBroker

            async with EmbeddedBroker() as broker:
                say(f"embedded MQTT broker on mqtt://127.0.0.1:{broker.port}")
                return await Service(cfg, log_dir=args.log, mqtt=mqtt, embedded_port=broker.port, say=say).run()
        return await Service(cfg, log_dir=args.log, mqtt=mqtt, say=say).run()

    return asyncio.run(main())


def _pid_alive(pid: Any) -> bool:
    """Whether process ``pid`` runs (in this PID namespace: the health check runs beside the service)."""
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # it runs, as another user
    return True


def health(status_file: Path, max_age_s: float, allow_link_lost: bool = False,
           allow_mqtt_down: bool = False) -> tuple[bool, str]:  # fmt: skip
    """The truth about a `serve`, from its status file: unhealthy when the file is stale or not the service's,
    when the process that wrote it is gone, when it is stopping, when its autopilot link or (if it has one) its
    MQTT connection is down. The line says why, and how often the MQTT task was restarted."""
    try:
        st = json.loads(status_file.read_text())
        t_wall = float(st.get("t_wall", 0.0))
    except (OSError, ValueError, TypeError, AttributeError) as exc:
        return False, f"no status from the service ({status_file}: {exc})"
    if "pid" in st and not _pid_alive(st["pid"]):  # the surer word first: a stale file may be a busy service
        return False, f"the service (pid {st['pid']}) is not running"
    age = time.time() - t_wall
    if not age <= max_age_s:
        return False, f"the service has not written its status for {age:.0f} s"
    if st.get("service") in ("stopping", "stopped"):
        return False, f"the service is {st.get('service')}"
    if st.get("link") != "up" and not allow_link_lost:
        return False, f"autopilot link {st.get('link')}: {st.get('link_reason')}"
    mqtt = st.get("mqtt")
    said = ""
    if isinstance(mqtt, dict):
        restarts = mqtt.get("task_restarts", 0)
        restarted = f" ({restarts} task restart(s))" if restarts else ""
        if mqtt.get("state") != "up" and not allow_mqtt_down:
            return False, f"MQTT {mqtt.get('state')}: {mqtt.get('reason')}{restarted}"
        said = f", MQTT {mqtt.get('state')}{restarted}"
    return True, f"{st.get('service')}, link {st.get('link')}, {st.get('missions')} mission(s){said}"


def run_health(args: argparse.Namespace) -> int:
    ok, line = health(args.status_file, args.max_age, args.allow_link_lost, args.allow_mqtt_down)
    print(("healthy: " if ok else "unhealthy: ") + line)
    return 0 if ok else 1


__all__ = ["register"]
