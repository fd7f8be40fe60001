"""The ``pvtol-mav`` command line. Errors are one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from pvtol_mav import __version__
from pvtol_mav.cli import (
    campaign_cmd,
    command_cmd,
    fly_cmd,
    gains_cmd,
    install_cmd,
    serve_cmd,
    simulate_cmd,
    sitl_cmd,
    tune_cmd,
)
from pvtol_mav.errors import PvtolError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are a single line (``pvtol-mav: error: ...``) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pvtol-mav", description="The PVTOL nested-saturation controller, simulated and flown.")
    parser.add_argument("--version", action="version", version=f"pvtol-mav {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    simulate_cmd.register(sub)
    gains_cmd.register(sub)
    sitl_cmd.register(sub)
    fly_cmd.register(sub)
    serve_cmd.register(sub)
    command_cmd.register(sub)
    campaign_cmd.register(sub)
    tune_cmd.register(sub)
    install_cmd.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(int(args.verbose), 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        rc: int = args.func(args)
    except (PvtolError, ValueError, OSError) as exc:
        print(f"pvtol-mav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return rc
