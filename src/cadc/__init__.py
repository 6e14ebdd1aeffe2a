"""cadc — constrained anti-disturbance control of quadrotors.

A flatness-based B-spline MPC (outer loop) plans constrained references; a composite hierarchical
anti-disturbance controller (inner loop: disturbance observer, coordinate shift, matched
cancellation, H-infinity feedback) makes the vehicle follow them despite disturbances.
"""

from cadc import models
from cadc.errors import (
    CadcError,
    ConfigError,
    ShapeError,
    SingularityError,
    SolverUnavailableError,
    SynthesisError,
)
from cadc.params import QuadrotorParams

__version__ = "0.1.0"

__all__ = [
    "CadcError",
    "ConfigError",
    "QuadrotorParams",
    "ShapeError",
    "SingularityError",
    "SolverUnavailableError",
    "SynthesisError",
    "__version__",
    "models",
]
