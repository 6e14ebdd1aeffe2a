"""The nominal model, eq. (6): translational dynamics plus double-integrator attitude."""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.indices import PHI, THETA, THRUST, U_PHI, U_PSI, U_THETA
from cadc.params import QuadrotorParams


def nominal_dynamics(
    x: FloatArray, u: FloatArray, d: FloatArray, params: QuadrotorParams
) -> FloatArray:
    """Eq. (6): state derivative of the nominal quadrotor with lumped disturbance.

    Parameters
    ----------
    x : (12,) ndarray — state [m, m/s, rad, rad/s] (docs/guide/conventions.md order)
    u : (4,) ndarray — [thrust N, u_phi, u_theta, u_psi rad/s^2]
    d : (6,) ndarray — lumped disturbance [m/s^2 (3), rad/s^2 (3)]
    params : QuadrotorParams

    Returns
    -------
    (12,) ndarray — x_dot
    """
    phi, theta = x[6], x[7]
    a = u[0] / params.mass
    xdot = np.empty(12)
    xdot[0:3] = x[3:6]
    xdot[3] = -a * np.cos(phi) * np.sin(theta) + d[0]
    xdot[4] = a * np.sin(phi) + d[1]
    xdot[5] = -a * np.cos(phi) * np.cos(theta) + params.gravity + d[2]
    xdot[6:9] = x[9:12]
    xdot[9:12] = u[1:4] + d[3:6]
    return xdot


@twin
def nominal_dynamics_nb(x, u, d, m, g, out):  # pragma: no cover - compiled
    """:func:`nominal_dynamics` into ``out`` (12,); ``m`` [kg] and ``g`` [m/s^2] as scalars."""
    phi, theta = x[PHI], x[THETA]
    a = u[THRUST] / m
    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3] = -a * math.cos(phi) * math.sin(theta) + d[0]
    out[4] = a * math.sin(phi) + d[1]
    out[5] = -a * math.cos(phi) * math.cos(theta) + g + d[2]
    out[6], out[7], out[8] = x[9], x[10], x[11]
    out[9] = u[U_PHI] + d[3]
    out[10] = u[U_THETA] + d[4]
    out[11] = u[U_PSI] + d[5]
