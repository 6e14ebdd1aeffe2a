"""The nominal model, eq. (6): translational dynamics plus double-integrator attitude."""

from __future__ import annotations

import numpy as np

from cadc._typing import FloatArray
from cadc.params import QuadrotorParams


def nominal_dynamics(
    x: FloatArray, u: FloatArray, d: FloatArray, params: QuadrotorParams
) -> FloatArray:
    """Eq. (6): state derivative of the nominal quadrotor with lumped disturbance.

    Parameters
    ----------
    x : (12,) ndarray — state [m, m/s, rad, rad/s] (SPEC §2 order)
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
