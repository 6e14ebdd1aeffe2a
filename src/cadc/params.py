"""Quadrotor parameters (docs/guide/conventions.md): frozen and validated."""

from __future__ import annotations

from functools import cached_property

import numpy as np
from pydantic import Field, PositiveFloat, field_validator

from cadc._config import FrozenModel
from cadc._typing import FloatArray

# Layout of :attr:`QuadrotorParams.packed`, the parameter vector that the compiled twins read.
P_MASS, P_GRAVITY, P_JX, P_JY, P_JZ, P_WMAX2 = range(6)
P_MIX = 6  # mixing, row-major (16 entries)
P_MIXINV = 22  # mixing_inverse, row-major (16 entries)
P_SIZE = 38


class QuadrotorParams(FrozenModel):
    """Rigid-body quadrotor parameters [SI]; defaults are the paper's Table 1
    (docs/guide/conventions.md).

    The mass is not in Table 1: 0.5 kg is assumed (the Luukkonen parameter set the other values
    come from has 0.468 kg). The rotor coefficients are read per (rad/s)^2, not per rpm^2.
    """

    mass: PositiveFloat = Field(0.5, description="[kg] vehicle mass m (assumed)")
    inertia: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(
        (5e-3, 5e-3, 9e-3), description="[kg m^2] diagonal inertia J"
    )
    arm_length: PositiveFloat = Field(0.22, description="[m] rotor-to-centre distance l")
    thrust_coefficient: PositiveFloat = Field(
        3e-6, description="[N/(rad/s)^2] rho: rotor thrust rho omega^2"
    )
    torque_coefficient: PositiveFloat = Field(
        1.5e-7, description="[N m/(rad/s)^2] kappa: rotor drag torque"
    )
    max_rotor_speed: PositiveFloat = Field(1200.0, description="[rad/s] omega_max: top rotor speed")
    gravity: PositiveFloat = Field(9.81, description="[m/s^2] gravity g")

    @field_validator("inertia", mode="before")
    @classmethod
    def _inertia_is_three(cls, v: object) -> object:
        if isinstance(v, list | tuple | np.ndarray) and len(v) != 3:
            raise ValueError(f"expected 3 diagonal entries [Jxx, Jyy, Jzz], got {len(v)}")
        return v

    # Derived quantities (cached: the model is frozen).
    @cached_property
    def J(self) -> FloatArray:
        """(3, 3) diagonal inertia matrix [kg m^2]."""
        return np.diag(np.asarray(self.inertia, dtype=float))

    @cached_property
    def hover_thrust(self) -> float:
        """[N] thrust m g that holds hover."""
        return self.mass * self.gravity

    @cached_property
    def max_thrust(self) -> float:
        """[N] total thrust with every rotor at omega_max: 4 rho omega_max^2."""
        return 4.0 * self.thrust_coefficient * self.max_rotor_speed**2

    @cached_property
    def mixing(self) -> FloatArray:
        """(4, 4) map from squared rotor speeds [rad^2/s^2] to [u, u_p, u_q, u_r] (after eq. 2)."""
        rho, kap, arm = self.thrust_coefficient, self.torque_coefficient, self.arm_length
        return np.array(
            [
                [rho, rho, rho, rho],
                [0.0, -rho * arm, 0.0, rho * arm],
                [-rho * arm, 0.0, rho * arm, 0.0],
                [kap, -kap, kap, -kap],
            ]
        )

    @cached_property
    def mixing_inverse(self) -> FloatArray:
        """(4, 4) inverse of :attr:`mixing`."""
        return np.linalg.inv(self.mixing)

    @cached_property
    def packed(self) -> FloatArray:
        """(P_SIZE,) read-only vector of the parameters for the compiled twins (layout ``P_*``)."""
        out = np.empty(P_SIZE)
        out[P_MASS], out[P_GRAVITY] = self.mass, self.gravity
        out[P_JX : P_JZ + 1] = self.inertia
        out[P_WMAX2] = self.max_rotor_speed**2
        out[P_MIX : P_MIX + 16] = self.mixing.ravel()
        out[P_MIXINV : P_MIXINV + 16] = self.mixing_inverse.ravel()
        out.setflags(write=False)
        return out

    def with_updates(self, **changes: float | tuple[float, float, float]) -> QuadrotorParams:
        """A validated copy with some fields changed."""
        return QuadrotorParams(**{**self.model_dump(), **changes})
