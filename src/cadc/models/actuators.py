"""The actuator chain of Remark 1: pseudo-controls -> body torques -> rotor speeds, with limits.

``M_0 = J (Psi u_bar + Psi_dot eta_dot) + Omega x J Omega`` (SPEC §2) turns the pseudo-controls
``u_bar = [u_phi, u_theta, u_psi]`` of eq. (5) into real torques; the mixing matrix after eq. (2)
turns thrust and torques into squared rotor speeds, which are clipped to ``[0, omega_max^2]``.
What was commanded and what the rotors deliver are both reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cadc._typing import FloatArray
from cadc.models.rotation import euler_rate_matrix, euler_rate_matrix_dot
from cadc.params import QuadrotorParams


def pseudo_to_wrench(x: FloatArray, u: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Remark 1, exact form: ``[u, u_phi, u_theta, u_psi]`` -> ``[u, u_p, u_q, u_r]``.

    Parameters
    ----------
    x : (12,) ndarray — state of eq. (6) (uses eta and eta_dot)
    u : (4,) ndarray — thrust [N] and pseudo-controls [rad/s^2]
    """
    eta, eta_dot = x[6:9], x[9:12]
    Psi = euler_rate_matrix(eta)
    omega = Psi @ eta_dot
    J = params.J
    wrench = np.empty(4)
    wrench[0] = u[0]
    wrench[1:4] = J @ (Psi @ u[1:4] + euler_rate_matrix_dot(eta, eta_dot) @ eta_dot) + np.cross(
        omega, J @ omega
    )
    return wrench


def wrench_to_pseudo(x: FloatArray, wrench: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Inverse of :func:`pseudo_to_wrench`: thrust and body torques -> pseudo-controls."""
    eta, eta_dot = x[6:9], x[9:12]
    Psi = euler_rate_matrix(eta)
    omega = Psi @ eta_dot
    J = params.J
    inner = np.linalg.solve(J, wrench[1:4] - np.cross(omega, J @ omega))
    u = np.empty(4)
    u[0] = wrench[0]
    u[1:4] = np.linalg.solve(Psi, inner - euler_rate_matrix_dot(eta, eta_dot) @ eta_dot)
    return u


def rotor_speeds_squared(wrench: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Squared rotor speeds (4,) [rad^2/s^2] that produce ``wrench`` (no limits applied)."""
    return params.mixing_inverse @ wrench


def wrench_from_rotors(rotor_sq: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Thrust and body torques (4,) from squared rotor speeds (4,) — the mixing of eq. (2)."""
    return params.mixing @ rotor_sq


@dataclass(frozen=True, slots=True)
class ActuatorOutput:
    """What the actuator chain was asked for and what the rotors deliver.

    All arrays are (4,): pseudo-inputs [N, rad/s^2], wrenches [N, N m], rotor speeds^2.
    """

    u_commanded: FloatArray
    u_applied: FloatArray
    wrench_commanded: FloatArray
    wrench_applied: FloatArray
    rotor_sq_commanded: FloatArray
    rotor_sq_applied: FloatArray
    saturated: bool


def actuate(x: FloatArray, u: FloatArray, params: QuadrotorParams) -> ActuatorOutput:
    """Run the full chain: pseudo-controls -> torques -> rotor speeds -> clip -> what is applied.

    Parameters
    ----------
    x : (12,) ndarray — measured state of eq. (6)
    u : (4,) ndarray — commanded thrust and pseudo-controls
    """
    wrench_cmd = pseudo_to_wrench(x, u, params)
    rotor_cmd = rotor_speeds_squared(wrench_cmd, params)
    rotor_applied = np.clip(rotor_cmd, 0.0, params.max_rotor_speed**2)
    saturated = bool(np.any(rotor_applied != rotor_cmd))
    if saturated:
        wrench_applied = wrench_from_rotors(rotor_applied, params)
        u_applied = wrench_to_pseudo(x, wrench_applied, params)
    else:
        wrench_applied = wrench_cmd
        u_applied = np.asarray(u, dtype=float).copy()
    return ActuatorOutput(
        u_commanded=np.asarray(u, dtype=float).copy(),
        u_applied=u_applied,
        wrench_commanded=wrench_cmd,
        wrench_applied=wrench_applied,
        rotor_sq_commanded=rotor_cmd,
        rotor_sq_applied=rotor_applied,
        saturated=saturated,
    )
