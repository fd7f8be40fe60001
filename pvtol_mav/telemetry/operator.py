"""The operator's side of the command topic: send one command, signed with the operator's key, and wait for the
vehicle's answer on ``events`` (matched by the command's nonce)."""

from __future__ import annotations

import asyncio
import json
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass

from pvtol_mav.telemetry.auth import sign_command
from pvtol_mav.telemetry.mqtt import BrokerAddress, MqttSpec
from pvtol_mav.telemetry.schema import COMMANDS, SCHEMA_VERSION, CommandError, parse_command

ANSWER_KINDS = ("command", "rejected", "rate_limited")


@dataclass(frozen=True)
class Answer:
    """``kind``: ``command`` (acted on), ``rejected`` or ``rate_limited``; ``reason`` the class of a refusal."""

    kind: str
    detail: str
    reason: str | None = None

    @property
    def accepted(self) -> bool:
        return self.kind == "command"


def command_body(cmd: str, topic: str, key: bytes | None, *, lateral_m: float | None = None,
                 altitude_m: float | None = None,
                 wall: Callable[[], float] = time.time) -> tuple[bytes, str | None]:  # fmt: skip
    """The payload of a command for ``topic``, signed when a key is given, and its nonce (None if unsigned).
    A command the vehicle would refuse for its form is refused here, before anything is sent."""
    if cmd not in COMMANDS:
        raise CommandError(f"cmd must be one of {', '.join(COMMANDS)}, got {cmd!r}")
    if key is not None:
        body, nonce = sign_command(key, topic, cmd, lateral_m=lateral_m, altitude_m=altitude_m, ts_s=wall())
    else:
        doc: dict[str, object] = {"v": SCHEMA_VERSION, "cmd": cmd}
        if lateral_m is not None:
            doc["lateral_m"] = lateral_m
        if altitude_m is not None:
            doc["altitude_m"] = altitude_m
        body, nonce = json.dumps(doc, separators=(",", ":")).encode(), None
        parse_command(body, math.inf, math.inf)  # the form only: the geofence is the vehicle's to check
    return body, nonce


async def send_command(spec: MqttSpec, address: BrokerAddress, cmd: str, *, key: bytes | None,
                       lateral_m: float | None = None, altitude_m: float | None = None,
                       timeout_s: float = 10.0) -> Answer | None:  # fmt: skip
    """Publish ``cmd`` (QoS 1, never retained) to the vehicle of ``spec`` and return its answer, or None when none
    came within ``timeout_s`` [s]. Unsigned (``key`` None), the first answer after it is taken as its own."""
    import aiomqtt

    base = f"{spec.prefix}/{spec.vehicle_id}"
    body, nonce = command_body(cmd, f"{base}/cmd", key, lateral_m=lateral_m, altitude_m=altitude_m)
    tls = spec.tls_context() if address.tls else None
    async with aiomqtt.Client(address.host, address.port, username=spec.username or address.username,
                              password=spec.password or address.password, tls_context=tls, timeout=5,
                              identifier=f"pvtol-operator-{secrets.token_hex(4)}",
                              clean_session=True) as client:  # fmt: skip
        await client.subscribe(f"{base}/events", qos=1)
        await client.publish(f"{base}/cmd", body, qos=1, retain=False)
        try:
            async with asyncio.timeout(timeout_s):
                async for m in client.messages:
                    try:
                        doc = json.loads(bytes(m.payload))
                    except (ValueError, TypeError):
                        continue
                    if not isinstance(doc, dict) or doc.get("kind") not in ANSWER_KINDS:
                        continue
                    if nonce is not None and doc.get("nonce") != nonce:
                        continue
                    return Answer(str(doc["kind"]), str(doc.get("detail", "")), doc.get("reason"))
        except TimeoutError:
            return None
    return None
