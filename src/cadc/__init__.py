"""cadc — constrained anti-disturbance control of quadrotors.

A flatness-based B-spline MPC (outer loop) plans constrained references; a composite hierarchical
anti-disturbance controller (inner loop: disturbance observer, coordinate shift, matched
cancellation, H-infinity feedback) makes the vehicle follow them despite disturbances.

The public API (docs/reference/api.md)::

    cadc.QuadrotorParams()
    cadc.models.nominal_dynamics(x, u, d, params)
    cadc.models.hover_linearisation(params)
    cadc.flat.flatness.flat_to_state_input(sigma, params)
    cadc.inner.synthesis.synthesize_chadc(params, gamma=0.8, lam=2.0)
    cadc.load_scenario(name_or_path)
    cadc.simulate(scenario)
    cadc.Controller.from_scenario(scenario)   # the controller in your own loop

The simulator and the synthesis (numba, cvxpy) are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from cadc import flatness, models
from cadc.errors import (
    CadcError,
    ConfigError,
    ShapeError,
    SingularityError,
    SolverUnavailableError,
    SynthesisError,
)
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from cadc import flat, inner, outer, sim, synthesis  # noqa: F401
    from cadc.controller import Command, Controller
    from cadc.sim import SimulationResult, simulate

__version__ = "0.1.0"

__all__ = [
    "CadcError",
    "Command",
    "ConfigError",
    "Controller",
    "QuadrotorParams",
    "Scenario",
    "ShapeError",
    "SimulationResult",
    "SingularityError",
    "SolverUnavailableError",
    "SynthesisError",
    "__version__",
    "flatness",
    "load_scenario",
    "models",
    "sim",
    "simulate",
    "synthesis",
]

_LAZY_MODULES = {"flat", "outer", "inner", "sim", "synthesis", "bench"}


def __getattr__(name: str) -> Any:
    if name in ("Controller", "Command"):
        return getattr(importlib.import_module("cadc.controller"), name)
    if name in ("simulate", "SimulationResult"):
        return getattr(importlib.import_module("cadc.sim"), name)
    if name in _LAZY_MODULES:
        return importlib.import_module(f"cadc.{name}")
    raise AttributeError(f"module 'cadc' has no attribute {name!r}")
