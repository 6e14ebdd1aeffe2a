"""Rotation and attitude kinematics (SPEC §2): R = Ry Rx Rz, Omega = Psi(eta) eta_dot."""

from __future__ import annotations

import numpy as np

from cadc._typing import FloatArray


def rotation_matrix(eta: FloatArray) -> FloatArray:
    """Body -> inertial rotation ``R_zxy`` of section 2, ``Ry(theta) @ Rx(phi) @ Rz(psi)``.

    Parameters
    ----------
    eta : (3,) ndarray — attitude [phi, theta, psi] [rad]

    Returns
    -------
    (3, 3) ndarray
    """
    phi, theta, psi = eta
    sf, cf = np.sin(phi), np.cos(phi)
    st, ct = np.sin(theta), np.cos(theta)
    ss, cs = np.sin(psi), np.cos(psi)
    return np.array(
        [
            [ct * cs + st * sf * ss, -ct * ss + sf * st * cs, st * cf],
            [cf * ss, cf * cs, -sf],
            [-st * cs + sf * ct * ss, st * ss + sf * ct * cs, ct * cf],
        ]
    )


def euler_rate_matrix(eta: FloatArray) -> FloatArray:
    """``Psi(eta)`` of eq. (3): body rates ``Omega = Psi(eta) @ eta_dot``.

    Parameters
    ----------
    eta : (3,) ndarray — attitude [phi, theta, psi] [rad]
    """
    phi, _, psi = eta
    sf, cf = np.sin(phi), np.cos(phi)
    ss, cs = np.sin(psi), np.cos(psi)
    return np.array([[cs, cf * ss, 0.0], [-ss, cf * cs, 0.0], [0.0, -sf, 1.0]])


def euler_rate_matrix_dot(eta: FloatArray, eta_dot: FloatArray) -> FloatArray:
    """Time derivative of ``Psi(eta)`` along ``eta_dot`` [rad/s] (needed by Remark 1)."""
    phi, _, psi = eta
    dphi, _, dpsi = eta_dot
    sf, cf = np.sin(phi), np.cos(phi)
    ss, cs = np.sin(psi), np.cos(psi)
    return np.array(
        [
            [-ss * dpsi, -sf * ss * dphi + cf * cs * dpsi, 0.0],
            [-cs * dpsi, -sf * cs * dphi - cf * ss * dpsi, 0.0],
            [0.0, -cf * dphi, 0.0],
        ]
    )


def body_rates_to_euler_rates(eta: FloatArray, omega: FloatArray) -> FloatArray:
    """``eta_dot = Phi(eta) @ Omega`` with ``Phi = Psi^-1`` (singular at phi = ±90°)."""
    return np.linalg.solve(euler_rate_matrix(eta), omega)
