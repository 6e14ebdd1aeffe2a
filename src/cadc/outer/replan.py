"""The compiled kernels of a re-plan: QP vectors, plan coefficients, and the fused re-plan.

:func:`replan_fused` is the whole re-plan in one numba call when DAQP's C interface is in use:
input checks, the QP vectors, DAQP's warm-started solve (through :mod:`cadc.outer.qp`, the only
module that reaches DAQP's C layer), the solution check and the plan coefficients. Its constant
data travels as one struct reference (:class:`ReplanData`).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

from cadc.outer.qp import daqp_solve_warm

#: [m/s^2] slack allowed on rows fixed by the initial condition alone before a start is
#: declared infeasible.
START_TOLERANCE = 1e-7


@numba.njit(cache=True, nogil=True)
def sample_table(tab_t, tab_v, t, offsets, ref):  # pragma: no cover
    """ref[q] = the piecewise-linear table at t + offsets[q] (cadc.references.interpolate_table)."""
    n = tab_t.size
    k = 0
    for q in range(offsets.size):
        tq = t + offsets[q]
        if tq < tab_t[0]:
            for j in range(4):
                ref[q, j] = tab_v[0, j]
        elif tq >= tab_t[n - 1]:
            for j in range(4):
                ref[q, j] = tab_v[n - 1, j]
        else:
            while k > 0 and tq < tab_t[k]:
                k -= 1
            while k < n - 2 and tq >= tab_t[k + 1]:
                k += 1
            w = (tq - tab_t[k]) / (tab_t[k + 1] - tab_t[k])
            for j in range(4):
                ref[q, j] = (1.0 - w) * tab_v[k, j] + w * tab_v[k + 1, j]


#: fast-math flags that keep NaN and inf meaningful (the kernels check for them)
_FAST = {"nsz", "arcp", "contract", "reassoc"}


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def replan_vectors(
    sigma0,
    ref,
    t,
    F_sigma,
    F_ref,
    Ca_fixed,
    C,
    row_point,
    row_type,
    b_rows,
    n_qp,
    acc,
    f,
    upper,
    tab_t,
    tab_v,
    offsets,
):  # pragma: no cover
    """Compiled :meth:`FlatnessMPC.qp_vectors` using the block structure (no Kronecker zeros).

    ``f[j nv + i] = F_sigma[i] . sigma0[j] + F_ref[i] . ref[:, j]``; the slack of row q (point
    i, type r) is ``b_q - C[r] . acc[i]`` with ``acc = Ca_fixed sigma0^T`` the accelerations
    the initial condition fixes. Returns the largest violation of the rows no QP variable
    reaches, or NaN when a cost or a row is not finite.
    """
    if tab_t.size > 0:  # the reference is a table: sample it here
        sample_table(tab_t, tab_v, t, offsets, ref)
    nv, c = F_sigma.shape
    nq = F_ref.shape[1]
    # unwrap the reference yaw next to the current one
    turns = np.round((sigma0[3, 0] - ref[0, 3]) / (2.0 * np.pi))
    for j in range(4):
        shift = 2.0 * np.pi * turns if j == 3 else 0.0
        for i in range(nv):
            a = 0.0
            for k in range(c):
                a += F_sigma[i, k] * sigma0[j, k]
            for q in range(nq):
                a += F_ref[i, q] * (ref[q, j] + shift)
            f[j * nv + i] = a
    for i in range(Ca_fixed.shape[0]):
        for j in range(3):
            a = 0.0
            for k in range(c):
                a += Ca_fixed[i, k] * sigma0[j, k]
            acc[i, j] = a
    violation = 0.0
    for q in range(b_rows.size):
        i = row_point[q]
        r = row_type[q]
        v = b_rows[q] - (C[r, 0] * acc[i, 0] + C[r, 1] * acc[i, 1] + C[r, 2] * acc[i, 2])
        if not np.isfinite(v):
            return np.nan
        if q < n_qp:
            upper[q] = v
        elif -v > violation:
            violation = -v
    for i in range(f.size):
        if not np.isfinite(f[i]):
            return np.nan
    return violation


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def assemble_coeffs(
    sigma0, free_xyz, f_yaw, H_inv, T_sigma, T_free, span_ends, yaw, t, out, breaks
):  # pragma: no cover
    """Compiled plan extraction: yaw ``-H^-1 f_yaw``; per output ``T_sigma s0_j + T_free P_j``;
    the span boundaries ``t + span_ends``."""
    for i in range(span_ends.size):
        breaks[i] = t + span_ends[i]
    nv = H_inv.shape[0]
    for i in range(nv):
        y = 0.0
        for k in range(nv):
            y -= H_inv[i, k] * f_yaw[k]
        yaw[i] = y
    rows, c = T_sigma.shape
    for j in range(4):
        for r in range(rows):
            a = 0.0
            for k in range(c):
                a += T_sigma[r, k] * sigma0[j, k]
            if j < 3:
                for i in range(nv):
                    a += T_free[r, i] * free_xyz[j * nv + i]
            else:
                for i in range(nv):
                    a += T_free[r, i] * yaw[i]
            out[r, j] = a


#: outcomes of the fused re-plan kernel
SOLVED, BAD_INPUT, BAD_VECTORS, BAD_START, BAD_SOLUTION = range(5)
NON_FINITE_START = "non-finite initial condition"
BAD_VECTORS_DETAIL = (
    "non-finite QP vectors: a non-finite reference, or an initial condition too large"
)


def infeasible_start(violation: float) -> str:
    return f"initial condition violates the constraints by {violation:.3g} m/s^2"


@structref.register
class ReplanDataType(types.StructRef):
    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class ReplanData(structref.StructRefProxy):
    """What the fused re-plan reads and writes besides its inputs, as one argument (numba
    unboxes one struct reference in a third of the time of two dozen arrays)."""


_F2, _F1, _I1 = types.float64[:, ::1], types.float64[::1], types.int64[::1]
REPLAN_TYPE = ReplanDataType(
    [
        # QP vectors (replan_vectors)
        ("F_sigma", _F2), ("F_ref", _F2), ("Ca_fixed", _F2), ("C", _F2), ("row_point", _I1),
        ("row_type", _I1), ("b_rows", _F1), ("n_qp", types.int64), ("acc", _F2), ("f", _F1),
        ("upper", _F1), ("tab_t", _F1), ("tab_v", _F2), ("offsets", _F1),
        # DAQP's workspace (cadc.outer.daqp_c.DaqpWorkspace) and its solution
        ("daqp_addresses", types.intp[::1]), ("daqp_result", types.int32[::1]),
        ("daqp_flag_at", types.int64), ("daqp_iter_at", types.int64), ("x", _F1),
        # plan extraction (assemble_coeffs)
        ("H_inv", _F2), ("T_sigma", _F2), ("T_free", _F2), ("span_ends", _F1), ("yaw", _F1),
    ]
)  # fmt: skip
structref.define_boxing(ReplanDataType, ReplanData)


@numba.njit(cache=True)
def new_replan_data(vector_args, daqp_args, assemble_args):  # pragma: no cover
    """A :class:`ReplanData` from the argument tuples of the three kernels it joins."""
    d = structref.new(REPLAN_TYPE)
    (d.F_sigma, d.F_ref, d.Ca_fixed, d.C, d.row_point, d.row_type, d.b_rows, d.n_qp, d.acc, d.f,
     d.upper, d.tab_t, d.tab_v, d.offsets) = vector_args  # fmt: skip
    d.daqp_addresses, d.daqp_result, d.daqp_flag_at, d.daqp_iter_at, d.x = daqp_args
    d.H_inv, d.T_sigma, d.T_free, d.span_ends, d.yaw = assemble_args
    return d


@numba.njit(cache=True, nogil=True)
def replan_fused(sigma0, ref, t, d, out, breaks):  # pragma: no cover
    """The whole re-plan in one compiled call: input checks, QP vectors, DAQP's warm re-solve
    (its C library), solution check, plan coefficients (``d``: a :class:`ReplanData`).
    Returns (outcome, DAQP exit flag or 0, iterations, start violation); whether the exit flag
    is a usable solution is the caller's decision (no DAQP constant is compiled in here)."""
    for j in range(sigma0.shape[0]):
        for k in range(sigma0.shape[1]):
            if not np.isfinite(sigma0[j, k]):
                return BAD_INPUT, 0, 0, 0.0
    f, x = d.f, d.x
    violation = replan_vectors(
        sigma0, ref, t, d.F_sigma, d.F_ref, d.Ca_fixed, d.C, d.row_point, d.row_type, d.b_rows,
        d.n_qp, d.acc, f, d.upper, d.tab_t, d.tab_v, d.offsets,
    )  # fmt: skip
    if np.isnan(violation):
        return BAD_VECTORS, 0, 0, violation
    if violation > START_TOLERANCE:
        return BAD_START, 0, 0, violation
    flag, iterations = daqp_solve_warm(
        d.daqp_addresses, d.daqp_result, d.daqp_flag_at, d.daqp_iter_at
    )
    for i in range(x.size):
        if not np.isfinite(x[i]):
            return BAD_SOLUTION, flag, iterations, violation
    assemble_coeffs(
        sigma0, x, f[x.size :], d.H_inv, d.T_sigma, d.T_free, d.span_ends, d.yaw, t, out, breaks
    )
    return SOLVED, flag, iterations, violation
