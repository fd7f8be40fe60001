"""Generates the reference pages when the site is built (mkdocs-gen-files): the configuration from its spec
dataclasses (``pvtol_mav.config_reference``), the command line from its argparse parser
(``pvtol_mav.cli.build_parser``). Nothing here is written by hand, so neither page can drift from the code."""

from __future__ import annotations

import argparse
from typing import Any

import mkdocs_gen_files

from pvtol_mav import config_reference
from pvtol_mav.cli import build_parser


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(action: argparse.Action) -> str:
    d = action.default
    if d is None or d is argparse.SUPPRESS or (action.nargs == 0 and d is False):
        return ""
    if isinstance(d, (list, tuple)):
        return "`" + " ".join(str(v) for v in d) + "`"
    return f"`{d}`"


def _name(action: argparse.Action, parser: argparse.ArgumentParser) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    fmt = parser._get_formatter()
    return "`" + fmt._format_action_invocation(action).replace(", ", "`, `") + "`"


def _help(action: argparse.Action, parser: argparse.ArgumentParser) -> str:
    if not action.help:
        return ""
    text = parser._get_formatter()._expand_help(action)
    if action.choices is not None and not isinstance(action.choices, dict):
        choices = ", ".join(f"`{c}`" for c in action.choices)
        text = f"{text} (one of {choices})" if text else f"one of {choices}"
    if action.required:
        text += " (required)"
    return text


def _options(parser: argparse.ArgumentParser) -> list[str]:
    rows = ["| option | default | what it does |", "|---|---|---|"]
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        rows.append(f"| {_name(a, parser)} | {_cell(_default(a))} | {_cell(_help(a, parser))} |")
    return rows


def cli_markdown() -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps: dict[str, Any] = {a.dest: a.help for a in sub._choices_actions}
    out = ["# Command-line reference", "",
           f"`{parser.prog}`: {parser.description} Errors are one line on stderr, `pvtol-mav: error: …`, with "
           "exit code 2. This page is generated from the command's own parser when the site is built; "
           "`pvtol-mav SUBCOMMAND --help` shows the same.", "",
           "## Options of every subcommand", "", "Given before the subcommand: `pvtol-mav -v fly …`.", "",
           *_options(parser), "", "## Subcommands", "",
           "| subcommand | what it does |", "|---|---|"]  # fmt: skip
    out += [f"| [`{name}`](#{name}) | {_cell(helps.get(name) or '')} |" for name in sub.choices]
    out.append("")
    for name, p in sub.choices.items():
        out += [f"## `{name}` {{#{name}}}", ""]
        about = p.description or helps.get(name) or ""
        if about:
            out += [about, ""]
        out += ["```text", p.format_usage().strip(), "```", ""]
        out += [*_options(p), ""]
    return "\n".join(out)


with mkdocs_gen_files.open("reference/configuration.md", "w") as f:
    f.write(config_reference.markdown())
with mkdocs_gen_files.open("reference/cli.md", "w") as f:
    f.write(cli_markdown())
