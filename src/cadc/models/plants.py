"""Simulated vehicles with one stepping method: the rigid body (default) and eq. (6).

Both take the squared rotor speeds that the actuator chain applied (held over the step, as the
motors would) and the body-frame disturbance force and torque, and integrate with RK4.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from cadc._typing import FloatArray
from cadc.models.actuators import wrench_from_rotors, wrench_to_pseudo
from cadc.models.integrate import rk4_step
from cadc.models.nominal import nominal_dynamics
from cadc.models.rigid_body import (
    from_flat_state,
    lumped_disturbance,
    rigid_body_dynamics,
    to_flat_state,
)
from cadc.params import QuadrotorParams


class Plant(Protocol):
    """A simulated vehicle."""

    params: QuadrotorParams

    @property
    def x(self) -> FloatArray:
        """(12,) state of eq. (6) [m, m/s, rad, rad/s]."""
        ...

    def step(
        self, rotor_sq: FloatArray, force_dist: FloatArray, torque_dist: FloatArray, dt: float
    ) -> FloatArray:
        """Advance by ``dt`` [s]; return the new (12,) state of eq. (6)."""
        ...


class RigidBodyPlant:
    """Eqs. (1)-(4): the rigid body driven by its four rotors (SPEC §2)."""

    def __init__(self, params: QuadrotorParams, x0: FloatArray) -> None:
        self.params = params
        self._s = from_flat_state(np.asarray(x0, dtype=float))

    @property
    def x(self) -> FloatArray:
        return to_flat_state(self._s)

    def step(
        self, rotor_sq: FloatArray, force_dist: FloatArray, torque_dist: FloatArray, dt: float
    ) -> FloatArray:
        wrench = wrench_from_rotors(rotor_sq, self.params)
        self._s = rk4_step(
            lambda s: rigid_body_dynamics(s, wrench, force_dist, torque_dist, self.params),
            self._s,
            dt,
        )
        return self.x


class NominalPlant:
    """Eq. (6) as the plant; the rotors' wrench is turned into pseudo-controls at the step start."""

    def __init__(self, params: QuadrotorParams, x0: FloatArray) -> None:
        self.params = params
        self._x = np.asarray(x0, dtype=float).copy()

    @property
    def x(self) -> FloatArray:
        return self._x.copy()

    def step(
        self, rotor_sq: FloatArray, force_dist: FloatArray, torque_dist: FloatArray, dt: float
    ) -> FloatArray:
        u = wrench_to_pseudo(self._x, wrench_from_rotors(rotor_sq, self.params), self.params)
        d = lumped_disturbance(self._x, force_dist, torque_dist, self.params)
        self._x = rk4_step(lambda x: nominal_dynamics(x, u, d, self.params), self._x, dt)
        return self.x
