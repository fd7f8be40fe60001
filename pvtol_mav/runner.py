"""Running one flight from a configuration: link, tlog and CSV, signals, the report file."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from pvtol_mav.config import Config
from pvtol_mav.link.connection import LinkBase, MavlinkConnection
from pvtol_mav.link.signing import load_signing_key
from pvtol_mav.link.urls import parse_url
from pvtol_mav.logs import FlightLog
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.lockstep import frame_gate
from pvtol_mav.offboard.report import Report
from pvtol_mav.offboard.spec import FlightSpec
from pvtol_mav.offboard.states import LANDING, Phase, Streaming
from pvtol_mav.telemetry.mqtt import EmbeddedBroker, MqttSpec, MqttTelemetry, broker_address
from pvtol_mav.telemetry.schema import Command

log = logging.getLogger(__name__)


# what a signal did (``Flight.request_stop``), as ``fly`` and ``serve`` say it
SIGNAL_SAYS = {
    "stop": "signal: the flight ends before arming",
    "land": "signal: landing, then disarming (again: hand over to the autopilot's hold)",
    "hold": "second signal: the autopilot's hold mode",
}


def command_flight(flight: Flight, cmd: Command) -> str | None:
    """An MQTT command other than ``takeoff`` for a flight under way: None when taken, else the reason."""
    if cmd.cmd == "land":
        if flight.streaming is Streaming.SPOOL:  # armed, not yet off the ground: stop there and disarm
            flight.request_land("on an MQTT command")
        elif flight.streaming is not Streaming.LAW:  # before arming: the flight ends, nothing arms
            if flight.has_ended():
                return f"the flight has ended (phase {flight.phase})"
            flight.request_stop("on an MQTT land")
        elif flight.phase not in LANDING:  # already landing: obeyed, nothing planned (or noted) again
            flight.request_land("on an MQTT command")
        return None
    if cmd.cmd in ("hold", "abort"):
        if flight.streaming is Streaming.OFF and flight.has_ended():
            return f"the flight has ended (phase {flight.phase})"
        flight.abort_to_hold()
        return None
    return flight.set_target(cmd.lateral_m, cmd.altitude_m)


def make_flight(link: LinkBase, config: Config, spec: FlightSpec, flog: FlightLog | None,
                telemetry: MqttTelemetry | None, **options: Any) -> Flight:  # fmt: skip
    """The one wiring of a flight, for ``fly``, ``demo`` and each of ``serve``'s missions: the configured
    autopilot, the CSV log's sink, the MQTT observer; ``options`` are ``Flight``'s."""
    return Flight(link, spec, autopilot=config.link.autopilot, sink=flog.row if flog else None, observer=telemetry,
                  **options)  # fmt: skip


def add_edges(report: Report, flog: FlightLog | None, telemetry: MqttTelemetry | None,
              mqtt_before: dict[str, int]) -> None:  # fmt: skip
    """What the edges add to a flight's report: this flight's share of the MQTT counts (commands by outcome among
    them: those since ``mqtt_before``) and what went wrong with the logs."""
    if telemetry is not None:
        report.counters.update({f"mqtt_{k}": v - mqtt_before.get(k, 0) for k, v in telemetry.counters.items()})
    if flog is not None:
        report.notes += flog.problems()


async def fly(
    config: Config,
    *,
    log_dir: Path | None = None,
    report_path: Path | None = None,
    progress: Callable[[str, PlaneState | None], None] | None = None,
    mqtt: MqttSpec | None = None,
    arm: bool = False,
    confirm_arm: Callable[[str], Awaitable[bool]] | None = None,
) -> Report:
    """Fly the configured mission, with MQTT telemetry and commands if ``mqtt`` is given (``url = "embedded"``
    starts an amqtt broker on loopback). SIGINT/SIGTERM: land, then disarm; a second signal: the autopilot's hold;
    before arming, the flight ends at once. ``arm``/``confirm_arm``: a vehicle not on this machine (``Flight``)."""
    consent = {"arm": arm, "confirm_arm": confirm_arm}
    if mqtt is not None and mqtt.url == "embedded":
        async with EmbeddedBroker() as broker:
            log.info("embedded MQTT broker on mqtt://127.0.0.1:%d", broker.port)
            return await _fly(config, log_dir, report_path, progress, mqtt, broker.port, consent)
    return await _fly(config, log_dir, report_path, progress, mqtt, None, consent)


async def _fly(
    config: Config,
    log_dir: Path | None,
    report_path: Path | None,
    progress: Callable[[str, PlaneState | None], None] | None,
    mqtt: MqttSpec | None,
    embedded_port: int | None,
    consent: dict[str, Any],
) -> Report:
    from pvtol_mav.link.connection import LinkError

    key = None
    if config.link.signing_key:
        key = load_signing_key(config.link.signing_key)
    flog = FlightLog(log_dir) if log_dir else None
    url = parse_url(config.link.connect)
    link: LinkBase
    if config.link.backend == "mavsdk":
        from pvtol_mav.link.mavsdk_backend import MavsdkConnection

        link = MavsdkConnection(url, sysid=config.link.sysid, compid=config.link.compid, signing_key=key,
                                tlog=flog.tlog_path if flog else None)  # fmt: skip
    else:
        link = MavlinkConnection(url, sysid=config.link.sysid, compid=config.link.compid, signing_key=key,
                                 tlog=flog.tlog_path if flog else None,
                                 gate=frame_gate(config.link.vehicle_clock))  # fmt: skip
    try:
        await link.open()
    except LinkError as exc:
        if flog:
            flog.close()
        report = Report(ok=False, reason=str(exc))
        if report_path:
            report_path.write_text(report.to_json())
        return report
    telemetry = None
    if mqtt is not None:
        fs = config.flight.failsafe
        telemetry = MqttTelemetry(mqtt, broker_address(mqtt.url, embedded_port), fence_lateral_m=fs.fence_lateral_m,
                                  fence_alt_m=fs.fence_alt_m)  # fmt: skip
    flight = make_flight(link, config, config.flight, flog, telemetry, progress=progress,
                         confirm_loopback=config.link.confirm_arm == "always", **consent)  # fmt: skip
    mqtt_task = None
    if telemetry is not None:

        def on_command(cmd: Command) -> str | None:
            return flight.takeoff() if cmd.cmd == "takeoff" else command_flight(flight, cmd)

        mqtt_task = asyncio.get_running_loop().create_task(telemetry.run(on_command), name="mqtt")
    loop = asyncio.get_running_loop()

    def on_signal() -> None:
        did = flight.request_stop("on a signal")
        log.warning("%s", SIGNAL_SAYS[did])

    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, on_signal)
    try:
        report = await flight.run()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
        if telemetry is not None and mqtt_task is not None:
            telemetry.status(online=False, phase=flight.phase)
            await telemetry.drain(timeout_s=0.5 if flight.phase is Phase.STOPPED else 2.0)  # the final status out
            mqtt_task.cancel()
            await asyncio.gather(mqtt_task, return_exceptions=True)
        link.close()
        if flog:
            flog.close()
    add_edges(report, flog, telemetry, {})
    if report_path:
        report_path.write_text(report.to_json())
    return report
