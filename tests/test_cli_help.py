"""Every ``pvtol-mav`` subcommand's ``--help`` as a new user reads it: a description, a help line for every option
with its default, one name and one unit per concept across the subcommands, the old spellings still working with
a one-line deprecation message."""

from __future__ import annotations

import argparse

import pytest

from pvtol_mav.cli import build_parser

FLAGS = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._CountAction, argparse._HelpAction,
         argparse._VersionAction)  # fmt: skip


def _commands(p: argparse.ArgumentParser, prefix: str = "pvtol-mav") -> list[tuple[str, argparse.ArgumentParser]]:
    out = []
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                out += [(f"{prefix} {name}", sp), *_commands(sp, f"{prefix} {name}")]
    return out


COMMANDS = _commands(build_parser())


def _options(p: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in p._actions if not isinstance(a, argparse._SubParsersAction) and a.help != argparse.SUPPRESS]


def test_every_subcommand_is_there() -> None:
    names = {n.split(" ", 1)[1] for n, _ in COMMANDS}
    for cmd in ("simulate", "gains", "gains check", "sitl", "fly", "demo", "serve", "monitor", "plot", "campaign",
                "tune", "command", "health", "fuzz"):  # fmt: skip
        assert cmd in names


@pytest.mark.parametrize(("name", "parser"), COMMANDS, ids=[n for n, _ in COMMANDS])
def test_every_subcommand_has_a_description_and_every_option_help_with_its_default(
    name: str, parser: argparse.ArgumentParser
) -> None:
    assert parser.description and len(parser.description) > 20, f"{name} has no description"
    for a in _options(parser):
        label = f"{name} {'/'.join(a.option_strings) or a.dest}"
        assert a.help and a.help.strip(), f"{label} has no help"
        if isinstance(a, FLAGS) or not a.option_strings or a.required:
            continue
        assert "default" in a.help.lower(), f"{label}: its help does not say its default ({a.help!r})"
    parser.format_help()  # every help string formats (a stray % would raise here)


def _option_names() -> dict[str, set[str]]:
    """Each option's long name -> the subcommands that have it."""
    seen: dict[str, set[str]] = {}
    for name, p in COMMANDS:
        for a in _options(p):
            for o in a.option_strings:
                if o.startswith("--"):
                    seen.setdefault(o, set()).add(name)
    return seen


def test_one_name_and_one_unit_per_concept() -> None:
    seen = _option_names()
    # the unit in the name where the subcommands meet: a latency in ms, the plant's epsilon in m
    for old in ("--mavlink", "--prefix", "--latency", "--jitter", "--ekf-ready"):
        assert old not in seen, f"{old} is still shown by {seen[old]}"
    assert {"pvtol-mav sitl", "pvtol-mav fly", "pvtol-mav serve"} <= seen["--connect"]
    assert {"pvtol-mav sitl", "pvtol-mav tune", "pvtol-mav simulate"} <= seen["--eps-m"]
    assert {"pvtol-mav sitl", "pvtol-mav tune"} <= seen["--latency-ms"]
    assert {"pvtol-mav monitor", "pvtol-mav fly", "pvtol-mav command"} <= seen["--mqtt-prefix"]
    # simulate's --eps is the chapter's normalised epsilon, and says so
    sim = dict(COMMANDS)["pvtol-mav simulate"]
    eps = next(a for a in sim._actions if "--eps" in a.option_strings)
    assert eps.help and "normalised" in eps.help


@pytest.mark.parametrize(
    ("argv", "dest", "value", "message"),
    [
        (["sitl", "--mavlink", "udpout://127.0.0.1:1"], "connect", ["udpout://127.0.0.1:1"], "use --connect"),
        (["sitl", "--latency", "0.05"], "latency_ms", 50.0, "--latency 0.05 is --latency-ms 50"),
        (["sitl", "--jitter", "0.01"], "jitter_ms", 10.0, "use --jitter-ms"),
        (["sitl", "--eps", "0.2"], "eps_m", 0.2, "use --eps-m"),
        (["sitl", "--ekf-ready", "3"], "boot_s", 3.0, "use --boot-s"),
        (["monitor", "--mqtt", "mqtt://h", "--prefix", "fleet"], "mqtt_prefix", "fleet", "use --mqtt-prefix"),
    ],
)
def test_the_old_spellings_still_work_and_say_once_what_to_write(
    argv: list[str], dest: str, value: object, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == pytest.approx(value) if isinstance(value, float) else getattr(args, dest) == value
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "deprecated" in err[0] and message in err[0], err


def test_the_sitl_endpoints_old_and_new_spellings_add_up(capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(["sitl", "--connect", "udpout://127.0.0.1:1", "--mavlink", "tcpin://0.0.0.0:2"])
    assert args.connect == ["udpout://127.0.0.1:1", "tcpin://0.0.0.0:2"]
    assert build_parser().parse_args(["sitl"]).connect is None


def test_verbose_after_the_subcommand_too() -> None:
    assert build_parser().parse_args(["gains", "design", "--c", "0.1", "-v"]).verbose == 1
    assert build_parser().parse_args(["-vv", "simulate"]).verbose == 2
