"""Closed-loop numerical simulation of the chapter's PVTOL under its laws. Pure: numbers in, numbers out."""

from pvtol_mav.sim.result import SimResult
from pvtol_mav.sim.simulate import simulate

__all__ = ["SimResult", "simulate"]
