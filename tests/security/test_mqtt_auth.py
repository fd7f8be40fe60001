"""Commands signed with the operator's key: a stranger's, a forged, a replayed, a stale or a re-addressed command
is refused, counted and answered, and never reaches the vehicle; secrets never come from argv."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from pvtol_mav.telemetry.auth import CommandAuth, SecretError, load_command_key, mac_of, sign_command
from pvtol_mav.telemetry.commands import CommandGate
from pvtol_mav.telemetry.mqtt import MqttConfigError, MqttSpec
from pvtol_mav.telemetry.schema import Command
from tests.security.harness import ROOT, endpoint, key_file, listening, publish, until
from tests.telemetry.harness import mosquitto

TOPIC = "pvtol/a1/cmd"
NOW = 1_765_000_000.0


class Clock:
    def __init__(self) -> None:
        self.wall, self.mono = NOW, 100.0


def gate(key: bytes | None, clock: Clock, **kw: Any) -> tuple[CommandGate, list[tuple[str, str, dict[str, Any]]],
                                                                list[Command]]:  # fmt: skip
    answers: list[tuple[str, str, dict[str, Any]]] = []
    acted: list[Command] = []
    auth = CommandAuth(key, TOPIC, 30.0) if key is not None else None
    g = CommandGate(lambda kind, detail, **extra: answers.append((kind, detail, extra)), {}, fence=(10.0, 10.0),
                    auth=auth, wall=lambda: clock.wall, mono=lambda: clock.mono, **kw)  # fmt: skip

    def handle(body: bytes, **k: Any) -> None:
        g.handle(body, lambda c: acted.append(c) or None, **k)  # type: ignore[func-returns-value]

    g.send = handle  # type: ignore[attr-defined]
    return g, answers, acted


KEY = bytes(range(32))


def signed(cmd: str = "land", *, key: bytes = KEY, topic: str = TOPIC, ts: float = NOW, **kw: Any) -> bytes:
    return sign_command(key, topic, cmd, ts_s=ts, **kw)[0]


def test_a_signed_command_is_acted_on_and_answered_with_its_nonce() -> None:
    clock = Clock()
    g, answers, acted = gate(KEY, clock)
    body, nonce = sign_command(KEY, TOPIC, "target", lateral_m=1.5, ts_s=NOW)
    g.send(body)  # type: ignore[attr-defined]
    assert [(c.cmd, c.lateral_m, c.nonce) for c in acted] == [("target", 1.5, nonce)]
    assert answers == [("command", "target", {"nonce": nonce})]
    assert g.counters["commands"] == 1 and g.counters["rejected"] == 0


FORGED = json.dumps({"v": 1, "signed": json.dumps({"v": 1, "cmd": "takeoff", "ts": NOW, "nonce": "0" * 20}),
                     "mac": "0" * 64}).encode()  # fmt: skip


@pytest.mark.parametrize(
    ("body", "says"),
    [
        (b'{"v":1,"cmd":"takeoff"}', "must be signed"),  # a stranger's plain command
        (signed("takeoff", key=bytes(32)), "bad signature"),  # signed with another key
        (signed("takeoff", topic="pvtol/b2/cmd"), "bad signature"),  # signed for another vehicle
        (FORGED, "bad signature"),  # a made-up MAC
        (signed().replace(b"land", b"abort"), "bad signature"),  # the signed text changed after signing
        (json.dumps({"v": 1, "signed": "{}", "mac": "zz"}).encode(), "bad signature"),
        (json.dumps({"v": True, "signed": "{}", "mac": "0" * 64}).encode(), "schema version"),
        (json.dumps({"v": 1, "signed": ["x"], "mac": "0" * 64}).encode(), "a signed command is"),
        (json.dumps({"v": 1, "signed": "{}", "mac": "0" * 64, "cmd": "takeoff"}).encode(), "a signed command is"),
    ],
    # ids of their own: a signed body holds a random nonce, and xdist's workers must collect the same names
    ids=[
        "plain",
        "other-key",
        "other-vehicle",
        "made-up-mac",
        "text-changed",
        "short-mac",
        "bool-version",
        "signed-not-text",
        "signed-and-plain",
    ],
)
def test_a_strangers_or_a_forged_command_is_refused(body: bytes, says: str) -> None:
    clock = Clock()
    g, answers, acted = gate(KEY, clock)
    g.send(body)  # type: ignore[attr-defined]
    assert acted == []
    ((kind, detail, extra),) = answers
    assert kind == "rejected" and says in detail
    assert extra["reason"] in ("unauthenticated", "invalid")
    assert g.counters["rejected"] == 1 and g.counters["commands"] == 0


def test_a_replayed_command_is_refused_and_the_nonce_is_spent_only_by_a_good_signature() -> None:
    clock = Clock()
    g, answers, acted = gate(KEY, clock)
    body, nonce = sign_command(KEY, TOPIC, "land", ts_s=NOW)
    # a forger who saw the nonce sends it first with a bad MAC: that must not spend it
    forged = json.loads(body)
    forged["mac"] = mac_of(bytes(32), TOPIC, forged["signed"].encode())
    g.send(json.dumps(forged).encode())  # type: ignore[attr-defined]
    g.send(body)  # type: ignore[attr-defined]
    clock.wall += 10.0
    clock.mono += 10.0
    g.send(body)  # type: ignore[attr-defined]  # the same command again, within the window: a replay
    assert len(acted) == 1
    assert [(k, e.get("reason")) for k, _, e in answers] == [("rejected", "unauthenticated"), ("command", None),
                                                             ("rejected", "replay")]  # fmt: skip
    assert answers[2][2]["nonce"] == nonce
    assert g.counters["rejected_replay"] == 1 and g.counters["rejected_unauthenticated"] == 1
    # later than the window, the replay is refused by its timestamp (the nonce is forgotten by then)
    clock.wall += 60.0
    g.send(body)  # type: ignore[attr-defined]
    assert answers[-1][2]["reason"] == "stale" and len(acted) == 1


@pytest.mark.parametrize(("age_s", "ok"), [(-31.0, False), (-29.0, True), (0.0, True), (29.0, True), (31.0, False),
                                           (3600.0, False), (-1e9, False)])  # fmt: skip
def test_a_command_outside_the_window_is_stale(age_s: float, ok: bool) -> None:
    clock = Clock()
    g, answers, acted = gate(KEY, clock)
    g.send(signed(ts=NOW - age_s))  # type: ignore[attr-defined]
    assert bool(acted) is ok
    if not ok:
        assert answers[0][2]["reason"] == "stale" and g.counters["rejected_stale"] == 1
        assert ("old" if age_s > 0 else "in the future") in answers[0][1]


def test_poison_inside_a_good_signature_is_refused_with_the_nonce() -> None:
    """The operator's own client gone wrong: a deep or non-finite command, signed, is refused for its content
    (``malformed``) and answered with its nonce so that the sender hears why."""
    clock = Clock()
    g, answers, acted = gate(KEY, clock)
    nonce = "ab" * 16
    for inner in ('{"v":1,"cmd":"target","lateral_m":' + "9" * 400 + f',"ts":{NOW},"nonce":"{nonce}"}}',
                  '{"v":1,"cmd":"land","x":[[[[[[1]]]]]],' + f'"ts":{NOW},"nonce":"{nonce}"}}'):  # fmt: skip
        g.send(json.dumps({"v": 1, "signed": inner, "mac": mac_of(KEY, TOPIC, inner.encode())}).encode())  # type: ignore[attr-defined]
    assert acted == []
    assert [(e["reason"], e.get("nonce")) for _, _, e in answers] == [("malformed", nonce), ("malformed", nonce)]


def test_without_a_key_a_signed_command_is_refused_and_require_auth_needs_a_key() -> None:
    clock = Clock()
    g, answers, acted = gate(None, clock)
    g.send(signed())  # type: ignore[attr-defined]
    assert acted == [] and "no command key" in answers[0][1]
    with pytest.raises(MqttConfigError, match="no command key"):
        MqttSpec("mqtt://127.0.0.1", require_auth=True)
    with pytest.raises(MqttConfigError, match="32 bytes"):
        MqttSpec("mqtt://127.0.0.1", command_key=b"short")
    assert "command_key" not in repr(MqttSpec("mqtt://127.0.0.1", command_key=KEY, password="pw"))
    assert "pw" not in repr(MqttSpec("mqtt://127.0.0.1", password="pw"))


def test_key_from_a_file_of_its_owner_or_the_environment(tmp_path: Path) -> None:
    path, key = key_file(tmp_path)
    assert load_command_key(path, env={}) == key
    assert load_command_key(None, env={"PVTOL_COMMAND_KEY_FILE": str(path)}) == key
    assert load_command_key(None, env={"PVTOL_COMMAND_KEY": key.hex()}) == key
    assert load_command_key(None, env={}) is None
    path.chmod(0o644)
    with pytest.raises(SecretError, match="readable by others"):
        load_command_key(path, env={})
    bad = tmp_path / "bad.key"
    bad.write_text("not a key\n")
    bad.chmod(0o600)
    with pytest.raises(SecretError, match="64 hex characters"):
        load_command_key(bad, env={})


def test_a_strangers_command_over_a_broker_never_reaches_the_vehicle(tmp_path: Path) -> None:
    """Over a real mosquitto open to anyone (the worst case): with the key set, a stranger's takeoff, abort and
    target are refused as unauthenticated, counted and answered; the operator's signed land is acted on."""
    key = bytes(range(32))

    async def scenario(port: int) -> tuple[Any, Any]:
        spec = MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="a1", command_key=key, require_auth=True)
        async with endpoint(spec) as ep, listening(port, "pvtol/a1/events") as lis:
            await publish(port, TOPIC, b'{"v":1,"cmd":"takeoff"}', b'{"v":1,"cmd":"abort"}',
                          b'{"v":1,"cmd":"target","lateral_m":3}', signed("takeoff", key=bytes(32)),
                          identifier="anybody")  # fmt: skip
            body, nonce = sign_command(key, TOPIC, "land", ts_s=__import__("time").time())
            await publish(port, TOPIC, body)
            await until(lambda: any(e.get("nonce") == nonce for e in lis.events()), "the operator's land answered")
            return ep, lis

    with mosquitto(tmp_path) as broker:
        ep, lis = asyncio.run(scenario(broker.port))
    assert [c.cmd for c in ep.acted] == ["land"]
    assert [e["reason"] for e in lis.events("rejected")] == ["unauthenticated"] * 4
    assert lis.events("command")[0]["detail"] == "land"
    assert ep.telemetry.counters["rejected_unauthenticated"] == 4 and ep.telemetry.counters["commands"] == 1


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pvtol_mav", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})  # fmt: skip


def test_the_operator_sends_a_signed_command_with_the_cli(tmp_path: Path) -> None:
    """``pvtol-mav command``: signed with the key file, acted on (exit 0); with another key, refused (exit 1);
    with no key, an error before anything is sent (exit 2)."""
    path, key = key_file(tmp_path)
    other, _ = key_file(tmp_path, "other.key")

    async def scenario(port: int) -> tuple[Any, list[subprocess.CompletedProcess[str]]]:
        spec = MqttSpec(f"mqtt://127.0.0.1:{port}", vehicle_id="c1", command_key=key)
        url = f"mqtt://127.0.0.1:{port}"
        async with endpoint(spec) as ep:
            runs = [await asyncio.to_thread(_cli, "command", "target", "--lateral", "1.5", "--mqtt", url, "--mqtt-id",
                                            "c1", "--command-key-file", str(path)),
                    await asyncio.to_thread(_cli, "command", "land", "--mqtt", url, "--mqtt-id", "c1",
                                            "--command-key-file", str(other)),
                    await asyncio.to_thread(_cli, "command", "land", "--mqtt", url, "--mqtt-id", "c1",
                                            env={"PVTOL_COMMAND_KEY": key.hex()}),
                    await asyncio.to_thread(_cli, "command", "land", "--mqtt", url, "--mqtt-id", "c1",
                                            env={"PVTOL_COMMAND_KEY": "", "PVTOL_COMMAND_KEY_FILE": ""})]  # fmt: skip
            return ep, runs

    with mosquitto(tmp_path) as broker:
        ep, (good, wrong, from_env, nokey) = asyncio.run(scenario(broker.port))
    assert good.returncode == 0 and "acted on: target" in good.stdout, good.stdout + good.stderr
    assert wrong.returncode == 1 and "bad signature" in wrong.stdout, wrong.stdout + wrong.stderr
    assert from_env.returncode == 0 and "acted on: land" in from_env.stdout, from_env.stdout + from_env.stderr
    assert nokey.returncode == 2 and "no command key" in nokey.stderr
    assert [(c.cmd, c.lateral_m) for c in ep.acted] == [("target", 1.5), ("land", None)]


def test_no_secret_on_the_command_line(tmp_path: Path) -> None:
    """A password inside the --mqtt URL is refused (``ps`` shows argv to every user); there is no option that
    takes a key or a password itself, only files and the environment; --mqtt-require-auth with no key is an error
    before anything flies."""
    for sub in (["fly", "--connect", "udpin://127.0.0.1:1"], ["serve", "--connect", "udpin://127.0.0.1:1"],
                ["monitor"], ["command", "land", "--unsigned"]):  # fmt: skip
        p = _cli(*sub, "--mqtt", "mqtt://operator:hunter2@127.0.0.1:1")
        assert p.returncode == 2 and "password is in the --mqtt URL" in p.stderr, (sub, p.stderr)
    no_key = {"PVTOL_COMMAND_KEY": "", "PVTOL_COMMAND_KEY_FILE": ""}
    p = _cli("fly", "--connect", "udpin://127.0.0.1:1", "--mqtt", "mqtt://127.0.0.1:1", "--mqtt-require-auth",
             env=no_key)  # fmt: skip
    assert p.returncode == 2 and "--mqtt-require-auth: commands must be signed" in p.stderr, p.stderr
    helps = "".join(_cli(c, "--help").stdout for c in ("fly", "serve", "command", "monitor"))
    assert "--mqtt-password-file" in helps and "--command-key-file" in helps
    assert "--mqtt-password " not in helps and "--command-key " not in helps
