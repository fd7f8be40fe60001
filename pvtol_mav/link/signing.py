"""MAVLink 2 signing keys: the file format both ends (the service and the built-in SITL) read."""

from __future__ import annotations

from pathlib import Path

from pvtol_mav.errors import PvtolError


class SigningKeyError(PvtolError, ValueError):
    """A signing key file that cannot be used."""


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte secret: a file holding 64 hex characters, or 32 raw bytes."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {exc.strerror}") from exc
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == 32:
        return raw
    raise SigningKeyError(f"signing key {path} must hold 64 hex characters or 32 bytes")
