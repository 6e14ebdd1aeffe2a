"""Rotation and attitude kinematics (docs/guide/conventions.md): R = Ry Rx Rz, Omega = Psi(eta)
eta_dot."""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.indices import DPHI, DPSI, DTHETA, PHI, PSI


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


# ---------------------------------------------------------------------------------------------
# Compiled twins (scalars, no allocation): tests/test_twins.py holds each to the function above
# ---------------------------------------------------------------------------------------------


@twin
def rotate_nb(phi, theta, psi, v0, v1, v2, out):  # pragma: no cover - compiled
    """``out = rotation_matrix([phi, theta, psi]) @ v`` (3,)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    ss, cs = math.sin(psi), math.cos(psi)
    out[0] = (ct * cs + st * sf * ss) * v0 + (-ct * ss + sf * st * cs) * v1 + st * cf * v2
    out[1] = cf * ss * v0 + cf * cs * v1 - sf * v2
    out[2] = (-st * cs + sf * ct * ss) * v0 + (st * ss + sf * ct * cs) * v1 + ct * cf * v2


@twin
def body_rates_to_euler_rates_nb(phi, psi, v0, v1, v2, out):  # pragma: no cover - compiled
    """``out = Psi(eta)^-1 v`` (3,): :func:`body_rates_to_euler_rates` (theta does not enter)."""
    cs, ss = math.cos(psi), math.sin(psi)
    out[0] = cs * v0 - ss * v1
    out[1] = (ss * v0 + cs * v1) / math.cos(phi)
    out[2] = v2 + math.sin(phi) * out[1]


@twin
def body_rates_nb(x, out):  # pragma: no cover - compiled
    """``out = Psi(eta) eta_dot`` (3,) from the eq. (6) state (12,): :func:`euler_rate_matrix`."""
    phi, psi = x[PHI], x[PSI]
    cf, sf, cs, ss = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
    out[0] = cs * x[DPHI] + cf * ss * x[DTHETA]
    out[1] = -ss * x[DPHI] + cf * cs * x[DTHETA]
    out[2] = -sf * x[DTHETA] + x[DPSI]


@twin
def euler_rate_matrix_dot_times_nb(x, out):  # pragma: no cover - compiled
    """``out = Psi_dot(eta, eta_dot) eta_dot`` (3,): :func:`euler_rate_matrix_dot` times eta_dot."""
    phi, psi = x[PHI], x[PSI]
    dphi, dth, dpsi = x[DPHI], x[DTHETA], x[DPSI]
    cf, sf, cs, ss = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
    out[0] = -ss * dpsi * dphi + (-sf * ss * dphi + cf * cs * dpsi) * dth
    out[1] = -cs * dpsi * dphi + (-sf * cs * dphi - cf * ss * dpsi) * dth
    out[2] = -cf * dphi * dth


@twin
def rotation_matrix_nb(phi, theta, psi, out):  # pragma: no cover - compiled
    """:func:`rotation_matrix` into ``out`` (3, 3)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    ss, cs = math.sin(psi), math.cos(psi)
    out[0, 0], out[0, 1], out[0, 2] = ct * cs + st * sf * ss, -ct * ss + sf * st * cs, st * cf
    out[1, 0], out[1, 1], out[1, 2] = cf * ss, cf * cs, -sf
    out[2, 0], out[2, 1], out[2, 2] = -st * cs + sf * ct * ss, st * ss + sf * ct * cs, ct * cf
