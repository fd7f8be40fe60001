"""Running one flight from a configuration: link, tlog and CSV, signals, the report file."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Callable
from pathlib import Path

from pvtol_mav.config import Config
from pvtol_mav.link.connection import LinkBase, MavlinkConnection
from pvtol_mav.link.signing import load_signing_key
from pvtol_mav.link.urls import parse_url
from pvtol_mav.logs import FlightLog
from pvtol_mav.offboard.flight import Flight
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.report import Report

log = logging.getLogger(__name__)


async def fly(
    config: Config,
    *,
    log_dir: Path | None = None,
    report_path: Path | None = None,
    progress: Callable[[str, PlaneState | None], None] | None = None,
) -> Report:
    """Fly the configured mission. SIGINT/SIGTERM: land, then disarm; a second signal: the autopilot's hold."""
    from pvtol_mav.link.connection import LinkError

    key = None
    if config.link.signing_key:
        key = load_signing_key(config.link.signing_key)
    flog = FlightLog(log_dir) if log_dir else None
    url = parse_url(config.link.connect)
    link: LinkBase
    if config.link.backend == "mavsdk":
        from pvtol_mav.link.mavsdk_backend import MavsdkConnection

        link = MavsdkConnection(url, sysid=config.link.sysid, compid=config.link.compid)
    else:
        link = MavlinkConnection(url, sysid=config.link.sysid, compid=config.link.compid, signing_key=key,
                                 tlog=flog.tlog_path if flog else None)  # fmt: skip
    try:
        await link.open()
    except LinkError as exc:
        if flog:
            flog.close()
        report = Report(ok=False, reason=str(exc))
        if report_path:
            report_path.write_text(report.to_json())
        return report
    flight = Flight(link, config.flight, autopilot=config.link.autopilot, sink=flog.row if flog else None,
                    progress=progress)  # fmt: skip
    loop = asyncio.get_running_loop()
    signals = {"n": 0}

    def on_signal() -> None:
        signals["n"] += 1
        if signals["n"] == 1:
            log.warning("signal: landing, then disarming (again: hand over to the autopilot's hold)")
            flight.request_land("on a signal")
        else:
            log.warning("second signal: the autopilot's hold mode")
            flight.abort_to_hold()

    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, on_signal)
    try:
        report = await flight.run()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
        link.close()
        if flog:
            flog.close()
    if flog and flog.dropped:
        report.notes.append(f"CSV log dropped {flog.dropped} rows (writer too slow)")
    if report_path:
        report_path.write_text(report.to_json())
    return report
