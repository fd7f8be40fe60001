"""Telemetry out and commands in over MQTT with aiomqtt, off the control path.

The flight calls :meth:`MqttTelemetry.tick`, :meth:`event` and :meth:`status` from its control tick: each only
appends to a bounded deque (the oldest item is dropped, and counted, when it is full) and returns. A separate task
owns the broker connection: it encodes and publishes what is queued, reconnects with backoff when the broker goes
away, and republishes the retained status when it comes back. A slow, dead or restarting broker changes nothing
in the control period.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import socket
import ssl
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from pvtol_mav.errors import PvtolError
from pvtol_mav.offboard.controller import Tick
from pvtol_mav.telemetry.schema import (
    Command,
    CommandError,
    event_payload,
    parse_command,
    state_payload,
    status_payload,
)

_URL = re.compile(
    r"^(?P<scheme>mqtts?)://(?:(?P<user>[^:@/]+)(?::(?P<pw>[^@/]*))?@)?(?P<host>[^:/]+)(?::(?P<port>\d+))?/?$"
)


class MqttConfigError(PvtolError, ValueError):
    """An MQTT URL or option that cannot be used."""


@dataclass(frozen=True)
class MqttSpec:
    """``url``: ``mqtt://[user[:password]@]host[:port]``, ``mqtts://...`` or ``embedded`` (an amqtt broker on
    loopback started in-process)."""

    url: str
    prefix: str = "pvtol"
    vehicle_id: str = "1"
    state_rate_hz: float = 10.0
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    require_auth: bool = False
    queue_size: int = 1000

    def __post_init__(self) -> None:
        if self.url != "embedded" and not _URL.match(self.url):
            raise MqttConfigError(f"bad MQTT URL {self.url!r}: use mqtt://[user[:password]@]host[:port], mqtts://..., "
                                  "or embedded")  # fmt: skip
        if not 0.1 <= self.state_rate_hz <= 100.0:
            raise MqttConfigError(f"state_rate_hz must be in [0.1, 100], got {self.state_rate_hz!r}")
        if not re.fullmatch(r"[A-Za-z0-9_\-]+", self.vehicle_id) or not re.fullmatch(r"[A-Za-z0-9_\-/]+", self.prefix):
            raise MqttConfigError("prefix and vehicle_id must be letters, digits, '-', '_' (no MQTT wildcards)")
        if not 10 <= self.queue_size <= 100_000:
            raise MqttConfigError(f"queue_size must be in [10, 100000], got {self.queue_size!r}")
        if self.key_file and not self.cert_file:
            raise MqttConfigError("a client key (--mqtt-key) needs its certificate (--mqtt-cert)")
        if self.url.startswith("mqtts://"):
            self.tls_context()  # the files are read now: a bad one is an error before the flight, not during it

    def tls_context(self) -> ssl.SSLContext:
        """The TLS context of ``mqtts://``: the broker verified against ``ca_file`` (else the system's CAs) and its
        host name; the client certificate ``cert_file`` with ``key_file`` (or a key inside ``cert_file``)."""
        try:
            ctx = ssl.create_default_context(cafile=self.ca_file)
        except (OSError, ssl.SSLError) as exc:
            raise MqttConfigError(f"cannot load the MQTT CA file {self.ca_file!r} (--mqtt-ca): {exc}") from exc
        if self.cert_file:
            try:
                ctx.load_cert_chain(self.cert_file, self.key_file)
            except (OSError, ssl.SSLError) as exc:
                raise MqttConfigError(f"cannot load the MQTT client certificate {self.cert_file!r} (--mqtt-cert) "
                                      f"with key {self.key_file!r} (--mqtt-key): {exc}") from exc  # fmt: skip
        return ctx


@dataclass(frozen=True)
class BrokerAddress:
    host: str
    port: int
    username: str | None
    password: str | None
    tls: bool


def broker_address(url: str, embedded_port: int | None = None) -> BrokerAddress:
    if url == "embedded":
        if embedded_port is None:
            raise MqttConfigError("the embedded broker is not running")
        return BrokerAddress("127.0.0.1", embedded_port, None, None, False)
    m = _URL.match(url)
    if m is None:
        raise MqttConfigError(f"bad MQTT URL {url!r}")
    tls = m.group("scheme") == "mqtts"
    port = int(m.group("port") or (8883 if tls else 1883))
    return BrokerAddress(m.group("host"), port, m.group("user"), m.group("pw"), tls)


class EmbeddedBroker:
    """An amqtt broker on 127.0.0.1 (anonymous), for demos: ``async with EmbeddedBroker() as b: b.port``."""

    def __init__(self, port: int = 0) -> None:
        if port == 0:
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = int(s.getsockname()[1])
        self.port = port
        self._broker: Any = None

    async def __aenter__(self) -> EmbeddedBroker:
        from amqtt.broker import Broker

        cfg = {
            "listeners": {"default": {"type": "tcp", "bind": f"127.0.0.1:{self.port}"}},
            "plugins": {"amqtt.plugins.authentication.AnonymousAuthPlugin": {"allow_anonymous": True}},
        }
        self._broker = Broker(cfg)
        await self._broker.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._broker is not None:
            with contextlib.suppress(Exception):
                await self._broker.shutdown()


CommandHandler = Callable[[Command], str | None]


class MqttTelemetry:
    """Implements the flight's observer hooks; :meth:`run` is the task that talks to the broker."""

    def __init__(self, spec: MqttSpec, address: BrokerAddress, *, fence_lateral_m: float = 10.0,
                 fence_alt_m: float = 10.0, logger: logging.Logger | None = None) -> None:  # fmt: skip
        self.spec = spec
        self.address = address
        self.log = logger or logging.getLogger(__name__)
        base = f"{spec.prefix}/{spec.vehicle_id}"
        self.topics = {k: f"{base}/{k}" for k in ("state", "status", "events", "cmd")}
        self.fence = (fence_lateral_m, fence_alt_m)
        self._q: deque[tuple[str, bytes, bool, int]] = deque(maxlen=spec.queue_size)
        self._wake = asyncio.Event()
        self._last_state_t = -1e18
        self._status: dict[str, Any] = {"online": True, "connected": False, "armed": False, "mode": "",
                                        "phase": "connect", "failsafe": None}  # fmt: skip
        self.counters = {"published": 0, "dropped": 0, "reconnects": 0, "commands": 0, "rejected": 0, "refused": 0}
        self.connected = False

    # ---- the flight's hooks: O(1), no I/O, no await ----------------------------------------------------------
    def _enqueue(self, item: tuple[str, bytes, bool, int]) -> None:
        if len(self._q) == self._q.maxlen:
            self.counters["dropped"] += 1
        self._q.append(item)
        self._wake.set()

    def tick(self, tick: Tick, phase: str) -> None:
        if tick.state.t_s - self._last_state_t >= 1.0 / self.spec.state_rate_hz - 1e-6:
            self._last_state_t = tick.state.t_s
            self._enqueue(("state", _Lazy(tick, phase), False, 0))  # type: ignore[arg-type]

    def event(self, kind: str, detail: str) -> None:
        self._enqueue(("events", event_payload(kind, detail), False, 1))

    def status(self, **fields: Any) -> None:
        self._status.update(fields)
        self._enqueue(("status", status_payload(**self._status), True, 1))

    async def drain(self, timeout_s: float) -> None:
        """Wait until what is queued has been published, while connected, for ``timeout_s`` [s] at most."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout_s):
                while self._q and self.connected:
                    await asyncio.sleep(0.01)

    # ---- the broker side ------------------------------------------------------------------------------------
    def _tls(self) -> ssl.SSLContext | None:
        return self.spec.tls_context() if self.address.tls else None

    def _hopeless(self, exc: BaseException) -> str | None:
        """Why no retry can succeed (the broker's certificate is not one the CA vouches for), else None."""
        cause = exc.__cause__ or exc.__context__
        if isinstance(cause, ssl.SSLCertVerificationError):
            by = f"the CA in {self.spec.ca_file}" if self.spec.ca_file else "the system's CAs"
            return f"its certificate is not trusted by {by} ({cause.verify_message})"
        return None

    async def run(self, on_command: CommandHandler) -> None:
        """Publish and listen until cancelled, reconnecting with backoff (0.2 s doubling to 5 s)."""
        import aiomqtt

        backoff = 0.2
        will = aiomqtt.Will(self.topics["status"], status_payload(**{**self._status, "online": False}), qos=1,
                            retain=True)  # fmt: skip
        while True:
            try:
                a = self.address
                async with aiomqtt.Client(a.host, a.port, username=a.username, password=a.password, will=will,
                                          tls_context=self._tls(), timeout=5, keepalive=5,
                                          identifier=f"pvtol-mav-{self.spec.vehicle_id}") as client:  # fmt: skip
                    self.connected = True
                    backoff = 0.2
                    self.log.info("MQTT connected to %s:%d", a.host, a.port)
                    await client.publish(self.topics["status"], status_payload(**self._status), qos=1, retain=True)
                    await client.subscribe(self.topics["cmd"], qos=1)
                    await _first_done(self._sender(client), self._receiver(client, on_command))
            except aiomqtt.MqttError as exc:
                reason = self._hopeless(exc)
                if reason is not None:
                    self.counters["refused"] += 1
                    self.log.error("MQTT: broker %s:%d refused: %s; telemetry off", a.host, a.port, reason)
                    return
                self.log.warning("MQTT: %s; reconnecting in %.1f s", exc, backoff)
            finally:
                if self.connected:
                    self.counters["reconnects"] += 1
                self.connected = False
            await asyncio.sleep(backoff)
            backoff = min(5.0, backoff * 2)

    async def _sender(self, client: Any) -> None:
        while True:
            while self._q:
                topic, payload, retain, qos = self._q[0]
                body = payload.encode() if isinstance(payload, _Lazy) else payload
                await client.publish(self.topics[topic], body, qos=qos, retain=retain)
                self._q.popleft()
                self.counters["published"] += 1
            self._wake.clear()
            await self._wake.wait()

    async def _receiver(self, client: Any, on_command: CommandHandler) -> None:
        async for message in client.messages:
            payload = (
                message.payload if isinstance(message.payload, (bytes, bytearray)) else str(message.payload).encode()
            )
            self.handle_command(bytes(payload), on_command)

    def handle_command(self, payload: bytes, on_command: CommandHandler) -> None:
        try:
            if self.spec.require_auth and not self.address.username:
                raise CommandError("commands need an authenticated broker connection (mqtt require_auth)")
            cmd = parse_command(payload, *self.fence)
            refusal = on_command(cmd)
            if refusal is not None:
                raise CommandError(refusal)
        except CommandError as exc:
            self.counters["rejected"] += 1
            self.log.warning("MQTT command rejected: %s", exc)
            self.event("rejected", str(exc))
            return
        self.counters["commands"] += 1
        self.event("command", cmd.cmd)


class _Lazy:
    """A state sample encoded by the sender task, not by the control tick."""

    __slots__ = ("phase", "tick")

    def __init__(self, tick: Tick, phase: str) -> None:
        self.tick, self.phase = tick, phase

    def encode(self) -> bytes:
        return state_payload(self.tick, self.phase)


async def _first_done(*coros: Awaitable[Any]) -> None:
    tasks = [asyncio.ensure_future(c) for c in coros]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for t in done:
            t.result()
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
