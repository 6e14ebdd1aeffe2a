"""The constraint rows of set (20) on the flat outputs' accelerations, and their violation.

Pure functions of the MPC settings and the vehicle: the MPC imposes these rows on the control
points of the acceleration spline (or at samples); the metrics check a flown plan against them.
"""

from __future__ import annotations

import math

import numpy as np

from cadc._typing import FloatArray
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

# Constraint row types on the accelerations [a_x, a_y, a_z, a_psi] of one point.
ROW_NAMES = ("x+z tilt", "-x+z tilt", "y+z tilt", "-y+z tilt", "thrust floor", "thrust ceiling")


def constraint_rows(
    settings: MpcSettings, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray]:
    """Coefficients (6, 4) on ``[x'', y'', z'', psi'']`` and upper bounds (6,) of set (20).

    With ``t = tan(max_tilt)``: ``±x'' + t z'' <= t g``, ``±y'' + t z'' <= t g`` (pitch exact,
    roll an inner approximation, docs/guide/paper.md, erratum 4), ``z'' <= g - eps`` (thrust floor
    ``m eps``) and
    ``z'' >= max(-g, g - u_max / (m sqrt(1 + 2 t^2)))`` (thrust ceiling).
    """
    g, t = params.gravity, settings.tan_tilt
    z_min = max(-g, g - params.max_thrust / (params.mass * math.sqrt(1.0 + 2.0 * t * t)))
    C = np.array(
        [
            [1.0, 0.0, t, 0.0],
            [-1.0, 0.0, t, 0.0],
            [0.0, 1.0, t, 0.0],
            [0.0, -1.0, t, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    b = np.array([t * g] * 4 + [g - settings.vertical_accel_margin, -z_min])
    return C, b


def constraint_violation(
    accel: FloatArray, settings: MpcSettings, params: QuadrotorParams
) -> FloatArray:
    """Largest violation [m/s^2] of set (20) per sample; ``accel`` (k, 3 or 4) -> (k,) >= 0."""
    C, b = constraint_rows(settings, params)
    acc = np.asarray(accel, dtype=float)[:, :3]
    return np.maximum((acc @ C[:, :3].T - b).max(axis=1), 0.0)
