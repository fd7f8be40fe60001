"""Telemetry out and commands in over MQTT with aiomqtt, off the control path.

The flight calls :meth:`MqttTelemetry.tick`, :meth:`event` and :meth:`status` from its control tick: each only
appends to a bounded deque (the oldest item is dropped, and counted, when it is full) and returns. Events (the
answers to commands among them) have a queue of their own, published before state: a flood of state cannot push
an answer out, and state is what is dropped first. The retained status is one slot, its latest value.

A separate task owns the broker connection: it encodes and publishes what is queued, reconnects with backoff when
the broker goes away, and republishes the retained status when it comes back. It is supervised: an exception in
it is logged with its traceback, counted (``task_restarts``, and ``mqtt_restarts`` in the status) and the
connection started again with backoff. A slow, dead or restarting broker changes nothing in the control period.

Commands go through :class:`~pvtol_mav.telemetry.commands.CommandGate` (retained refused, signatures checked,
rate limit). The client id has a random suffix per process (``pvtol-mav-<id>-<8 hex>``) and a clean session: no
other client can take it over to be handed the service's subscription or queued messages.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import secrets
import socket
import ssl
import time
from collections import deque
from collections.abc import Awaitable
from dataclasses import dataclass, field
from typing import Any

from pvtol_mav.errors import PvtolError
from pvtol_mav.extras import need
from pvtol_mav.offboard.controller import Tick
from pvtol_mav.procs import free_port
from pvtol_mav.telemetry.auth import CommandAuth
from pvtol_mav.telemetry.commands import CommandGate, CommandHandler
from pvtol_mav.telemetry.ratelimit import RateLimitError, TokenBucket
from pvtol_mav.telemetry.schema import event_payload, state_payload, status_payload

_URL = re.compile(
    r"^(?P<scheme>mqtts?)://(?:(?P<user>[^:@/]+)(?::(?P<pw>[^@/]*))?@)?(?P<host>[^:/]+)(?::(?P<port>\d+))?/?$"
)


class MqttConfigError(PvtolError, ValueError):
    """An MQTT URL or option that cannot be used."""


@dataclass(frozen=True)
class MqttSpec:
    """``url``: ``mqtt://[user[:password]@]host[:port]``, ``mqtts://...`` or ``embedded`` (an amqtt broker on
    loopback started in-process). ``username``/``password``: the broker login (instead of one in the URL, which
    the command line would show in ``ps``). ``command_key``: the operator's 32-byte key
    (:mod:`pvtol_mav.telemetry.auth`); with one, only commands signed with it are acted on. ``require_auth``:
    commands must be signed (and a key must be given). ``command_rate_hz``/``command_burst``: the token bucket of
    commands [1/s], [commands]; ``command_window_s``: how far a signed command's timestamp may be from this
    clock [s]."""

    url: str
    prefix: str = "pvtol"
    vehicle_id: str = "1"
    state_rate_hz: float = 10.0
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    require_auth: bool = False
    queue_size: int = 1000
    username: str | None = None
    password: str | None = field(default=None, repr=False)
    command_key: bytes | None = field(default=None, repr=False)
    command_rate_hz: float = 10.0
    command_burst: int = 20
    command_window_s: float = 30.0

    def __post_init__(self) -> None:
        if self.require_auth and self.command_key is None:
            raise MqttConfigError("--mqtt-require-auth: commands must be signed, and no command key is given "
                                  "(--command-key-file FILE, PVTOL_COMMAND_KEY or PVTOL_COMMAND_KEY_FILE)")  # fmt: skip
        if self.command_key is not None and len(self.command_key) != 32:
            raise MqttConfigError(f"the command key must be 32 bytes, got {len(self.command_key)}")
        if not 1.0 <= self.command_window_s <= 3600.0:
            raise MqttConfigError(f"command_window_s must be in [1, 3600] s, got {self.command_window_s!r}")
        try:
            TokenBucket(self.command_rate_hz, self.command_burst)
        except RateLimitError as exc:
            raise MqttConfigError(str(exc)) from exc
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
            port = free_port(socket.SOCK_STREAM)
        self.port = port
        self._broker: Any = None

    async def __aenter__(self) -> EmbeddedBroker:
        Broker = need("amqtt.broker", "broker", "--mqtt embedded").Broker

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


SESSION_STEADY_S = 5.0  # a connection that lasted this long resets the backoff (a crash loop keeps doubling it)
EVENTS_PER_STATE = 8  # under a stream of events, one state message between this many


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
        self.client_id = f"pvtol-mav-{spec.vehicle_id}-{secrets.token_hex(4)}"
        self._events: deque[tuple[bytes, int]] = deque(maxlen=spec.queue_size)
        self._states: deque[_Lazy] = deque(maxlen=spec.queue_size)
        self._status_dirty = False
        self._in_flight = 0  # taken from a queue, its publish not yet acknowledged
        self._wake = asyncio.Event()
        self._last_state_t = -1e18
        self._status: dict[str, Any] = {"online": True, "connected": False, "armed": False, "mode": "",
                                        "phase": "connect", "failsafe": None}  # fmt: skip
        self.counters = {"published": 0, "dropped": 0, "dropped_state": 0, "dropped_events": 0, "reconnects": 0,
                         "refused": 0, "task_restarts": 0}  # fmt: skip
        auth = None
        if spec.command_key is not None:
            auth = CommandAuth(spec.command_key, self.topics["cmd"], spec.command_window_s)
        self.gate = CommandGate(self.event, self.counters, fence=self.fence, auth=auth, require_auth=spec.require_auth,
                                rate_hz=spec.command_rate_hz, burst=spec.command_burst, logger=self.log)  # fmt: skip
        self.connected = False
        self.link_state, self.link_reason, self._link_since = "down", "not connected yet", time.time()

    # ---- the flight's hooks: O(1), no I/O, no await ----------------------------------------------------------
    def tick(self, tick: Tick, phase: str) -> None:
        if tick.state.t_s - self._last_state_t >= 1.0 / self.spec.state_rate_hz - 1e-6:
            self._last_state_t = tick.state.t_s
            if len(self._states) == self._states.maxlen:
                self.counters["dropped"] += 1
                self.counters["dropped_state"] += 1
            self._states.append(_Lazy(tick, phase))
            self._wake.set()

    def event(self, kind: str, detail: str, **extra: Any) -> None:
        if len(self._events) == self._events.maxlen:
            self.counters["dropped"] += 1
            self.counters["dropped_events"] += 1
        self._events.append((event_payload(kind, detail, **extra), 1))
        self._wake.set()

    def status(self, **fields: Any) -> None:
        self._status.update(fields)
        self._status_dirty = True
        self._wake.set()

    def pending(self) -> int:
        """What is queued and not yet published (the status slot counts one)."""
        return len(self._events) + len(self._states) + int(self._status_dirty) + self._in_flight

    def health(self) -> dict[str, Any]:
        """The broker connection as it is: ``state`` up, down or off (no retry can help), since when [s, Unix
        time], why, and how often the task was restarted after an exception."""
        return {"state": self.link_state, "since_wall_s": round(self._link_since, 3), "reason": self.link_reason,
                "task_restarts": self.counters["task_restarts"], "reconnects": self.counters["reconnects"],
                "commands": self.gate.summary()}  # fmt: skip

    def _set_link(self, state: str, reason: str) -> None:
        if state != self.link_state:
            self._link_since = time.time()
        self.link_state, self.link_reason = state, reason

    async def drain(self, timeout_s: float) -> None:
        """Wait until what is queued has been published, while connected, for ``timeout_s`` [s] at most."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout_s):
                while self.pending() and self.connected:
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
        """Publish and listen until cancelled, reconnecting with backoff (0.2 s doubling to 5 s); an exception
        other than the broker's is logged, counted and the connection started again, with the same backoff."""
        import aiomqtt

        backoff = 0.2
        a = self.address
        while True:
            t_connected: float | None = None
            try:
                will = aiomqtt.Will(self.topics["status"], status_payload(**{**self._status, "online": False,
                                    "reason": "the service's MQTT connection ended without a goodbye"}), qos=1,
                                    retain=True)  # fmt: skip
                async with aiomqtt.Client(a.host, a.port, username=self.spec.username or a.username,
                                          password=self.spec.password or a.password, will=will,
                                          tls_context=self._tls(), timeout=5, keepalive=5,
                                          identifier=self.client_id, clean_session=True,
                                          max_queued_incoming_messages=1000) as client:  # fmt: skip
                    self.connected, t_connected = True, time.monotonic()
                    self._set_link("up", f"connected to {a.host}:{a.port}")
                    self.log.info("MQTT connected to %s:%d as %s", a.host, a.port, self.client_id)
                    self._status_dirty = False
                    await self._publish(client, "status", status_payload(**self._status), 1, retain=True)
                    await client.subscribe(self.topics["cmd"], qos=1)
                    _raise_if_cancelled()
                    await _first_done(self._sender(client), self._receiver(client, on_command), self._housekeeping())
            except aiomqtt.MqttError as exc:
                reason = self._hopeless(exc)
                if reason is not None:
                    self.counters["refused"] += 1
                    self._set_link("off", f"broker {a.host}:{a.port} refused: {reason}")
                    self.log.error("MQTT: broker %s:%d refused: %s; telemetry off", a.host, a.port, reason)
                    return
                self._set_link("down", str(exc))
                self.log.warning("MQTT: %s; reconnecting in %.1f s", exc, backoff)
            except Exception as exc:  # a bug must not end the command path: logged, counted, restarted
                self.counters["task_restarts"] += 1
                self._set_link("down", f"the MQTT task failed ({type(exc).__name__}: {exc}); restarted")
                self._status["mqtt_restarts"] = self.counters["task_restarts"]
                self._status_dirty = True
                self.log.exception("MQTT task failed; restarting it in %.1f s", backoff)
            finally:
                if self.connected:
                    self.counters["reconnects"] += 1
                self.connected = False
            if t_connected is not None and time.monotonic() - t_connected >= SESSION_STEADY_S:
                backoff = 0.2
            await asyncio.sleep(backoff)
            backoff = min(5.0, backoff * 2)

    async def _publish(self, client: Any, topic: str, body: bytes, qos: int, retain: bool = False) -> None:
        self._in_flight += 1
        try:
            await client.publish(self.topics[topic], body, qos=qos, retain=retain)
        finally:
            self._in_flight -= 1
        _raise_if_cancelled()
        self.counters["published"] += 1

    async def _publish_next(self, client: Any, since_state: int) -> int:
        """Publish one item, by priority: the status, then events (a state message every
        :data:`EVENTS_PER_STATE`), then state. Returns how many events went out since the last state message."""
        import aiomqtt

        if self._status_dirty:
            self._status_dirty = False
            try:
                await self._publish(client, "status", status_payload(**self._status), 1, retain=True)
            except BaseException:
                self._status_dirty = True
                raise
            return since_state
        if self._events and (since_state < EVENTS_PER_STATE or not self._states):
            item = self._events.popleft()
            try:
                await self._publish(client, "events", item[0], item[1])
            except (aiomqtt.MqttError, asyncio.CancelledError):
                self._events.appendleft(item)  # sent again on the next connection (QoS 1: at least once)
                raise
            return since_state + 1
        lazy = self._states.popleft()  # state is QoS 0: lost with a failed connection, like any QoS 0 message
        await self._publish(client, "state", lazy.encode(), 0)
        return 0

    async def _sender(self, client: Any) -> None:
        since_state = 0
        while True:
            while self.pending():
                since_state = await self._publish_next(client, since_state)
            self._wake.clear()
            await self._wake.wait()

    async def _housekeeping(self) -> None:
        """Once a second: the command counts into the retained status, when they changed."""
        while True:
            summary = self.gate.summary()
            if self._status.get("commands") != summary:
                self.status(commands=summary)
            await asyncio.sleep(1.0)

    async def _receiver(self, client: Any, on_command: CommandHandler) -> None:
        async for message in client.messages:
            payload = message.payload
            if not isinstance(payload, (bytes, bytearray)):
                payload = str(payload).encode()
            self.handle_command(bytes(payload), on_command, retained=bool(message.retain))

    def handle_command(self, payload: bytes, on_command: CommandHandler, *, retained: bool = False) -> None:
        """One message of the command topic: acted on or refused, answered on ``events``; never raises."""
        self.gate.handle(payload, on_command, retained=retained)


class _Lazy:
    """A state sample encoded by the sender task, not by the control tick."""

    __slots__ = ("phase", "tick")

    def __init__(self, tick: Tick, phase: str) -> None:
        self.tick, self.phase = tick, phase

    def encode(self) -> bytes:
        return state_payload(self.tick, self.phase)


def _raise_if_cancelled() -> None:
    """After an await of aiomqtt: on Python 3.11 its ``asyncio.wait_for`` returns the result, and swallows the
    cancellation, when both come at once (cpython gh-86296); the task would then wait on forever."""
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError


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
