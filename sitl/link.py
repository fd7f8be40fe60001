"""MAVLink 2 endpoints of the SITL, over pymavlink: URL forms, non-blocking receive with counters, signing."""

from __future__ import annotations

import os

# pymavlink chooses the wire protocol when mavutil is first imported
os.environ.setdefault("MAVLINK20", "1")

import contextlib
import logging
import re
from collections.abc import Iterator
from typing import Any

from pymavlink import mavutil

from pvtol_mav.link.signing import setup_signing

log = logging.getLogger(__name__)

_URL = re.compile(r"^(udpout|udpin|tcpin|tcp|udp)(?::/+|:)(?P<host>[^:]+):(?P<port>\d+)$")


class LinkError(ValueError):
    """A MAVLink URL or link option is malformed."""


def pymavlink_device(url: str) -> str:
    """``udpout://127.0.0.1:14540`` (MAVSDK style) or ``udpout:127.0.0.1:14540`` (pymavlink) -> pymavlink form."""
    m = _URL.match(url.strip())
    if not m:
        raise LinkError(
            f"bad MAVLink URL {url!r}: use udpout://HOST:PORT, udpin://HOST:PORT, tcpin://HOST:PORT or tcp://HOST:PORT"
        )
    scheme, host, port = m.group(1), m.group("host"), int(m.group("port"))
    if not 0 < port < 65536:
        raise LinkError(f"bad port in {url!r}")
    return f"{scheme}:{host}:{port}"


def require_mavlink2() -> None:
    if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
        raise LinkError("pymavlink was imported before MAVLINK20=1 was set: MAVLink 2 is required")


class Endpoint:
    """One pymavlink connection: ``poll()`` yields the messages waiting, counting bad data and errors."""

    def __init__(self, url: str, sysid: int, compid: int, signing_key: bytes | None = None) -> None:
        require_mavlink2()
        self.url = url
        self.conn: Any = mavutil.mavlink_connection(
            pymavlink_device(url), source_system=sysid, source_component=compid, robust_parsing=True
        )
        self.counters: dict[str, int] = {"rx": 0, "bad_data": 0, "rx_errors": 0, "tx": 0}
        if signing_key is not None:
            setup_signing(self.conn, signing_key, _reject_unsigned, self.counters)

    @property
    def mav(self) -> Any:
        return self.conn.mav

    @property
    def connected(self) -> bool:
        """A TCP server endpoint (tcpin) has a client (accepted by ``poll``); every other kind: always."""
        return not isinstance(self.conn, mavutil.mavtcpin) or self.conn.port is not None

    def fileno(self) -> int | None:
        port = getattr(self.conn, "port", None)
        try:
            return int(port.fileno()) if port is not None else None
        except (OSError, ValueError):
            return None

    def poll(self, limit: int = 500) -> Iterator[Any]:
        for _ in range(limit):
            try:
                msg = self.conn.recv_msg()
            except Exception as exc:  # pymavlink raises assorted errors on hostile bytes
                self.counters["rx_errors"] += 1
                log.debug("receive error on %s: %s", self.url, exc)
                continue
            if msg is None:
                return
            if msg.get_type() == "BAD_DATA":
                self.counters["bad_data"] += 1
                continue
            self.counters["rx"] += 1
            yield msg

    def send_bytes(self, buf: bytes) -> None:
        self.counters["tx"] += 1
        try:
            self.conn.write(buf)
        except OSError as exc:
            log.debug("send error on %s: %s", self.url, exc)

    def pack(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.conn.mav))

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


def _reject_unsigned(mav: Any, msgid: int) -> bool:
    # as ArduPilot: RADIO_STATUS may come unsigned from a radio; everything else must be signed
    return bool(msgid == 109)
