"""The chapter's control math, pure: saturation (2.9), gains and their constraints (2.48)-(2.57), the laws
(2.8)-(2.10) and (2.63), references, derivative estimators. Floats and numpy arrays alike; no I/O, no clock."""

from pvtol_mav.control.estimators import (
    ESTIMATORS,
    AlphaBeta,
    BackwardDifference,
    DerivativeEstimator,
    FilteredDerivative,
    make_estimator,
)
from pvtol_mav.control.gains import Constraint, Gains
from pvtol_mav.control.laws import (
    altitude_law,
    altitude_law_tracking,
    roll_feedforward,
    roll_law,
    roll_law_tracking,
)
from pvtol_mav.control.pvtol import FeedForward, feedforward, pvtol_control
from pvtol_mav.control.reference import (
    Constant,
    Profile,
    ReferenceSample,
    Sinusoid,
    Step,
    Sum,
    Trajectory,
    Waypoints,
    smooth_step,
    waypoints,
)
from pvtol_mav.control.saturation import saturate

__all__ = [
    "ESTIMATORS",
    "AlphaBeta",
    "BackwardDifference",
    "Constant",
    "Constraint",
    "DerivativeEstimator",
    "FeedForward",
    "FilteredDerivative",
    "Gains",
    "Profile",
    "ReferenceSample",
    "Sinusoid",
    "Step",
    "Sum",
    "Trajectory",
    "Waypoints",
    "altitude_law",
    "altitude_law_tracking",
    "feedforward",
    "make_estimator",
    "pvtol_control",
    "roll_feedforward",
    "roll_law",
    "roll_law_tracking",
    "saturate",
    "smooth_step",
    "waypoints",
]
