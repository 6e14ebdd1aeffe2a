"""Differentially flat systems, the quadrotor among them: the interface and the layers on it.

- :mod:`~cadc.flatsys.system`: the :class:`FlatSystem` protocol, constraint rows
  (:class:`FlatRow`), the inner loop's :class:`LinearModel` with its matched/mismatched split;
- :mod:`~cadc.flatsys.jet`: truncated Taylor series to write a flat map once;
- :mod:`~cadc.flatsys.mpc`: the B-spline MPC for any flat system (:class:`FlatMpc`);
- :mod:`~cadc.flatsys.control`: CHADC (:class:`CompositeController`) and an integral baseline;
- :mod:`~cadc.flatsys.crane`: a gantry crane with a hoist (:class:`GantryCrane`);
- :mod:`~cadc.flatsys.quadrotor`: the quadrotor itself (:class:`FlatQuadrotor`), every member
  delegated to the quadrotor's own code, and :func:`flat_mpc_settings` of its ``[mpc]``.

The closed loop is :func:`cadc.sim.flatsys.simulate_flat`; the LMI synthesis for any
linearisation :func:`cadc.inner.synthesis.synthesize_linear_chadc`.
"""

from cadc.flatsys.control import (
    CompositeController,
    IntegralController,
    compensation_gain,
    integral_lqr,
    lqr,
)
from cadc.flatsys.crane import CraneParams, GantryCrane
from cadc.flatsys.mpc import FlatMpc, FlatMpcSettings, FlatPlan, PlanResult, PlanStatus
from cadc.flatsys.quadrotor import FlatQuadrotor, flat_mpc_settings
from cadc.flatsys.system import (
    CompiledPlant,
    FlatRow,
    FlatSystem,
    LinearModel,
    check_system,
    disturbance_split,
)

__all__ = [
    "CompiledPlant",
    "CompositeController",
    "CraneParams",
    "FlatMpc",
    "FlatMpcSettings",
    "FlatPlan",
    "FlatQuadrotor",
    "FlatRow",
    "FlatSystem",
    "GantryCrane",
    "IntegralController",
    "LinearModel",
    "PlanResult",
    "PlanStatus",
    "check_system",
    "compensation_gain",
    "disturbance_split",
    "flat_mpc_settings",
    "integral_lqr",
    "lqr",
]
