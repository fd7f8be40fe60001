"""systemd's notification protocol (sd_notify(3)): ``READY=1``, ``STATUS=...``, ``WATCHDOG=1``, ``STOPPING=1``.

A datagram to the socket named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` in the abstract namespace); without it
(not started by systemd) every call does nothing. The watchdog ping comes from the event loop's own task, so a
loop that hangs stops pinging and systemd restarts the service (``WatchdogSec=`` in the unit).
"""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger(__name__)


class Notifier:
    def __init__(self, address: str | None = None) -> None:
        addr = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self.address: str | None = ("\0" + addr[1:]) if addr and addr.startswith("@") else addr
        self.sent = 0
        self.failed = 0
        usec = os.environ.get("WATCHDOG_USEC", "")
        pid = os.environ.get("WATCHDOG_PID", "")
        wanted = usec.isdigit() and (not pid or pid == str(os.getpid()))
        self.watchdog_s: float | None = int(usec) / 1e6 if wanted else None

    @property
    def enabled(self) -> bool:
        return bool(self.address)

    def notify(self, **fields: str | int) -> None:
        """``notify(READY=1, STATUS="idle")``: one datagram; an error is counted and logged, never raised."""
        if not self.address:
            return
        text = "\n".join(f"{k}={v}" for k, v in fields.items()).encode()
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as s:
                s.sendto(text, self.address)
            self.sent += 1
        except OSError as exc:
            self.failed += 1
            if self.failed == 1:
                log.warning("sd_notify to %s failed: %s", self.address.lstrip("\0"), exc)
