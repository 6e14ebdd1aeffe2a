"""A flown closed loop of any flat system, as both engines of
:func:`cadc.sim.flatsys.simulate_flat` return it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cadc._typing import FloatArray
from cadc.flatsys.mpc import PlanStatus

__all__ = ["FlatRun"]


@dataclass(frozen=True, eq=False)
class FlatRun:
    """A flown closed loop, sampled every inner step.

    Attributes
    ----------
    t : (N,) ndarray — [s]
    x, x_ref : (N, n) ndarray — state and its reference
    u : (N, m) ndarray — input applied over ``[t, t + dt)``
    sigma : (N, q, k + 1) ndarray — the plan's flat outputs and derivatives
    outputs : (N, q) ndarray — the flat outputs of the flown state
    reference : (N, q) ndarray — the user's reference
    d, d_hat : (N, l) ndarray — disturbance and its estimate (zeros without an observer)
    statuses : tuple of PlanStatus — per re-plan
    """

    t: FloatArray
    x: FloatArray
    x_ref: FloatArray
    u: FloatArray
    sigma: FloatArray
    outputs: FloatArray
    reference: FloatArray
    d: FloatArray
    d_hat: FloatArray
    statuses: tuple[PlanStatus, ...]

    def rmse(self) -> float:
        """Root mean square of the tracking error ``|outputs - reference|`` over the run."""
        err = self.outputs - self.reference
        return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
