"""The constraint rows of set (20) on the flat outputs' accelerations, and their violation.

Pure functions of the MPC settings and the vehicle: the MPC imposes these rows on the control
points of the acceleration spline (or at samples); the metrics check a flown plan against them.
"""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

# Constraint row types on the accelerations [a_x, a_y, a_z, a_psi] of one point.
ROW_NAMES = ("x+z tilt", "-x+z tilt", "y+z tilt", "-y+z tilt", "thrust floor", "thrust ceiling")
#: the tilt rows (imposed on the refined hull of the acceleration: tight where a manoeuvre
#: saturates) and the vertical rows, thrust floor and ceiling (on the coarse hull, which bounds
#: the curve as well: they rarely bind, and each refined point costs QP rows)
TILT_ROWS, THRUST_ROWS = (0, 1, 2, 3), (4, 5)


def constraint_rows(
    settings: MpcSettings, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray]:
    """Coefficients (6, 4) on ``[x'', y'', z'', psi'']`` and upper bounds (6,) of set (20).

    With ``t = tan(max_tilt - feedback_margin)``: ``±x'' + t z'' <= t g``, ``±y'' + t z'' <= t g``
    (pitch exact, roll an inner approximation, docs/guide/paper.md, erratum 4),
    ``z'' <= g - eps`` (thrust floor ``m eps``) and
    ``z'' >= max(-g, g - u_max / (m sqrt(1 + 2 t^2)))`` (thrust ceiling).
    """
    g, t = params.gravity, settings.plan_tan_tilt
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


def constraint_violation_max(
    accel: FloatArray, settings: MpcSettings, params: QuadrotorParams
) -> float:
    """The largest entry of :func:`constraint_violation` [m/s^2] (0 for no sample), the same
    number, from one reduction over the samples rather than one per sample (NaN if any is)."""
    C, b = constraint_rows(settings, params)
    acc = np.asarray(accel, dtype=float)[:, :3]
    if acc.shape[0] == 0:
        return 0.0
    return float(np.maximum((acc @ C[:, :3].T - b).max(), 0.0))


def shifted_bounds(C: FloatArray, b: FloatArray, shift: FloatArray) -> FloatArray:
    """The bounds of rows ``C acc <= b`` imposed on ``acc - shift`` instead: ``b + C shift``.

    With ``shift`` the estimated lumped force (3,) [m/s^2], ``acc - shift`` is the acceleration
    the thrust must give, so the tilt and thrust rows bound what the vehicle flies.
    """
    return b + C[:, :3] @ np.asarray(shift, dtype=float)[:3]


#: [m/s^2] a row the shift moves toward rest by less than this does not limit it (a smaller
#: divisor would only overflow the scale)
TIGHT_TOL = 1e-12


def next_shift(
    shift: FloatArray,
    d_hat: FloatArray | None,
    C: FloatArray,
    b: FloatArray,
    step: float,
    hover_slack: float,
) -> FloatArray:
    """The rows' next shift (3,) [m/s^2] toward the force estimate ``d_hat`` (6,) (its first
    three entries): at most ``step`` away from ``shift``, and scaled down so that level hover
    keeps ``hover_slack`` inside every row ``C acc <= b + C shift`` (the start's projection and
    the eased start rely on a rest inside the set). ``shift`` itself when ``d_hat`` is None or
    not finite.
    """
    if d_hat is None:
        return shift
    target = np.asarray(d_hat, dtype=float)[:3]
    if target.shape != (3,) or not np.isfinite(target).all():
        return shift
    move = target - shift
    size = float(np.linalg.norm(move))
    new = shift + (move * (step / size) if size > step else move)
    lhs = C[:, :3] @ new  # the rows at rest: 0 <= b + C new - hover_slack
    tight = lhs < -TIGHT_TOL
    if np.any(tight):
        scale = float(np.min((b[tight] - hover_slack) / -lhs[tight]))
        new = new * min(max(scale, 0.0), 1.0)
    return new


class ShiftedRows:
    """The bounds of set (20) (``C6 acc <= b6``) and of the QP's rows (``C_rows acc <= b_rows``,
    one row type each) moved, in place, by a force estimate: :func:`next_shift`,
    :func:`shifted_bounds`, both at once in the compiled :func:`shift_rows_nb` (a re-plan's
    cost). ``b6`` and ``b_rows`` are the live arrays the MPC solves with."""

    def __init__(
        self, C6: FloatArray, b6: FloatArray, C_rows: FloatArray, b_rows: FloatArray
    ) -> None:
        self.C6 = np.ascontiguousarray(C6, dtype=np.float64)
        self.b6, self.b_rows = b6, b_rows
        self.C_rows3 = np.ascontiguousarray(C_rows[:, :3], dtype=np.float64)
        self.b6_base, self.b_rows_base = b6.copy(), b_rows.copy()
        self.shift: FloatArray = np.zeros(3)
        self._target = np.zeros(3)

    def reset(self) -> bool:
        """The bounds unshifted again, as new ones (a new flight); whether they had moved."""
        moved = bool(np.any(self.shift != 0.0))
        self.shift[:] = 0.0
        self._target[:] = 0.0
        self.b6[:] = self.b6_base
        self.b_rows[:] = self.b_rows_base
        return moved

    def update(self, d_hat: FloatArray | None, step: float, hover_slack: float) -> bool:
        """Move the shift toward ``d_hat`` (6,); whether it moved."""
        if d_hat is None:
            return False
        d = np.asarray(d_hat, dtype=np.float64)
        if d.ndim != 1 or d.size < 3:
            return False
        self._target[:] = d[:3]
        return bool(
            shift_rows_nb(
                self.shift, self._target, self.C6, self.b6_base, self.b6, self.C_rows3,
                self.b_rows_base, self.b_rows, step, hover_slack,
            )
        )  # fmt: skip


@twin
def shift_rows_nb(
    shift, target, C6, b6_base, b6, C_rows3, b_rows_base, b_rows, step, hover_slack
):  # pragma: no cover - compiled
    """:func:`next_shift` of ``shift`` (3,) toward ``target`` (3,) and :func:`shifted_bounds` of
    ``b6`` (6,) and ``b_rows`` (n,), all in place; returns whether the shift moved."""
    for i in range(3):
        if not math.isfinite(target[i]):
            return False
    m0, m1, m2 = target[0] - shift[0], target[1] - shift[1], target[2] - shift[2]
    size = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    f = step / size if size > step else 1.0
    n0, n1, n2 = shift[0] + m0 * f, shift[1] + m1 * f, shift[2] + m2 * f
    scale = math.inf
    for r in range(C6.shape[0]):
        lhs = C6[r, 0] * n0 + C6[r, 1] * n1 + C6[r, 2] * n2
        if lhs < -TIGHT_TOL:
            scale = min(scale, (b6_base[r] - hover_slack) / -lhs)
    if scale < math.inf:
        scale = min(max(scale, 0.0), 1.0)
        n0, n1, n2 = n0 * scale, n1 * scale, n2 * scale
    if n0 == shift[0] and n1 == shift[1] and n2 == shift[2]:
        return False
    shift[0], shift[1], shift[2] = n0, n1, n2
    for r in range(C6.shape[0]):
        b6[r] = b6_base[r] + (C6[r, 0] * n0 + C6[r, 1] * n1 + C6[r, 2] * n2)
    for q in range(C_rows3.shape[0]):
        b_rows[q] = b_rows_base[q] + (C_rows3[q, 0] * n0 + C_rows3[q, 1] * n1 + C_rows3[q, 2] * n2)
    return True
