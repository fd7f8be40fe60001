"""The PVTOL model (2.1), the Olfati-Saber coordinates (2.5)-(2.7) and the SI <-> normalised scaling. Pure."""

from pvtol_mav.model.coordinates import from_bar, to_bar, u1_from_bar, u1_to_bar
from pvtol_mav.model.dynamics import IPHI, IPHID, IX, IXD, IY, IYD, STATE_NAMES, pvtol_rhs
from pvtol_mav.model.units import STANDARD_GRAVITY, Scaling

__all__ = [
    "IPHI",
    "IPHID",
    "IX",
    "IXD",
    "IY",
    "IYD",
    "STANDARD_GRAVITY",
    "STATE_NAMES",
    "Scaling",
    "from_bar",
    "pvtol_rhs",
    "to_bar",
    "u1_from_bar",
    "u1_to_bar",
]
