"""The package's own exceptions.

Every error the package raises on bad input derives from :class:`PvtolError`; the ones about a bad value also
derive from :class:`ValueError` so that callers who only know the standard library can still catch them.
"""

from __future__ import annotations


class PvtolError(Exception):
    """Base class of every error raised by pvtol-mav."""


class ParameterError(PvtolError, ValueError):
    """A parameter is outside its allowed range; the message names it and the range."""


class InfeasibleGainsError(ParameterError):
    """No gain set satisfies the chapter's constraints (2.53)-(2.57) for the given ``c`` and ``delta``."""
