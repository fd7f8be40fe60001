"""``pvtol-mav sitl``: the built-in SITL (the same as ``python -m sitl``)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from sitl.cli import add_arguments

    p = sub.add_parser("sitl", help="run the built-in MAVLink SITL (quad, pvtol or JSBSim F450; PX4 or ArduPilot)",
                       description="The built-in MAVLink vehicle (the same as python -m sitl): a plant, an inner "
                       "loop and a PX4 or ArduPilot emulator on the endpoints given with --connect, in real time, "
                       "sped up or in lockstep with the controller.")  # fmt: skip
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import logging

    from sitl.cli import run as run_sitl

    if not logging.getLogger().handlers or logging.getLogger().level > logging.INFO:
        logging.getLogger().setLevel(logging.INFO)
    return run_sitl(args)
