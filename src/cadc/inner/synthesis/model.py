"""Model pieces of synthesis: eqs. (43)-(48) with the corrected B3; the integral augmentation."""

from __future__ import annotations

import math

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError, finite_matrix
from cadc.indices import DPHI, DTHETA, DX, DY
from cadc.models import hover_linearisation, output_matrix
from cadc.params import QuadrotorParams


def readonly(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------------------------
# Model pieces
# ---------------------------------------------------------------------------------------------


def corrected_B3(params: QuadrotorParams) -> FloatArray:
    """(12, 2) ``B3`` of eq. (43), corrected as in docs/guide/paper.md, erratum 3.

    The shifted angles give ``theta_n'' = u_theta + d_theta - (1/g) d_x''`` and
    ``phi_n'' = u_phi + d_phi + (1/g) d_y''``, so the entries sit in the ``dtheta`` and ``dphi``
    rows (the paper prints them in the ``vx``, ``vy`` rows).

    Parameters
    ----------
    params : QuadrotorParams
        Only ``gravity`` [m/s^2] is used.

    Returns
    -------
    B3 : (12, 2) ndarray
        Input matrix of the second derivatives of the mismatched disturbance estimates
        ``[d_x'', d_y'']`` [m/s^4].
    """
    B3 = np.zeros((12, 2))
    B3[DTHETA, DX] = -1.0 / params.gravity
    B3[DPHI, DY] = 1.0 / params.gravity
    return B3


def closed_loop_chadc(
    K: FloatArray, L: FloatArray, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Closed-loop augmented system of eqs. (46)-(48), with the corrected ``B3``
    (docs/guide/paper.md, erratum 3).

    State ``x_bar = [x_n (12), d_tilde (6)]``, input ``d_bar = [d_hat_2'' (2), d_dot (6)]``,
    output ``z = [x, y, z, psi]``.

    Parameters
    ----------
    K : (4, 12) ndarray
        Feedback gain of eq. (44).
    L : (6, 12) ndarray
        Observer gain of eq. (38).
    params : QuadrotorParams
        Vehicle (mass and gravity enter A, B).

    Returns
    -------
    Abar : (18, 18) ndarray
        ``[[A + B K, Bd], [0, -L Bd]]``.
    Bbar : (18, 8) ndarray
        ``[[B3, 0], [0, I6]]``.
    Cm : (4, 18) ndarray
        ``[C, 0]``.
    """
    K = check_shape("K", K, (4, 12))
    L = check_shape("L", L, (6, 12))
    A, B, Bd = hover_linearisation(params)
    C = output_matrix()
    Abar = np.block([[A + B @ K, Bd], [np.zeros((6, 12)), -L @ Bd]])
    Bbar = np.block([[corrected_B3(params), np.zeros((12, 6))], [np.zeros((6, 2)), np.eye(6)]])
    Cm = np.hstack([C, np.zeros((4, 6))])
    return Abar, Bbar, Cm


def integral_augmentation(
    params: QuadrotorParams, integral_weight: float = 0.3
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Error model (12) augmented with the integrals of the x, y, z, psi errors
    (docs/guide/paper.md, erratum 8).

    State ``[x_e (12), int e (4)]`` with ``d/dt int e = C x_e``; performance output
    ``z = [x, y, z, psi, w int e]``.

    Parameters
    ----------
    params : QuadrotorParams
        Vehicle.
    integral_weight : float
        ``w`` [1/s], the weight of the integrals in ``z``.

    Returns
    -------
    Aa : (16, 16) ndarray
    Ba : (16, 4) ndarray
    Bda : (16, 6) ndarray
        Disturbance input (through ``Bd``).
    Ca : (8, 16) ndarray
        ``[[C, 0], [0, w I4]]``.
    """
    w = positive("integral_weight", integral_weight)
    A, B, Bd = hover_linearisation(params)
    C = output_matrix()
    Aa = np.block([[A, np.zeros((12, 4))], [C, np.zeros((4, 4))]])
    Ba = np.vstack([B, np.zeros((4, 4))])
    Bda = np.vstack([Bd, np.zeros((4, 6))])
    Ca = np.block([[C, np.zeros((4, 4))], [np.zeros((4, 12)), w * np.eye(4)]])
    return Aa, Ba, Bda, Ca


# Helpers
# ---------------------------------------------------------------------------------------------


def positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if v <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return v


def check_shape(name: str, M: object, shape: tuple[int, int]) -> FloatArray:
    return finite_matrix(name, M, shape, ConfigError)


def sorted_poles(M: FloatArray) -> np.ndarray:
    ev = np.linalg.eigvals(M)
    return ev[np.lexsort((ev.imag, ev.real))]
