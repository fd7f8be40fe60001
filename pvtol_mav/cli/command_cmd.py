"""``pvtol-mav command``: the operator sends one command, signed with the operator's key, and sees the answer."""

from __future__ import annotations

import argparse
import asyncio

from pvtol_mav.cli.mqtt_opts import (
    add_secret_options,
    broker_password,
    broker_username,
    command_key,
    refuse_password_in_url,
)
from pvtol_mav.telemetry.schema import COMMANDS

NO_ANSWER = 3


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    c = sub.add_parser("command", help="send a command to a vehicle over MQTT, signed with the operator's key",
                       description="Send one command to a vehicle's serve or fly over MQTT, signed with the "
                       "operator's key, and print its answer: exit 0 acted on, 1 refused, 3 no answer.")  # fmt: skip
    c.add_argument("cmd", choices=COMMANDS, help="the command: " + ", ".join(COMMANDS))
    c.add_argument("--lateral", type=float, metavar="M",
                   help="for target: the lateral position [m] (default: the reference's, unchanged)")  # fmt: skip
    c.add_argument("--altitude", type=float, metavar="M",
                   help="for target: the altitude [m] (default: the reference's, unchanged)")  # fmt: skip
    c.add_argument("--mqtt", required=True, metavar="URL",
                   help="the broker: mqtt://[user@]host[:port] or mqtts://... (required)")  # fmt: skip
    c.add_argument("--mqtt-id", default="1", help="the vehicle id in pvtol/<id>/... (default 1)")
    c.add_argument("--mqtt-prefix", default="pvtol", help="topic prefix (default pvtol)")
    c.add_argument("--mqtt-ca", metavar="FILE", help="CA file for mqtts:// (default: the system's)")
    c.add_argument("--mqtt-cert", metavar="FILE", help="client certificate for mqtts:// (default: none)")
    c.add_argument("--mqtt-key", metavar="FILE", help="client key for mqtts:// (default: none)")
    add_secret_options(c)
    c.add_argument("--unsigned", action="store_true", help="send it unsigned (a vehicle with no command key)")
    c.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wait this long for the answer [s] (default 10)")  # fmt: skip
    c.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    """0: acted on; 1: refused (the reason is printed); 3: no answer within ``--timeout``."""
    from pvtol_mav.telemetry.mqtt import MqttSpec, broker_address
    from pvtol_mav.telemetry.operator import send_command

    refuse_password_in_url(args.mqtt)
    key = None if args.unsigned else command_key(args)
    if key is None and not args.unsigned:
        raise ValueError("no command key: --command-key-file FILE, PVTOL_COMMAND_KEY or PVTOL_COMMAND_KEY_FILE "
                         "(or --unsigned, for a vehicle that has none)")  # fmt: skip
    if not 0.1 <= args.timeout <= 600:
        raise ValueError(f"--timeout must be in [0.1, 600] s, got {args.timeout}")
    spec = MqttSpec(args.mqtt, prefix=args.mqtt_prefix, vehicle_id=args.mqtt_id, ca_file=args.mqtt_ca,
                    cert_file=args.mqtt_cert, key_file=args.mqtt_key, username=broker_username(args),
                    password=broker_password(args))  # fmt: skip
    answer = asyncio.run(send_command(spec, broker_address(spec.url), args.cmd, key=key, lateral_m=args.lateral,
                                      altitude_m=args.altitude, timeout_s=args.timeout))  # fmt: skip
    if answer is None:
        print(f"no answer from vehicle {args.mqtt_id} within {args.timeout:g} s (is it online? see its status)")
        return NO_ANSWER
    print(("acted on: " if answer.accepted else f"refused ({answer.reason or answer.kind}): ") + answer.detail)
    return 0 if answer.accepted else 1


__all__ = ["register"]
