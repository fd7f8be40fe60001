"""The optional parts and the extra that installs each (pyproject's optional dependencies): the service itself
needs pymavlink, pyserial, numpy and aiomqtt; a command that needs more says which ``pip install`` brings it."""

from __future__ import annotations

import importlib
from types import ModuleType

from pvtol_mav.errors import PvtolError

__all__ = ["MissingExtraError", "need"]


class MissingExtraError(PvtolError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def need(module: str, extra: str, what: str) -> ModuleType:
    """``module`` imported, or a ``MissingExtraError``: ``what`` (the command or option) needs the ``extra``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        raise MissingExtraError(f"{what} needs {top}, not installed: pip install 'pvtol-mav[{extra}]'") from exc
