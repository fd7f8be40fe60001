"""Connection URLs as MAVSDK and pymavlink users write them."""

from __future__ import annotations

import re
from dataclasses import dataclass

from pvtol_mav.errors import PvtolError


class LinkUrlError(PvtolError, ValueError):
    """A connection URL that cannot be used; the message shows the accepted forms."""


FORMS = "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, tcpin://HOST:PORT, serial:///dev/ttyACM0:57600"
_NET = re.compile(r"^(?P<scheme>udpin|udpout|udp|tcp|tcpin)(?::/+|:)(?P<host>[^:/]+):(?P<port>\d+)$")
_SERIAL = re.compile(r"^serial:(?://)?(?P<dev>/[^:]+)(?::(?P<baud>\d+))?$")


@dataclass(frozen=True)
class LinkUrl:
    """A parsed URL: ``scheme`` one of udpin, udpout, tcp, tcpin, serial."""

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    @property
    def pymavlink(self) -> str:
        """The device string pymavlink's ``mavlink_connection`` takes."""
        if self.scheme == "serial":
            return self.device
        return f"{self.scheme}:{self.host}:{self.port}"

    @property
    def mavsdk(self) -> str:
        """The URL MAVSDK 4.x takes."""
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        scheme = {"tcp": "tcpout", "udp": "udpin"}.get(self.scheme, self.scheme)
        return f"{scheme}://{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_url(url: str) -> LinkUrl:
    text = url.strip()
    m = _NET.match(text)
    if m:
        port = int(m.group("port"))
        if not 0 < port < 65536:
            raise LinkUrlError(f"port out of range in {url!r}")
        scheme = "udpin" if m.group("scheme") == "udp" else m.group("scheme")
        return LinkUrl(scheme, m.group("host"), port)
    m = _SERIAL.match(text)
    if m:
        return LinkUrl("serial", device=m.group("dev"), baud=int(m.group("baud") or 57600))
    raise LinkUrlError(f"bad connection URL {url!r}; use one of: {FORMS}")
