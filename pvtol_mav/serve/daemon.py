"""``pvtol-mav serve``: the offboard component as a companion-computer daemon.

It keeps one link to the autopilot for its whole life (:class:`~pvtol_mav.link.resilient.ResilientLink`: reopened
with backoff when the device fails), streams nothing while idle, and flies one mission per command — an MQTT
``takeoff``, a MAVLink ``MAV_CMD_MISSION_START`` addressed to its component, or an RC switch (``triggers.py``) —
then goes back to idle after touchdown and disarm, ready for the next. Each mission gets a directory of its own
under the log directory, numbered on from the last one there (``mission-0001``: ``flight.csv``, ``flight.tlog``,
``report.json``, whose times say when it flew). The
service's state (``starting``, ``link_lost``, ``idle``, ``flying``, ``stopping``) is retained on MQTT (the
``status`` topic's ``service`` field), written to a status file for the health check, and told to systemd.

Nothing here is on the control path: the flight's tick runs in the link's receive callback as in ``fly``; the
disk (status file, reports) is written from worker threads; MQTT is the telemetry's own task.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from pvtol_mav.config import Config
from pvtol_mav.link.connection import LinkError
from pvtol_mav.link.resilient import LinkState, ResilientLink
from pvtol_mav.link.signing import load_signing_key
from pvtol_mav.link.urls import parse_url
from pvtol_mav.logs import FlightLog
from pvtol_mav.offboard.clock import FlightClock
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.setup import SLOW_LINE_BAUD, quiet_unused_streams
from pvtol_mav.runner import SIGNAL_SAYS, add_edges, command_flight, make_flight
from pvtol_mav.serve.systemd import Notifier
from pvtol_mav.serve.triggers import MavlinkTriggers
from pvtol_mav.telemetry.mqtt import MqttSpec, MqttTelemetry, broker_address
from pvtol_mav.telemetry.schema import Command

log = logging.getLogger(__name__)


class ServiceState(StrEnum):
    STARTING = "starting"
    IDLE = "idle"  # the link up, no mission: a take-off is taken
    LINK_LOST = "link_lost"
    FLYING = "flying"
    STOPPING = "stopping"
    STOPPED = "stopped"


@dataclass
class MissionRecord:
    number: int
    source: str
    directory: str | None
    ok: bool = False
    reason: str = ""
    landed: bool = False
    disarmed: bool = False
    vehicle_s: float = 0.0


def rss_mb() -> float:
    """This process's resident set (Linux /proc; NaN elsewhere)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return float("nan")
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class Service:
    def __init__(
        self,
        config: Config,
        *,
        log_dir: Path | None = None,
        mqtt: MqttSpec | None = None,
        embedded_port: int | None = None,
        say: Callable[[str], None] | None = None,
        notifier: Notifier | None = None,
    ) -> None:
        self.config = config
        self.spec = config.serve
        self.log_dir = log_dir
        self.say = say or (lambda line: None)
        self.notifier = notifier or Notifier()
        k = config.link.time_scale
        key = load_signing_key(config.link.signing_key) if config.link.signing_key else None
        self.link = ResilientLink(
            parse_url(config.link.connect), sysid=config.link.sysid, compid=config.link.compid, signing_key=key,
            silence_s=FlightClock(k, config.link.vehicle_clock, lambda: 0.0).silence_s(self.spec.link_silence_s),
            backoff_s=(self.spec.reconnect_min_s, self.spec.reconnect_max_s),
        )  # fmt: skip
        self.telemetry: MqttTelemetry | None = None
        if mqtt is not None:
            fs = config.flight.failsafe
            self.telemetry = MqttTelemetry(mqtt, broker_address(mqtt.url, embedded_port),
                                           fence_lateral_m=fs.fence_lateral_m, fence_alt_m=fs.fence_alt_m)  # fmt: skip
        self.state = ServiceState.STARTING
        self.flight: Flight | None = None
        self.missions: list[MissionRecord] = []
        self.reports: list[Report] = []
        self._go: asyncio.Event | None = None
        self._go_source = ""
        self._stop_requested = False
        self._t_start = time.monotonic()
        self._disk_error = ""
        self._tasks: list[asyncio.Task[Any]] = []
        self._first_number = _next_mission_number(log_dir)

    # ---- what is asked of the service -----------------------------------------------------------------------
    def request_takeoff(self, source: str) -> str | None:
        """Start a mission; None when accepted, else the reason it is refused."""
        if self._go is None:
            return "the service is not running"
        if self._stop_requested:
            return "the service is stopping"
        if self.flight is not None:
            return f"mission {len(self.missions)} is flying (phase {self.flight.phase})"
        if self._go.is_set():
            return "a take-off is already starting"
        if self.link.state is not LinkState.UP:
            return f"no link to the autopilot ({self.link.reason})"
        if self.link.armed:
            return "the vehicle is armed: it is flying, or landing, under someone else"
        self._go_source = source
        self._go.set()
        return None

    def request_land(self, source: str) -> str | None:
        f = self.flight
        if f is None:
            return "no mission is flying"
        if f.streaming.armed_flight:
            f.request_land(f"on {source}")
            return None
        return f"the mission is not in the air (phase {f.phase})"

    def on_command(self, cmd: Command) -> str | None:
        """An MQTT command."""
        if cmd.cmd == "takeoff":
            return self.request_takeoff("an MQTT command")
        if self.flight is None:
            return "no mission is flying"
        return command_flight(self.flight, cmd)

    def on_signal(self) -> None:
        """Stop: idle, at once; before arming, the mission ends without arming; in the air, land, then stop (again:
        the autopilot's hold)."""
        self._stop_requested = True
        if self.flight is None:
            log.warning("signal: stopping")
            self.stop()
            return
        log.warning("%s; then the service stops", SIGNAL_SAYS[self.flight.request_stop("on a signal")])

    def stop(self) -> None:
        self._stop_requested = True
        if self._go is not None:
            self._go.set()

    # ---- state ----------------------------------------------------------------------------------------------
    def _set_state(self, state: ServiceState, why: str = "") -> None:
        if state == self.state:
            return
        self.state = state
        line = f"service {state}" + (f": {why}" if why else "")
        log.info("%s", line)
        self.say(line)
        self.notifier.notify(STATUS=line)
        if self.telemetry is not None:
            self.telemetry.event("service", line)
        self._publish_status()

    def _on_link(self, state: str, reason: str) -> None:
        if state in (LinkState.SILENT, LinkState.UP):
            self.link.heartbeat()  # at once: the autopilot learns the route to this component from it
        if self.telemetry is not None:
            self.telemetry.status(connected=state is LinkState.UP, link=state)
        if self.flight is None and self.state in (ServiceState.STARTING, ServiceState.IDLE, ServiceState.LINK_LOST):
            self._set_state(ServiceState.IDLE if state is LinkState.UP else ServiceState.LINK_LOST, reason)
        elif self.flight is not None:
            self.say(f"link {state} in flight: {reason}")
            if self.telemetry is not None:
                self.telemetry.event("link", f"{state}: {reason}")

    def status(self) -> dict[str, Any]:
        last = self.missions[-1] if self.missions else None
        return {
            "service": self.state, "link": self.link.state, "link_reason": self.link.reason, "armed": self.link.armed,
            "missions": len(self.missions), "missions_ok": sum(m.ok for m in self.missions),
            "last_mission": dataclasses.asdict(last) if last else None,
            "phase": self.flight.phase if self.flight is not None else None,
            "autopilot_reboots": self.link.reboots, "link_reopens": self.link.reconnects,
            "rss_mb": round(rss_mb(), 2), "pid": os.getpid(), "uptime_s": round(time.monotonic() - self._t_start, 1),
            "t_wall": time.time(), "mqtt": self.telemetry.health() if self.telemetry is not None else None,
        }  # fmt: skip

    def _publish_status(self) -> None:
        if self.telemetry is not None:
            st = self.status()
            self.telemetry.status(service=st["service"], missions=st["missions"], missions_ok=st["missions_ok"],
                                  link=st["link"])  # fmt: skip

    async def _status_loop(self) -> None:
        path = Path(self.spec.status_file) if self.spec.status_file else None
        said = False
        while True:
            if self.flight is None:  # in flight the flight's own status updates go out
                self._publish_status()
            if path is not None:
                text = json.dumps(self.status())
                try:
                    await asyncio.to_thread(_write_atomic, path, text)
                except OSError as exc:
                    if not said:
                        said = True
                        log.error("status file %s: %s", path, exc)
            await asyncio.sleep(1.0)

    async def _on_link_up(self, triggers: MavlinkTriggers) -> None:
        """Each time the link comes up (a reboot forgets what was asked): the RC switch's stream, and on a slow
        serial line nothing the flights do not use."""
        was_up, missions = False, 0
        while True:
            up = self.link.state is LinkState.UP
            if self.flight is None and up and (not was_up or missions != len(self.missions)):
                missions = len(self.missions)  # after a mission too: the flight's rates are not needed idle
                try:
                    baud = self.link.serial_baud
                    if baud is not None and baud <= SLOW_LINE_BAUD:
                        for problem in await quiet_unused_streams(self.link, idle=True):
                            log.info("stream not set: %s", problem)
                    if not was_up:
                        await triggers.on_link_up()
                except LinkError as exc:
                    log.warning("link set-up: %s; again on the next link-up", exc)
            was_up = up
            await asyncio.sleep(0.2)

    async def _heartbeats(self) -> None:
        while True:
            self.link.heartbeat()
            await asyncio.sleep(1.0)

    async def _watchdog(self) -> None:
        assert self.notifier.watchdog_s is not None
        while True:
            self.notifier.notify(WATCHDOG=1)
            await asyncio.sleep(self.notifier.watchdog_s / 3)

    # ---- the service ----------------------------------------------------------------------------------------
    async def run(self) -> int:
        """Serve until stopped (a signal, ``stop()``, or ``max_missions``); 0, or 1 if the last mission failed."""
        loop = asyncio.get_running_loop()
        self._go = asyncio.Event()
        self.link.on_state(self._on_link)
        await self.link.open()
        self._spawn(self._heartbeats(), "heartbeats")
        self._spawn(self._status_loop(), "status")
        if self.notifier.watchdog_s:
            self._spawn(self._watchdog(), "watchdog")
        if self.telemetry is not None:
            self._spawn(self.telemetry.run(self.on_command), "mqtt")
        triggers = MavlinkTriggers(self.link, self.spec, self.request_takeoff, self.request_land,
                                   sysid=self.config.link.sysid, compid=self.config.link.compid)  # fmt: skip
        unsubscribe = self.link.subscribe(triggers.on_message)
        self._spawn(self._on_link_up(triggers), "link-up")
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.on_signal)
        self.notifier.notify(READY=1, STATUS="serving: waiting for the autopilot")
        if self.link.state is not LinkState.UP:
            self._set_state(ServiceState.LINK_LOST, self.link.reason)
        else:
            self._set_state(ServiceState.IDLE)
        try:
            while not self._stop_requested:
                await self._go.wait()
                self._go.clear()
                if self._stop_requested:
                    break
                await self._mission(self._go_source)
                if self.spec.max_missions and len(self.missions) >= self.spec.max_missions:
                    break
        finally:
            self._set_state(ServiceState.STOPPING)
            self.notifier.notify(STOPPING=1)
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
            unsubscribe()
            if self.telemetry is not None:
                self.telemetry.status(online=False, service=ServiceState.STOPPED)
                await asyncio.sleep(0.2)  # let the sender publish the final status if the broker is there
            for t in self._tasks:
                t.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            if self.spec.status_file:
                with contextlib.suppress(OSError):
                    _write_atomic(Path(self.spec.status_file), json.dumps(self.status()))
            self.link.close()
        return 0 if not self.missions or self.missions[-1].ok else 1

    def _spawn(self, coro: Any, name: str) -> None:
        self._tasks.append(asyncio.get_running_loop().create_task(coro, name=name))

    def _mission_log(self, number: int) -> tuple[FlightLog | None, Path | None]:
        if self.log_dir is None:
            return None, None
        directory = self.log_dir / f"mission-{number:04d}"
        try:
            flog = FlightLog(directory)
            self.link.set_tlog(flog.tlog_path)
        except OSError as exc:
            if not self._disk_error:  # said once for the service: each report still says so
                self._disk_error = f"log directory {directory}: {exc.strerror or exc}"
                log.error("%s; missions fly without logs", self._disk_error)
                if self.telemetry is not None:
                    self.telemetry.event("log_error", self._disk_error)
            return None, None
        return flog, directory

    async def _mission(self, source: str) -> None:
        number = self._first_number + len(self.missions)
        flog, directory = self._mission_log(number)
        rec = MissionRecord(number, source, str(directory) if directory else None)
        started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.missions.append(rec)
        spec = self.config.flight
        spec = dataclasses.replace(spec, mission=dataclasses.replace(spec.mission, autostart=True))
        flight = make_flight(self.link, self.config, spec, flog, self.telemetry, heartbeats=False, arm=True)
        mqtt_before = dict(self.telemetry.counters) if self.telemetry is not None else {}
        self.flight = flight
        self._set_state(ServiceState.FLYING, f"mission {number} on {source}")
        try:
            report = await flight.run()
        finally:
            self.flight = None
            self.link.set_tlog(None)
            if flog is not None:
                await asyncio.to_thread(flog.close)
        report.notes.insert(0, f"mission {number} on {source}, started {started}")
        add_edges(report, flog, self.telemetry, mqtt_before)
        if flog is None and self._disk_error:
            report.notes.append(f"no log: {self._disk_error}")
        rec.ok, rec.reason, rec.landed, rec.disarmed = report.ok, report.reason, report.landed, report.disarmed
        rec.vehicle_s = max(report.phase_times_s.values(), default=0.0)
        self.reports.append(report)
        if directory is not None:
            try:
                await asyncio.to_thread((directory / "report.json").write_text, report.to_json())
            except OSError as exc:
                log.error("mission %d report not written: %s", number, exc)
        self.say(f"mission {number}: {'OK' if report.ok else 'FAILED: ' + report.reason}")
        if self.telemetry is not None:
            self.telemetry.event("mission", f"{number} {'ok' if report.ok else 'failed: ' + report.reason}")
        after = ServiceState.IDLE if self.link.state is LinkState.UP else ServiceState.LINK_LOST
        self._set_state(after, f"after mission {number}")


def _next_mission_number(log_dir: Path | None) -> int:
    """Missions are numbered on from the highest already in the log directory (a restarted service overwrites
    nothing); a directory made for a mission that has no report yet is used again."""
    if log_dir is None or not log_dir.is_dir():
        return 1
    done = [int(p.name[8:12]) for p in log_dir.glob("mission-[0-9][0-9][0-9][0-9]") if (p / "report.json").exists()]
    return max(done, default=0) + 1


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
