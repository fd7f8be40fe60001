"""Shared fixtures: gain sets used across the tests."""

from __future__ import annotations

import pytest

from pvtol_mav.control import Gains


@pytest.fixture
def certified() -> Gains:
    """The largest certified c for delta = 1e-3 rounded down (Gains.design(0.13, 1e-3)): violations empty."""
    gains = Gains.design(0.13, 1e-3)
    assert gains.violations(1e-3) == []
    return gains


@pytest.fixture
def tuned() -> Gains:
    """Hand-tuned gains outside the proof, in the spirit of the chapter's experiments."""
    return Gains(a=2.0, b=1.0, c=0.5, d=0.25)
