"""The rigid-body quadrotor, eqs. (1)-(4), with body-frame force and torque disturbances.

Internal state ``s = [p (3), v (3), eta (3), Omega (3)]``: inertial position and velocity [m, m/s],
Euler angles [rad] and body rates [rad/s]. The 12-state of eq. (6) is obtained with
``eta_dot = Phi(eta) Omega`` (:func:`to_flat_state`).
"""

from __future__ import annotations

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.indices import DPHI, DPSI, DTHETA, PHI, PSI, THETA, VX, VY, VZ, X, Y, Z
from cadc.models.rotation import (
    body_rates_to_euler_rates_nb,
    euler_rate_matrix,
    rotate_nb,
    rotation_matrix,
)
from cadc.params import P_GRAVITY, P_JX, P_JY, P_JZ, P_MASS, QuadrotorParams


def rigid_body_dynamics(
    s: FloatArray,
    wrench: FloatArray,
    force_dist: FloatArray,
    torque_dist: FloatArray,
    params: QuadrotorParams,
) -> FloatArray:
    """Eqs. (1a)-(1b) with (2a)-(2b) and (3): derivative of the rigid-body state.

    ``m p'' = m g e_z + R (F_0 + F_d)``, ``J Omega' = -Omega x J Omega + M_0 + M_d``,
    ``eta' = Phi(eta) Omega``, with ``F_0 = [0, 0, -u]``.

    Parameters
    ----------
    s : (12,) ndarray — [p m, v m/s, eta rad, Omega rad/s]
    wrench : (4,) ndarray — [thrust u N, u_p, u_q, u_r N m] (body frame)
    force_dist : (3,) ndarray — F_d [N], body frame
    torque_dist : (3,) ndarray — M_d [N m], body frame
    params : QuadrotorParams
    """
    eta, omega = s[6:9], s[9:12]
    R = rotation_matrix(eta)
    force = np.array([force_dist[0], force_dist[1], force_dist[2] - wrench[0]])
    J = params.J
    sdot = np.empty(12)
    sdot[0:3] = s[3:6]
    sdot[3:6] = R @ force / params.mass
    sdot[5] += params.gravity
    sdot[6:9] = np.linalg.solve(euler_rate_matrix(eta), omega)
    torque = wrench[1:4] + torque_dist - np.cross(omega, J @ omega)
    sdot[9:12] = torque / np.diag(J)
    return sdot


def to_flat_state(s: FloatArray) -> FloatArray:
    """Rigid-body state (12,) -> the state of eq. (6) (12,), ``eta_dot = Phi(eta) Omega``."""
    x = s.copy()
    x[9:12] = np.linalg.solve(euler_rate_matrix(s[6:9]), s[9:12])
    return x


def from_flat_state(x: FloatArray) -> FloatArray:
    """State of eq. (6) (12,) -> rigid-body state (12,), ``Omega = Psi(eta) eta_dot``."""
    s = x.copy()
    s[9:12] = euler_rate_matrix(x[6:9]) @ x[9:12]
    return s


def lumped_disturbance(
    x: FloatArray, force_dist: FloatArray, torque_dist: FloatArray, params: QuadrotorParams
) -> FloatArray:
    """Lumped disturbance ``d`` (6,) of eq. (6) produced by body-frame ``F_d``, ``M_d``.

    With the exact Remark 1 inversion, ``d_trans = R F_d / m`` and ``d_rot = Phi J^-1 M_d``.

    Parameters
    ----------
    x : (12,) ndarray — state of eq. (6)
    force_dist : (3,) ndarray — [N], body frame
    torque_dist : (3,) ndarray — [N m], body frame
    """
    eta = x[6:9]
    d = np.empty(6)
    d[0:3] = rotation_matrix(eta) @ force_dist / params.mass
    d[3:6] = np.linalg.solve(euler_rate_matrix(eta), torque_dist / np.diag(params.J))
    return d


# ---------------------------------------------------------------------------------------------
# Compiled twins; ``pp`` is :attr:`QuadrotorParams.packed`, ``tmp`` a (3,) work array
# ---------------------------------------------------------------------------------------------


@twin
def rigid_body_dynamics_nb(s, w, F, M, pp, out, tmp):  # pragma: no cover - compiled
    """:func:`rigid_body_dynamics` into ``out`` (12,)."""
    m, g, jx, jy, jz = pp[P_MASS], pp[P_GRAVITY], pp[P_JX], pp[P_JY], pp[P_JZ]
    phi, theta, psi = s[PHI], s[THETA], s[PSI]
    p, q, r = s[9], s[10], s[11]  # Omega in the rigid-body state
    out[X], out[Y], out[Z] = s[VX], s[VY], s[VZ]
    rotate_nb(phi, theta, psi, F[0], F[1], F[2] - w[0], tmp)
    out[VX] = tmp[0] / m
    out[VY] = tmp[1] / m
    out[VZ] = tmp[2] / m + g
    body_rates_to_euler_rates_nb(phi, psi, p, q, r, tmp)
    out[PHI], out[THETA], out[PSI] = tmp[0], tmp[1], tmp[2]
    out[9] = (w[1] + M[0] - (q * jz * r - r * jy * q)) / jx
    out[10] = (w[2] + M[1] - (r * jx * p - p * jz * r)) / jy
    out[11] = (w[3] + M[2] - (p * jy * q - q * jx * p)) / jz


@twin
def to_flat_state_nb(s, x, tmp):  # pragma: no cover - compiled
    """:func:`to_flat_state` into ``x`` (12,)."""
    for i in range(9):
        x[i] = s[i]
    body_rates_to_euler_rates_nb(s[PHI], s[PSI], s[9], s[10], s[11], tmp)
    x[DPHI], x[DTHETA], x[DPSI] = tmp[0], tmp[1], tmp[2]


@twin
def lumped_disturbance_nb(x, F, M, pp, d, tmp):  # pragma: no cover - compiled
    """:func:`lumped_disturbance` into ``d`` (6,)."""
    m = pp[P_MASS]
    rotate_nb(x[PHI], x[THETA], x[PSI], F[0], F[1], F[2], tmp)
    d[0], d[1], d[2] = tmp[0] / m, tmp[1] / m, tmp[2] / m
    body_rates_to_euler_rates_nb(
        x[PHI], x[PSI], M[0] / pp[P_JX], M[1] / pp[P_JY], M[2] / pp[P_JZ], tmp
    )
    d[3], d[4], d[5] = tmp[0], tmp[1], tmp[2]
