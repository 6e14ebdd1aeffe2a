"""Vehicle models: eq. (6), the rigid body of eqs. (1)-(4), the actuator chain, linearisation."""

from cadc.models.actuators import (
    ActuatorOutput,
    actuate,
    pseudo_to_wrench,
    rotor_speeds_squared,
    wrench_from_rotors,
    wrench_to_pseudo,
)
from cadc.models.integrate import rk4_step
from cadc.models.linearisation import hover_linearisation, output_matrix
from cadc.models.nominal import nominal_dynamics
from cadc.models.plants import NominalPlant, Plant, RigidBodyPlant
from cadc.models.rigid_body import (
    from_flat_state,
    lumped_disturbance,
    rigid_body_dynamics,
    to_flat_state,
)
from cadc.models.rotation import euler_rate_matrix, euler_rate_matrix_dot, rotation_matrix

__all__ = [
    "ActuatorOutput",
    "NominalPlant",
    "Plant",
    "RigidBodyPlant",
    "actuate",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "from_flat_state",
    "hover_linearisation",
    "lumped_disturbance",
    "nominal_dynamics",
    "output_matrix",
    "pseudo_to_wrench",
    "rigid_body_dynamics",
    "rk4_step",
    "rotation_matrix",
    "rotor_speeds_squared",
    "to_flat_state",
    "wrench_from_rotors",
    "wrench_to_pseudo",
]
