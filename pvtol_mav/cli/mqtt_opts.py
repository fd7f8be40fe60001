"""The MQTT secrets of the command line: the broker password and the operator's command key, from files or the
environment, never from argv (where ``ps`` shows them to every user of the machine)."""

from __future__ import annotations

import argparse
import os
import re
from collections.abc import Mapping

from pvtol_mav.telemetry.auth import load_command_key, read_secret_file
from pvtol_mav.telemetry.mqtt import MqttConfigError

USERNAME_ENV = "PVTOL_MQTT_USERNAME"
PASSWORD_ENV = "PVTOL_MQTT_PASSWORD"
PASSWORD_FILE_ENV = "PVTOL_MQTT_PASSWORD_FILE"
_PASSWORD_IN_URL = re.compile(r"^mqtts?://[^:@/]+:[^@/]*@")


def add_secret_options(p: argparse.ArgumentParser, *, command_key: bool = True) -> None:
    p.add_argument(
        "--mqtt-password-file",
        metavar="FILE",
        help=f"the broker login's password (mode 0600); or ${PASSWORD_ENV}, ${PASSWORD_FILE_ENV} (default: none)",
    )
    if command_key:
        p.add_argument("--command-key-file", metavar="FILE",
                       help="the operator's command key (64 hex, mode 0600); or $PVTOL_COMMAND_KEY / "
                            "$PVTOL_COMMAND_KEY_FILE (default: none)")  # fmt: skip


def refuse_password_in_url(url: str) -> None:
    if _PASSWORD_IN_URL.match(url):
        raise MqttConfigError("the MQTT password is in the --mqtt URL, where `ps` shows it to every user: give only "
                              f"the user in the URL and the password with --mqtt-password-file FILE or "
                              f"${PASSWORD_ENV}")  # fmt: skip


def broker_username(args: argparse.Namespace, env: Mapping[str, str] | None = None) -> str | None:
    """The broker login from ``$PVTOL_MQTT_USERNAME`` when the URL names none (compose sets it so)."""
    env = os.environ if env is None else env
    url = str(getattr(args, "mqtt", "") or "")
    if re.match(r"^mqtts?://[^@/]+@", url):
        return None
    return env.get(USERNAME_ENV) or None


def broker_password(args: argparse.Namespace, env: Mapping[str, str] | None = None) -> str | None:
    env = os.environ if env is None else env
    path = getattr(args, "mqtt_password_file", None) or env.get(PASSWORD_FILE_ENV)
    if path:
        raw = read_secret_file(path, "MQTT password")
        try:
            return raw.decode("utf-8").rstrip("\r\n")
        except UnicodeDecodeError as exc:
            raise MqttConfigError(f"the MQTT password file {path} is not UTF-8") from exc
    return env.get(PASSWORD_ENV) or None


def command_key(args: argparse.Namespace) -> bytes | None:
    return load_command_key(getattr(args, "command_key_file", None))
