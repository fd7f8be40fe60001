"""What the subcommands share: deprecated option spellings, progress bars on stderr, the libraries' log levels.

Light to import (``python -m sitl`` uses it too): no subcommand, no Dask, no tqdm until a bar is made."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from typing import Any, TextIO

__all__ = ["add_deprecated", "library_logs", "progress_bar", "shows_progress"]

# the libraries whose INFO lines drown a command's own output: quiet unless -v
NOISY_LOGGERS = ("distributed", "dask", "optuna", "tornado", "bokeh")


class _Deprecated(argparse.Action):
    """An old spelling: stores into the new option's ``dest`` (times ``scale``) and says once, on one stderr
    line, what to write instead."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, new: str, scale: float | None = None,
                 **kwargs: Any) -> None:  # fmt: skip
        self.new = new
        self.scale = scale
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        said = ""
        if self.scale is not None:
            old = " ".join(f"{v:g}" for v in values) if isinstance(values, list) else f"{values:g}"
            values = [v * self.scale for v in values] if isinstance(values, list) else values * self.scale
            new = " ".join(f"{v:g}" for v in values) if isinstance(values, list) else f"{values:g}"
            said = f" ({option_string} {old} is {self.new} {new})"
        print(f"{parser.prog}: {option_string} is deprecated, use {self.new}{said}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_deprecated(p: argparse.ArgumentParser, old: str, new: str, *, dest: str | None = None,
                   scale: float | None = None, append: bool = False, **kwargs: Any) -> None:  # fmt: skip
    """``old`` kept working as a hidden alias of ``new`` (its ``dest``), with a one-line deprecation message;
    ``scale`` converts the old unit to the new one (``--latency`` [s] to ``--latency-ms``: 1000); ``append``:
    the new option is repeatable."""
    dest = dest or new.lstrip("-").replace("-", "_")
    if append:
        p.add_argument(old, dest=dest, action=_DeprecatedAppend, new=new, help=argparse.SUPPRESS,
                       default=argparse.SUPPRESS, **kwargs)  # fmt: skip
    else:
        p.add_argument(old, dest=dest, action=_Deprecated, new=new, scale=scale, help=argparse.SUPPRESS,
                       default=argparse.SUPPRESS, **kwargs)  # fmt: skip


class _DeprecatedAppend(_Deprecated):
    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        print(f"{parser.prog}: {option_string} is deprecated, use {self.new}", file=sys.stderr)
        items = list(getattr(namespace, self.dest, None) or [])
        items.append(values)
        setattr(namespace, self.dest, items)


def shows_progress(quiet: bool = False, stream: TextIO | None = None) -> bool:
    """A progress bar only on a terminal, and not with ``--quiet``: piped output and logs stay clean."""
    s = sys.stderr if stream is None else stream
    return not quiet and s.isatty()


def progress_bar(total: float | None, desc: str, *, quiet: bool = False, unit: str = "it", **kwargs: Any) -> Any:
    """A tqdm bar on stderr, disabled when stderr is not a terminal or with ``--quiet``."""
    from tqdm import tqdm

    kwargs.setdefault("delay", 0.5)  # nothing for a job that ends at once
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not shows_progress(quiet),
                dynamic_ncols=True, leave=False, **kwargs)  # fmt: skip


def library_logs(verbose: int) -> None:
    """Dask's, Optuna's (and their servers') loggers at WARNING, or INFO with ``-v``, DEBUG with ``-vv``. Called
    after they are imported: ``distributed`` sets its own level to INFO on import."""
    level = logging.WARNING if verbose <= 0 else logging.INFO if verbose == 1 else logging.DEBUG
    # the embedded cluster's worker processes read theirs from the environment when they import distributed
    os.environ["DASK_LOGGING__DISTRIBUTED"] = logging.getLevelName(level).lower()
    for name in NOISY_LOGGERS:
        logging.getLogger(name).setLevel(level)
    if "optuna" in sys.modules:
        import optuna

        optuna.logging.set_verbosity(level)
