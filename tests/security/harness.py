"""What the MQTT attack tests share: keys and password files made as an operator would, the shipped mosquitto
config run for real, a telemetry endpoint under test with a recording command handler, and a listener on the
vehicle's topics. Every wait is on an event (a message, a count), bounded only to stop a hung test."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import secrets
import shutil
import socket
import subprocess
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from pvtol_mav.procs import free_port, start_child
from pvtol_mav.telemetry.mqtt import MqttSpec, MqttTelemetry, broker_address
from pvtol_mav.telemetry.schema import Command
from tests.telemetry.harness import mosquitto_binary

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
BOUND_S = 60.0  # bounds a hung test; never a measure


def key_file(d: Path, name: str = "operator.key") -> tuple[Path, bytes]:
    """A command key as docs/tutorials/mqtt.md makes it: 64 hex characters in a file of mode 0600."""
    key = secrets.token_bytes(32)
    p = d / name
    p.write_text(key.hex() + "\n")
    p.chmod(0o600)
    return p, key


async def until(cond: Callable[[], bool], what: str, bound_s: float = BOUND_S) -> None:
    try:
        async with asyncio.timeout(bound_s):
            while not cond():
                await asyncio.sleep(0.02)
    except TimeoutError:
        raise AssertionError(f"not within {bound_s:g} s: {what}") from None


@dataclass
class Listener:
    """Everything published under ``topic`` (a wildcard), as (topic, payload dict, retained)."""

    got: list[tuple[str, dict[str, Any], bool]] = field(default_factory=list)

    def on(self, suffix: str) -> list[dict[str, Any]]:
        return [p for t, p, _ in self.got if t.endswith("/" + suffix)]

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        return [e for e in self.on("events") if kind is None or e.get("kind") == kind]


@contextlib.asynccontextmanager
async def listening(port: int, topic: str, **login: Any) -> AsyncIterator[Listener]:
    """A subscriber on ``topic``, subscribed before the body runs."""
    lis = Listener()
    ready = asyncio.Event()

    async def run() -> None:
        async with aiomqtt.Client("127.0.0.1", port, timeout=5, **login) as c:
            await c.subscribe(topic, qos=1)
            ready.set()
            async for m in c.messages:
                try:
                    doc = json.loads(bytes(m.payload))  # type: ignore[arg-type]
                except (ValueError, TypeError, RecursionError):  # the poison the tests send, when it is heard
                    doc = {"raw": True}
                lis.got.append((str(m.topic), doc if isinstance(doc, dict) else {"raw": True}, bool(m.retain)))

    task = asyncio.create_task(run(), name="listener")
    async with asyncio.timeout(BOUND_S):
        await asyncio.wait([task, asyncio.create_task(ready.wait())], return_when=asyncio.FIRST_COMPLETED)
    if task.done():
        task.result()
    try:
        yield lis
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def publish(port: int, topic: str, *bodies: bytes, retain: bool = False, **login: Any) -> None:
    async with aiomqtt.Client("127.0.0.1", port, timeout=5, **login) as c:
        for body in bodies:
            await c.publish(topic, body, qos=1, retain=retain)


@dataclass
class Endpoint:
    """A telemetry endpoint (the service's MQTT side) whose handler records what it is asked to act on."""

    telemetry: MqttTelemetry
    acted: list[Command]
    task: asyncio.Task[None]


@contextlib.asynccontextmanager
async def endpoint(spec: MqttSpec, handler: Callable[[Command], str | None] | None = None) -> AsyncIterator[Endpoint]:
    t = MqttTelemetry(spec, broker_address(spec.url))
    acted: list[Command] = []

    def on_command(cmd: Command) -> str | None:
        acted.append(cmd)
        return handler(cmd) if handler is not None else None

    task = asyncio.create_task(t.run(on_command), name="mqtt")
    try:
        await until(lambda: t.connected or task.done(), "the endpoint connected")
        assert not task.done(), task.exception()
        yield Endpoint(t, acted, task)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


# ---- the shipped broker configuration, run for real ---------------------------------------------------------
LOGINS = {"pvtol-service": secrets.token_hex(8), "operator": secrets.token_hex(8), "viewer": secrets.token_hex(8)}


@dataclass
class AuthBroker:
    port: int
    health_port: int
    conf: Path
    passwords: dict[str, str]

    def login(self, user: str) -> dict[str, str]:
        return {"username": user, "password": self.passwords[user]}


def password_file(d: Path, logins: dict[str, str]) -> Path:
    exe = shutil.which("mosquitto_passwd")
    if exe is None:
        pytest.fail("mosquitto_passwd is not installed (it comes with the mosquitto package)")
    p = d / "passwd"
    for i, (user, pw) in enumerate(logins.items()):
        subprocess.run([exe, *(["-c"] if i == 0 else []), "-b", str(p), user, pw], check=True, capture_output=True)
    p.chmod(0o600)
    return p


@contextlib.contextmanager
def shipped_mosquitto(d: Path) -> Iterator[AuthBroker]:
    """docker/mosquitto-auth.conf with docker/mosquitto.acl as shipped: only its ports (free ones on loopback) and
    the paths of the files (as compose mounts them) replaced."""
    import os

    port, health = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_STREAM)
    text = (DOCKER / "mosquitto-auth.conf").read_text()
    text, n1 = re.subn(r"(?m)^listener 1883 0\.0\.0\.0$", f"listener {port} 127.0.0.1", text)
    text, n2 = re.subn(r"(?m)^listener 1880 127\.0\.0\.1$", f"listener {health} 127.0.0.1", text)
    pw = password_file(d, LOGINS)
    text = text.replace("/mosquitto/config/passwd", str(pw)).replace("/mosquitto/config/acl",
                                                                      str(DOCKER / "mosquitto.acl"))  # fmt: skip
    assert n1 == n2 == 1, "the shipped config's listeners moved: update this harness"
    if os.geteuid() == 0:  # as root it would become the user "mosquitto", who cannot read pytest's tmp_path
        text += "\nuser root\n"
    conf = d / "mosquitto-auth.conf"
    conf.write_text(text)
    log = (d / "mosquitto.log").open("wb")
    proc = start_child([mosquitto_binary(), "-c", str(conf)], stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + BOUND_S
        while True:
            assert proc.poll() is None, (d / "mosquitto.log").read_text()
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
            assert time.monotonic() < deadline, "mosquitto did not start"
            time.sleep(0.05)
        yield AuthBroker(port, health, conf, dict(LOGINS))
    finally:
        proc.kill()
        proc.wait(timeout=10)
        log.close()
