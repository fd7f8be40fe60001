"""Connection URLs as MAVSDK and pymavlink users write them."""

from __future__ import annotations

import re
from dataclasses import dataclass

from pvtol_mav.errors import PvtolError


class LinkUrlError(PvtolError, ValueError):
    """A connection URL that cannot be used; the message shows the accepted forms."""


FORMS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, tcpin://HOST:PORT, serial:///dev/ttyACM0:57600; "
    "also MAVSDK's udp://:14540, udpin://:14540, tcpout://HOST:PORT, serial://COM3:57600 and "
    "pymavlink/MAVProxy's udpin:0.0.0.0:14550, tcp:HOST:PORT, /dev/ttyACM0,57600"
)
# MAVSDK's spellings too: udp:// (listen), tcpout:// (connect); an empty host listens on every interface
_NET = re.compile(r"^(?P<scheme>udpin|udpout|udp|tcp|tcpin|tcpout)(?::/+|:)(?P<host>[^:/]*):(?P<port>\d+)$")
_SERIAL = re.compile(r"^(?:serial:(?://)?)?(?P<dev>/[^/:,][^:,]*|COM\d+)(?:[:,](?P<baud>\d+))?$")
_LISTEN = ("udpin", "tcpin")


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
        scheme = {"udp": "udpin", "tcpout": "tcp"}.get(m.group("scheme"), m.group("scheme"))
        host = m.group("host")
        if not host:
            if scheme not in _LISTEN:
                raise LinkUrlError(f"{url!r}: {scheme} connects to a host, and none is given; use one of: {FORMS}")
            host = "0.0.0.0"
        _check_ipv4(host, url)
        return LinkUrl(scheme, host, port)
    m = _SERIAL.match(text)
    if m:
        return LinkUrl("serial", device=m.group("dev"), baud=int(m.group("baud") or 57600))
    raise LinkUrlError(f"bad connection URL {url!r}; use one of: {FORMS}")


def _check_ipv4(host: str, url: str) -> None:
    """A host of four dotted numbers is an IPv4 address: each must be an octet (0..255)."""
    parts = host.split(".")
    if len(parts) == 4 and all(p.isdigit() for p in parts):
        for p in parts:
            if int(p) > 255:
                raise LinkUrlError(f"{url!r}: {p} is not a valid IPv4 octet (0..255) in the address {host}")
