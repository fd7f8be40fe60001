"""MAVLink 2 signing: the key file both ends (the service and the built-in SITL) read, and the signature check
both use."""

from __future__ import annotations

import functools
import hashlib
import hmac
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pvtol_mav.errors import PvtolError


class SigningKeyError(PvtolError, ValueError):
    """A signing key file that cannot be used."""


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte secret: a file holding 64 hex characters, or 32 raw bytes."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {exc.strerror}") from exc
    key = parse_secret(raw)
    if key is None:
        raise SigningKeyError(f"signing key {path} must hold 64 hex characters or 32 bytes")
    return key


def parse_secret(raw: bytes) -> bytes | None:
    """A 32-byte secret from a file's bytes: 64 hex characters (white space around them ignored) or 32 raw bytes;
    None if neither."""
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    return bytes(raw) if len(raw) == 32 else None


# A new stream (link id, system, component) is accepted if its timestamp is at most one minute behind ours (the
# MAVLink signing spec; timestamps count 10 us since 2015-01-01).
NEW_STREAM_BEHIND = 60 * 100_000


def check_signature(mav: Any, counters: dict[str, int] | None, msgbuf: bytearray, src_system: int,
                    src_component: int) -> bool:  # fmt: skip
    """A frame's signature as the MAVLink signing spec has it, verified *before* its timestamp is recorded.

    pymavlink's own check records a new stream's timestamp first: one frame signed with a wrong key and a future
    timestamp, claiming to be the autopilot, then made every genuine frame of that stream "old" until restart.
    Here a frame whose 6-byte signature is not the key's changes nothing; one that is, but whose timestamp is not
    newer than its stream's last (a replay), is refused. ``counters`` (when given) counts ``bad_signature`` and
    ``replayed``."""
    secret = mav.signing.secret_key
    if secret is None or len(msgbuf) < 13 + 12:
        return False
    expected = hashlib.sha256(bytes(secret) + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
        if counters is not None:
            counters["bad_signature"] = counters.get("bad_signature", 0) + 1
        return False
    tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    stream = (msgbuf[-13], src_system, src_component)
    last = mav.signing.stream_timestamps.get(stream)
    if (last is not None and timestamp <= last) or (last is None and timestamp + NEW_STREAM_BEHIND <
                                                    mav.signing.timestamp):  # fmt: skip
        if counters is not None:
            counters["replayed"] = counters.get("replayed", 0) + 1
        return False
    mav.signing.stream_timestamps[stream] = timestamp
    mav.signing.timestamp = max(mav.signing.timestamp, timestamp)
    return True


def setup_signing(conn: Any, key: bytes, allow_unsigned: Callable[[Any, int], bool],
                  counters: dict[str, int] | None = None) -> None:  # fmt: skip
    """Sign what ``conn`` (a pymavlink ``mavfile``) sends with ``key`` and accept only frames signed with it, by
    :func:`check_signature` in place of pymavlink's (which records a timestamp before it has checked the frame)."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=allow_unsigned)
    conn.mav.check_signature = functools.partial(check_signature, conn.mav, counters)
