"""The connection strings users bring from MAVSDK, pymavlink and MAVProxy, parsed to one form each."""

from __future__ import annotations

import pytest

from pvtol_mav.link.urls import LinkUrl, LinkUrlError, parse_url


@pytest.mark.parametrize(("text", "want"), [
    ("udpin://0.0.0.0:14540", LinkUrl("udpin", "0.0.0.0", 14540)),
    ("udp://:14540", LinkUrl("udpin", "0.0.0.0", 14540)),  # MAVSDK: listen on every interface
    ("udpin://:14540", LinkUrl("udpin", "0.0.0.0", 14540)),
    ("udpin:0.0.0.0:14550", LinkUrl("udpin", "0.0.0.0", 14550)),  # pymavlink / MAVProxy --master
    ("udpout://10.0.0.2:14550", LinkUrl("udpout", "10.0.0.2", 14550)),
    ("tcp://127.0.0.1:5760", LinkUrl("tcp", "127.0.0.1", 5760)),
    ("tcpout://127.0.0.1:5760", LinkUrl("tcp", "127.0.0.1", 5760)),  # MAVSDK v2's spelling
    ("tcp:127.0.0.1:5760", LinkUrl("tcp", "127.0.0.1", 5760)),
    ("tcpin://:5760", LinkUrl("tcpin", "0.0.0.0", 5760)),
    ("serial:///dev/ttyACM0:57600", LinkUrl("serial", device="/dev/ttyACM0", baud=57600)),
    ("serial:///dev/ttyAMA0:921600", LinkUrl("serial", device="/dev/ttyAMA0", baud=921600)),
    ("serial:/dev/ttyUSB0", LinkUrl("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0,57600", LinkUrl("serial", device="/dev/ttyACM0", baud=57600)),  # MAVProxy
    ("/dev/ttyACM0:115200", LinkUrl("serial", device="/dev/ttyACM0", baud=115200)),
    ("serial://COM3:57600", LinkUrl("serial", device="COM3", baud=57600)),  # MAVSDK on Windows
    ("  udp://:14540 ", LinkUrl("udpin", "0.0.0.0", 14540)),
])  # fmt: skip
def test_the_forms_users_bring(text: str, want: LinkUrl) -> None:
    assert parse_url(text) == want


@pytest.mark.parametrize(("text", "says"), [
    ("udpout://:14550", "connects to a host"),
    ("tcp://:5760", "connects to a host"),
    ("udpin://0.0.0.0:0", "port out of range"),
    ("udpin://0.0.0.0:70000", "port out of range"),
    ("http://127.0.0.1:5760", "bad connection URL"),
    ("serial://", "bad connection URL"),
    ("", "bad connection URL"),
])  # fmt: skip
def test_what_cannot_be_used_says_why_and_the_forms(text: str, says: str) -> None:
    with pytest.raises(LinkUrlError, match=says) as err:
        parse_url(text)
    if "bad connection URL" in says:
        assert "udp://:14540" in str(err.value) and "/dev/ttyACM0,57600" in str(err.value)


def test_the_urls_round_trip_to_what_the_backends_take() -> None:
    u = parse_url("udp://:14540")
    assert (u.pymavlink, u.mavsdk, str(u)) == ("udpin:0.0.0.0:14540", "udpin://0.0.0.0:14540", "udpin://0.0.0.0:14540")
    s = parse_url("/dev/ttyACM0,57600")
    assert (s.pymavlink, s.mavsdk) == ("/dev/ttyACM0", "serial:///dev/ttyACM0:57600")
    t = parse_url("tcpout://127.0.0.1:5760")
    assert (t.pymavlink, t.mavsdk) == ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760")
