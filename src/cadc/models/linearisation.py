"""Hover linearisation of eq. (6) (docs/guide/paper.md, erratum 2) and the output matrix C."""

from __future__ import annotations

import numpy as np

from cadc._typing import FloatArray
from cadc.indices import DPHI, DPSI, DTHETA, PHI, PSI, THETA, VX, VY, VZ, X, Y, Z
from cadc.params import QuadrotorParams


def hover_linearisation(params: QuadrotorParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Jacobians of eq. (6) at hover (phi = theta = 0, u = m g), and ``Bd`` of eq. (7).

    Returns
    -------
    A : (12, 12) ndarray
    B : (12, 4) ndarray
    Bd : (12, 6) ndarray
    """
    g = params.gravity
    A = np.zeros((12, 12))
    for pos, vel in ((X, VX), (Y, VY), (Z, VZ), (PHI, DPHI), (THETA, DTHETA), (PSI, DPSI)):
        A[pos, vel] = 1.0
    A[VX, THETA] = -g
    A[VY, PHI] = g
    B = np.zeros((12, 4))
    B[VZ, 0] = -1.0 / params.mass
    B[DPHI, 1] = B[DTHETA, 2] = B[DPSI, 3] = 1.0
    Bd = np.zeros((12, 6))
    Bd[VX : VZ + 1, 0:3] = np.eye(3)
    Bd[DPHI : DPSI + 1, 3:6] = np.eye(3)
    return A, B, Bd


def output_matrix() -> FloatArray:
    """(4, 12) ``C`` that picks the flat outputs (x, y, z, psi) from the state."""
    C = np.zeros((4, 12))
    C[0, X] = C[1, Y] = C[2, Z] = C[3, PSI] = 1.0
    return C
