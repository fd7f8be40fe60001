"""The ``pvtol-mav`` command line. Errors are one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from pvtol_mav import __version__
from pvtol_mav.cli.common import library_logs
from pvtol_mav.errors import PvtolError

__all__ = ["main"]

VERBOSE = "more log output, Dask's and Optuna's too (-vv: debug; default: warnings only)"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are a single line (``pvtol-mav: error: ...``) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    # the subcommands imported here, not at the top: `python -m sitl` imports pvtol_mav.cli.common alone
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

    parser = _Parser(prog="pvtol-mav", description="The PVTOL nested-saturation controller, simulated and flown.")
    parser.add_argument("--version", action="version", version=f"pvtol-mav {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE)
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
    for p in _subparsers(parser):  # -v after the subcommand too: pvtol-mav tune -v
        p.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS, help=VERBOSE)
    return parser


def _subparsers(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """Every subcommand's parser, nested ones (gains check) included."""
    out: list[argparse.ArgumentParser] = []
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sp in dict.fromkeys(a.choices.values()):
                out += [sp, *_subparsers(sp)]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(int(args.verbose), 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    library_logs(int(args.verbose))
    try:
        rc: int = args.func(args)
    except (PvtolError, ValueError, OSError) as exc:
        print(f"pvtol-mav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return rc
