"""Commands signed with the operator's key: HMAC-SHA256 over the exact command text, with a timestamp and a nonce.

The envelope on ``<prefix>/<vehicle_id>/cmd``::

    {"v": 1, "signed": "<the command, as JSON text>", "mac": "<64 lower-case hex digits>"}

where the signed text is a command of the schema with two more fields, ``ts`` (the sender's Unix time [s]) and
``nonce`` (16..64 lower-case hex digits, random, never used twice), e.g.
``{"v":1,"cmd":"land","ts":1765000000.25,"nonce":"9f0c3b..."}``, and::

    mac = hex(HMAC-SHA256(key, b"pvtol-mav cmd v1\\n" + topic + b"\\n" + signed))

with ``topic`` the exact topic the command is published on (a command signed for one vehicle is refused by
another that shares the key). The MAC covers the signed text byte for byte: no canonical JSON is needed, the
receiver checks the bytes it got before it parses them.

A command is acted on only if its MAC checks, its ``ts`` is within ``window_s`` of the receiver's clock (either
way) and its nonce has not been seen within that window (a replay). The nonce is recorded only after the MAC has
checked, so that nobody without the key can spend an operator's nonce.

The key: 32 bytes, given as a file holding 64 hex characters (``umask 077; openssl rand -hex 32 > operator.key``)
or 32 raw bytes, readable by its owner only; or the environment (``PVTOL_COMMAND_KEY``: 64 hex characters;
``PVTOL_COMMAND_KEY_FILE``: the file). Never on the command line, where ``ps`` shows it to every user.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import re
import secrets
import stat
from collections.abc import Mapping
from pathlib import Path

from pvtol_mav.errors import PvtolError
from pvtol_mav.link.signing import parse_secret
from pvtol_mav.telemetry.schema import (
    MAX_COMMAND_BYTES,
    SCHEMA_VERSION,
    Command,
    CommandError,
    check_version,
    parse_command,
)

KEY_ENV = "PVTOL_COMMAND_KEY"
KEY_FILE_ENV = "PVTOL_COMMAND_KEY_FILE"
DOMAIN = b"pvtol-mav cmd v1\n"
_HEX64 = re.compile(r"[0-9a-f]{64}")
_NONCE_FIELD = re.compile(rb'"nonce"\s*:\s*"([0-9a-f]{16,64})"')


class SecretError(PvtolError, ValueError):
    """A key or password that cannot be used (unreadable, readable by others, malformed)."""


def read_secret_file(path: str | Path, what: str) -> bytes:
    """The bytes of a secret file that only its owner may read (mode 0600 or 0400), else :class:`SecretError`."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        raw = p.read_bytes()
    except OSError as exc:
        raise SecretError(f"cannot read the {what} file {p}: {exc.strerror or exc}") from exc
    if not stat.S_ISREG(mode):
        raise SecretError(f"the {what} file {p} is not a regular file")
    if mode & 0o077:
        raise SecretError(f"the {what} file {p} is readable by others (mode {stat.S_IMODE(mode):04o}): "
                          f"chmod 600 {p}")  # fmt: skip
    return raw


def parse_key(raw: bytes, where: str) -> bytes:
    """A 32-byte key from 64 hex characters (surrounding white space ignored) or 32 raw bytes."""
    key = parse_secret(raw)
    if key is not None:
        return key
    raise SecretError(f"the command key in {where} must be 64 hex characters or 32 bytes "
                      "(make one with: umask 077; openssl rand -hex 32 > operator.key)")  # fmt: skip


def load_command_key(path: str | Path | None = None, env: Mapping[str, str] | None = None) -> bytes | None:
    """The operator's key: from ``path``, else from ``$PVTOL_COMMAND_KEY_FILE``, else ``$PVTOL_COMMAND_KEY``; None
    when none is given."""
    env = os.environ if env is None else env
    if path is None and env.get(KEY_FILE_ENV):
        path = env[KEY_FILE_ENV]
    if path is not None:
        return parse_key(read_secret_file(path, "command key"), str(path))
    if env.get(KEY_ENV):
        return parse_key(env[KEY_ENV].encode(), f"${KEY_ENV}")
    return None


def mac_of(key: bytes, topic: str, signed: bytes) -> str:
    return hmac.new(key, DOMAIN + topic.encode() + b"\n" + signed, hashlib.sha256).hexdigest()


def sign_command(key: bytes, topic: str, cmd: str, *, lateral_m: float | None = None, altitude_m: float | None = None,
                 ts_s: float, nonce: str | None = None) -> tuple[bytes, str]:  # fmt: skip
    """The envelope of a signed command for ``topic`` at Unix time ``ts_s`` [s], and its nonce."""
    nonce = nonce or secrets.token_hex(16)
    inner: dict[str, object] = {"v": SCHEMA_VERSION, "cmd": cmd}
    if lateral_m is not None:
        inner["lateral_m"] = lateral_m
    if altitude_m is not None:
        inner["altitude_m"] = altitude_m
    inner.update(ts=round(ts_s, 3), nonce=nonce)
    signed = json.dumps(inner, separators=(",", ":"))
    body = json.dumps({"v": SCHEMA_VERSION, "signed": signed, "mac": mac_of(key, topic, signed.encode())},
                      separators=(",", ":")).encode()  # fmt: skip
    if len(body) > MAX_COMMAND_BYTES:
        raise CommandError(f"the signed command is {len(body)} bytes (at most {MAX_COMMAND_BYTES})")
    return body, nonce


def is_envelope(doc: Mapping[str, object]) -> bool:
    return "signed" in doc or "mac" in doc


class CommandAuth:
    """Verifies signed commands for one topic: MAC, time window and nonces (replays)."""

    def __init__(self, key: bytes, topic: str, window_s: float = 30.0, max_nonces: int = 10_000) -> None:
        if len(key) != 32:
            raise SecretError("a command key is 32 bytes")
        self._key, self.topic, self.window_s, self.max_nonces = key, topic, window_s, max_nonces
        self._nonces: dict[str, float] = {}  # nonce -> its command's ts [s]

    def open(self, doc: Mapping[str, object], fence_lateral_m: float, fence_alt_m: float, now_s: float) -> Command:
        """The command inside an envelope (already parsed from the payload), if the MAC checks and it is fresh
        and new at Unix time ``now_s`` [s]; else :class:`CommandError` of class ``unauthenticated``, ``stale`` or
        ``replay``."""
        check_version(dict(doc), "signed command")
        signed, mac = doc.get("signed"), doc.get("mac")
        if set(doc) - {"v", "signed", "mac"} or not isinstance(signed, str) or not isinstance(mac, str):
            raise CommandError("a signed command is {\"v\":1,\"signed\":\"<command JSON>\",\"mac\":\"<hex>\"}",
                               "unauthenticated")  # fmt: skip
        raw = signed.encode("utf-8", "surrogatepass")
        if not _HEX64.fullmatch(mac) or not hmac.compare_digest(mac, mac_of(self._key, self.topic, raw)):
            # answered with the nonce it claims (a correlation id, trusted for nothing): its sender hears why
            raise CommandError("bad signature: not signed with the operator's key for this topic", "unauthenticated",
                               _nonce_of(raw))  # fmt: skip
        try:
            cmd = parse_command(raw, fence_lateral_m, fence_alt_m, signed=True)
        except CommandError as exc:  # the operator's own, refused for its content: answered with its nonce
            exc.nonce = exc.nonce or _nonce_of(raw)
            raise
        if cmd.ts_s is None or cmd.nonce is None:  # parse_command(signed=True) refuses these already
            raise CommandError("a signed command needs ts and nonce", "unauthenticated")
        age = now_s - cmd.ts_s
        if abs(age) > self.window_s:
            when = f"{age:.1f} s old" if age > 0 else f"{-age:.1f} s in the future"
            raise CommandError(f"stale command: its timestamp is {when} (window ±{self.window_s:g} s; are both clocks "
                               "set by NTP?)", "stale", cmd.nonce)  # fmt: skip
        self._prune(now_s)
        if cmd.nonce in self._nonces:
            raise CommandError("replayed command: its nonce was already used", "replay", cmd.nonce)
        if len(self._nonces) >= self.max_nonces:
            raise CommandError(f"more than {self.max_nonces} signed commands within the window", "rate_limited")
        self._nonces[cmd.nonce] = cmd.ts_s
        return cmd

    def _prune(self, now_s: float) -> None:
        """Forget the nonces of commands that are stale by now: a replay of one is refused by its timestamp."""
        old = [n for n, ts in self._nonces.items() if ts < now_s - self.window_s]
        for n in old:
            del self._nonces[n]


def _nonce_of(signed: bytes) -> str | None:
    """The nonce a signed command that is refused claims, found in its text (which may not be JSON one can read),
    so that the answer reaches its sender."""
    m = _NONCE_FIELD.search(signed)
    return m.group(1).decode() if m else None
