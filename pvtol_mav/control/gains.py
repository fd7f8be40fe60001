"""Gains of the altitude law (2.8)-(2.10) and the roll law (2.63); the chapter's constraints (2.48)-(2.57).

The chapter's stability argument needs, for some small ``delta > 0`` and with ``phibar = c + 2 delta``:

======  ====================================  ========================================================
name    inequality                            where it comes from
======  ====================================  ========================================================
2.53    a >= 4c + 3 delta  and  a >= 2b + delta  (2.48) a >= 2b + delta, which (2.53) restates for the
                                              smallest b; both are checked because a larger b needs a
                                              larger a
2.54    b >= 2c + delta                       (2.50)
2.55    c + 2 delta <= 1                      (2.49), so that |phi| < 1 where (2.30) holds
2.56    c >= phibar^2 + 2d + delta            (2.51); with the smallest d it reads c >= 7 phibar^2 + 3 delta
2.57    d >= 3 phibar^2 + delta               (2.52)
phibar<1/7  c + 2 delta < 1/7                 the convergence argument after (2.62): phi = 0 is then the
                                              only solution of |phi| <= 7 phi^2
======  ====================================  ========================================================

``Gains.violations(delta)`` lists the names that fail; an empty list means the chapter's proof covers the gains.
Gains outside the proof may still fly (the chapter's experiments were tuned by hand "in the sequence as they
appear in u2"); they are then *tuned*, not *certified*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvtol_mav.errors import InfeasibleGainsError, ParameterError

__all__ = ["Constraint", "Gains"]

#: Defaults of the altitude loop: s^2 + 2 s + 1, a double pole at -1 (normalised), and p of (2.8).
DEFAULT_P = 1.0
DEFAULT_A1 = 2.0
DEFAULT_A2 = 1.0


@dataclass(frozen=True, slots=True)
class Constraint:
    """One of the chapter's inequalities, evaluated: ``lhs >= rhs`` (or ``<=`` / ``<`` as ``relation`` says)."""

    name: str
    text: str
    lhs: float
    rhs: float
    relation: str

    @property
    def ok(self) -> bool:
        """Whether the inequality holds."""
        if self.relation == ">=":
            return self.lhs >= self.rhs
        if self.relation == "<=":
            return self.lhs <= self.rhs
        return self.lhs < self.rhs


def _positive(name: str, value: float, rng: str = "a finite number > 0") -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ParameterError(f"Gains.{name} must be {rng}, got {value!r}")
    return v


def _check_delta(delta: float) -> float:
    v = float(delta)
    if not (math.isfinite(v) and v > 0.0):
        raise ParameterError(f"delta must be a finite number > 0, got {delta!r}")
    return v


@dataclass(frozen=True, slots=True)
class Gains:
    """Saturation levels and gains of the laws, in the chapter's normalised units.

    Attributes
    ----------
    a, b, c, d
        Saturation levels of (2.63), > 0. ``a`` bounds ``|u2|`` (2.13).
    p
        Roll saturation inside the altitude law (2.8), ``0 < p < pi/2`` [rad].
    a1, a2
        Altitude gains of (2.10), > 0, so that ``s^2 + a1 s + a2`` is Hurwitz.
    """

    a: float
    b: float
    c: float
    d: float
    p: float = DEFAULT_P
    a1: float = DEFAULT_A1
    a2: float = DEFAULT_A2

    def __post_init__(self) -> None:
        for name in ("a", "b", "c", "d", "a1", "a2"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        p = float(self.p)
        if not (math.isfinite(p) and 0.0 < p < math.pi / 2):
            raise ParameterError(f"Gains.p must satisfy 0 < p < pi/2 (1.5708) [rad], got {self.p!r}")
        object.__setattr__(self, "p", p)

    def check(self, delta: float) -> list[Constraint]:
        """Evaluate every constraint of (2.53)-(2.57) and ``phibar < 1/7`` for this ``delta`` (> 0)."""
        dl = _check_delta(delta)
        a, b, c, d = self.a, self.b, self.c, self.d
        phibar = c + 2.0 * dl
        return [
            Constraint("2.53", "a >= max(4c + 3delta, 2b + delta)", a, max(4 * c + 3 * dl, 2 * b + dl), ">="),
            Constraint("2.54", "b >= 2c + delta", b, 2 * c + dl, ">="),
            Constraint("2.55", "c + 2delta <= 1", phibar, 1.0, "<="),
            Constraint("2.56", "c >= (c + 2delta)^2 + 2d + delta", c, phibar**2 + 2 * d + dl, ">="),
            Constraint("2.57", "d >= 3(c + 2delta)^2 + delta", d, 3 * phibar**2 + dl, ">="),
            Constraint("phibar<1/7", "c + 2delta < 1/7", phibar, 1.0 / 7.0, "<"),
        ]

    def violations(self, delta: float) -> list[str]:
        """Names of the constraints that fail for this ``delta`` (> 0); empty when the proof covers the gains."""
        return [k.name for k in self.check(delta) if not k.ok]

    def certified(self, delta: float) -> bool:
        """True when :meth:`violations` is empty."""
        return not self.violations(delta)

    @classmethod
    def design(
        cls,
        c: float,
        delta: float,
        *,
        p: float = DEFAULT_P,
        a1: float = DEFAULT_A1,
        a2: float = DEFAULT_A2,
    ) -> Gains:
        """The smallest ``a, b, d`` that satisfy (2.53)-(2.57) for this ``c`` and ``delta``.

        ``d = 3(c + 2delta)^2 + delta`` (2.57), ``b = 2c + delta`` (2.54), ``a = 2b + delta = 4c + 3delta``
        (2.48)/(2.53). ``c`` itself must satisfy (2.55), (2.56) with that ``d``, and ``phibar < 1/7``.

        Raises
        ------
        InfeasibleGainsError
            (a ``ValueError``) naming the inequality that ``c`` and ``delta`` cannot satisfy.
        """
        cc = _positive("c", c)
        dl = _check_delta(delta)
        phibar = cc + 2.0 * dl
        if phibar > 1.0:
            raise InfeasibleGainsError(f"c={c!r}, delta={delta!r} violate (2.55): c + 2delta = {phibar:.6g} > 1")
        if not phibar < 1.0 / 7.0:
            raise InfeasibleGainsError(
                f"c={c!r}, delta={delta!r} violate phibar<1/7: c + 2delta = {phibar:.6g} >= 1/7 = 0.142857"
            )
        d = 3.0 * phibar**2 + dl
        need = phibar**2 + 2.0 * d + dl  # = 7 phibar^2 + 3 delta
        if cc < need:
            raise InfeasibleGainsError(
                f"c={c!r}, delta={delta!r} violate (2.56): c >= 7(c + 2delta)^2 + 3delta = {need:.6g} fails"
            )
        b = 2.0 * cc + dl
        a = max(4 * cc + 3 * dl, 2 * b + dl)  # equal in exact arithmetic; max() keeps the check exact
        return cls(a=a, b=b, c=cc, d=d, p=p, a1=a1, a2=a2)
