"""The constrained flatness MPC of section 4: B-spline flat outputs, a small QP per re-plan.

Cost (21)/(33): ``Q |z(t+T) - z_r(t+T)|^2 + int (R |z - z_r|^2 + S |z''|^2) dtau`` with scalar
weights times identity. The first ``c = continuity + 1`` control points of every output are
fixed by the initial condition (eq. 34 generalised: the lower-triangular system of the basis
derivatives at eps = 0 is solved, not hard-coded). The constraints (20), generalised to a tilt
bound alpha (``|x''|, |y''| <= tan(alpha) (g - z'')``) plus the thrust floor and ceiling of
SPEC §4.4, are imposed either on the control points of the acceleration spline after knot
insertion (``constraint_form = "continuous"``: by the convex-hull property they then hold at
every instant) or at sample points (``"samples"``, the paper's form).

Every matrix is built once in the constructor; a re-plan only forms the vectors that depend on
the initial condition and the reference, and solves. Yaw enters no constraint, so its control
points have a closed-form optimum (a precomputed linear map) and the QP holds x, y, z only.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flat.bspline import BSplineBasis
from cadc.flat.flatness import measured_flat_state
from cadc.flat.plan import Plan
from cadc.outer import daqp_c
from cadc.outer.qp import INFINITY, DaqpBackend, QpBackend, QpStatus, make_backend
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings, hover_feasibility_problem

#: [m/s^2] the QP's bounds are tightened by this much so that a solver tolerance never
#: turns into a constraint violation of the plan.
BOUND_MARGIN = 1e-6
#: [m/s^2] slack allowed on rows fixed by the initial condition alone before a start is
#: declared infeasible.
START_TOLERANCE = 1e-7


class ReferenceLike(Protocol):
    def evaluate_many(self, ts: FloatArray) -> FloatArray:
        """(k,) times [s] -> (k, 4) [x, y, z, psi]."""
        ...


class MpcStatus(enum.Enum):
    OPTIMAL = "optimal"
    INFEASIBLE_START = "infeasible_start"  # the initial condition alone violates a constraint
    INVALID_INPUT = "invalid_input"  # a non-finite initial condition (a bad measurement)
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"


class MpcResult(NamedTuple):
    """Outcome of one re-plan: the plan to fly now, and what happened (immutable)."""

    plan: Plan
    status: MpcStatus
    fallback: bool  # True when ``plan`` is the previous (or a hold) plan, not a new solution
    solve_time_s: float
    iterations: int = 0
    detail: str = ""


@dataclass
class MpcStats:
    solves: int = 0
    failures: int = 0
    solve_times_s: list[float] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)  # (t, status, detail)


# Constraint row types on the accelerations [a_x, a_y, a_z, a_psi] of one point.
_ROW_NAMES = ("x+z tilt", "-x+z tilt", "y+z tilt", "-y+z tilt", "thrust floor", "thrust ceiling")


def constraint_rows(
    settings: MpcSettings, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray]:
    """Coefficients (6, 4) on ``[x'', y'', z'', psi'']`` and upper bounds (6,) of set (20).

    With ``t = tan(max_tilt)``: ``±x'' + t z'' <= t g``, ``±y'' + t z'' <= t g`` (pitch exact,
    roll an inner approximation, SPEC §4.4), ``z'' <= g - eps`` (thrust floor ``m eps``) and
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


@numba.njit(cache=True, nogil=True)
def _sample_table(tab_t, tab_v, t, offsets, ref):  # pragma: no cover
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
def _replan_vectors(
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
        _sample_table(tab_t, tab_v, t, offsets, ref)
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
def _assemble_coeffs(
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
_SOLVED, _BAD_INPUT, _BAD_VECTORS, _BAD_START, _BAD_SOLUTION = range(5)
_NON_FINITE_START = "non-finite initial condition"
_BAD_VECTORS_DETAIL = (
    "non-finite QP vectors: a non-finite reference, or an initial condition too large"
)


def _infeasible_start(violation: float) -> str:
    return f"initial condition violates the constraints by {violation:.3g} m/s^2"


@structref.register
class _ReplanDataType(types.StructRef):
    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class _ReplanData(structref.StructRefProxy):
    """What the fused re-plan reads and writes besides its inputs, as one argument (numba
    unboxes one struct reference in a third of the time of two dozen arrays)."""


_F2, _F1, _I1 = types.float64[:, ::1], types.float64[::1], types.int64[::1]
_REPLAN_TYPE = _ReplanDataType(
    [
        # QP vectors (_replan_vectors)
        ("F_sigma", _F2), ("F_ref", _F2), ("Ca_fixed", _F2), ("C", _F2), ("row_point", _I1),
        ("row_type", _I1), ("b_rows", _F1), ("n_qp", types.int64), ("acc", _F2), ("f", _F1),
        ("upper", _F1), ("tab_t", _F1), ("tab_v", _F2), ("offsets", _F1),
        # DAQP's workspace (cadc.outer.daqp_c.DaqpWorkspace) and its solution
        ("daqp_addresses", types.intp[::1]), ("daqp_result", types.int32[::1]),
        ("daqp_flag_at", types.int64), ("daqp_iter_at", types.int64), ("x", _F1),
        # plan extraction (_assemble_coeffs)
        ("H_inv", _F2), ("T_sigma", _F2), ("T_free", _F2), ("span_ends", _F1), ("yaw", _F1),
    ]
)  # fmt: skip
structref.define_boxing(_ReplanDataType, _ReplanData)


@numba.njit(cache=True)
def _new_replan_data(vector_args, daqp_args, assemble_args):  # pragma: no cover
    """A :class:`_ReplanData` from the argument tuples of the three kernels it joins."""
    d = structref.new(_REPLAN_TYPE)
    (d.F_sigma, d.F_ref, d.Ca_fixed, d.C, d.row_point, d.row_type, d.b_rows, d.n_qp, d.acc, d.f,
     d.upper, d.tab_t, d.tab_v, d.offsets) = vector_args  # fmt: skip
    d.daqp_addresses, d.daqp_result, d.daqp_flag_at, d.daqp_iter_at, d.x = daqp_args
    d.H_inv, d.T_sigma, d.T_free, d.span_ends, d.yaw = assemble_args
    return d


@numba.njit(cache=True, nogil=True)
def _replan_fused(sigma0, ref, t, d, out, breaks):  # pragma: no cover
    """The whole re-plan in one compiled call: input checks, QP vectors, DAQP's warm re-solve
    (its C library), solution check, plan coefficients (``d``: a :class:`_ReplanData`).
    Returns (outcome, DAQP exit flag or 0, iterations, start violation); whether the exit flag
    is a usable solution is the caller's decision (no DAQP constant is compiled in here)."""
    for j in range(sigma0.shape[0]):
        for k in range(sigma0.shape[1]):
            if not np.isfinite(sigma0[j, k]):
                return _BAD_INPUT, 0, 0, 0.0
    f, x = d.f, d.x
    violation = _replan_vectors(
        sigma0, ref, t, d.F_sigma, d.F_ref, d.Ca_fixed, d.C, d.row_point, d.row_type, d.b_rows,
        d.n_qp, d.acc, f, d.upper, d.tab_t, d.tab_v, d.offsets,
    )  # fmt: skip
    if np.isnan(violation):
        return _BAD_VECTORS, 0, 0, violation
    if violation > START_TOLERANCE:
        return _BAD_START, 0, 0, violation
    flag, iterations = daqp_c.solve_warm(
        d.daqp_addresses, d.daqp_result, d.daqp_flag_at, d.daqp_iter_at
    )
    for i in range(x.size):
        if not np.isfinite(x[i]):
            return _BAD_SOLUTION, flag, iterations, violation
    _assemble_coeffs(
        sigma0, x, f[x.size :], d.H_inv, d.T_sigma, d.T_free, d.span_ends, d.yaw, t, out, breaks
    )
    return _SOLVED, flag, iterations, violation


class FlatnessMPC:
    """The outer loop: re-plans every ``replan_interval`` from the current initial condition.

    Parameters
    ----------
    settings : MpcSettings
    params : QuadrotorParams — the controller's model of the vehicle
    reference : object with ``evaluate_many(ts (k,)) -> (k, 4)`` — the user's y_r(t)
    solver : str, optional — QP backend name, overriding ``settings.solver``
    compiled : bool — form the QP vectors and the plan with the compiled (numba) helpers;
        False uses numpy (the reference; both give the same numbers)
    daqp_interface : ``"auto"``, ``"c"`` or ``"python"`` — how DAQP is called
        (:class:`cadc.outer.qp.DaqpBackend`). With the C interface and ``compiled``, the whole
        re-plan is one compiled call; ``"python"`` keeps DAQP's Python layer (the reference).
    """

    def __init__(
        self,
        settings: MpcSettings,
        params: QuadrotorParams,
        reference: ReferenceLike,
        solver: str | None = None,
        compiled: bool = True,
        daqp_interface: str = "auto",
    ) -> None:
        problem = hover_feasibility_problem(
            settings, params.mass, params.gravity, params.max_thrust
        )
        if problem is not None:
            raise ConfigError(problem)
        self.compiled = compiled
        self.settings = settings
        self.params = params
        self.reference = reference
        T = settings.horizon
        self.horizon = T
        self.basis = basis = BSplineBasis.clamped(settings.degree, settings.interior_knots)
        n, p = basis.n, basis.degree
        c = self.n_fixed = settings.continuity + 1
        self.n_free = nv = n - c
        fixed, free = slice(0, c), slice(c, n)

        # Initial condition (eq. 34 generalised): sigma0[r] = N^(r)(0) P / T^r, r < c.
        E = np.array([basis.evaluate(0.0, r)[:c] / T**r for r in range(c)])
        self._E_inv = np.linalg.inv(E)

        # Cost (33) per output: P' H0 P - 2 P' g, g = G_ref @ r_nodes.
        wq, wr, ws = (
            settings.terminal_weight,
            settings.tracking_weight,
            settings.acceleration_weight,
        )
        N1 = basis.evaluate(1.0)
        H0 = wq * np.outer(N1, N1) + wr * T * basis.gram(0) + ws * basis.gram(2) / T**3
        nodes, weights = basis.quadrature(p + 1)
        self._node_times = np.concatenate([nodes * T, [T]])  # relative to the re-plan time
        G_ref = np.column_stack(
            [wr * T * (basis.evaluate(nodes) * weights[:, None]).T, wq * N1[:, None]]
        )
        F_sigma = 2.0 * H0[free, fixed] @ self._E_inv  # (nv, c)
        F_ref = -2.0 * G_ref[free]  # (nv, nodes + 1)
        eye4 = np.eye(4)
        # Flattened so that a re-plan is two matrix-vector products: f = [x, y, z, yaw] blocks
        # from sigma0.ravel() (order [output, derivative]) and ref.ravel() (order [node, output]).
        self._Mf_sigma = np.kron(eye4, F_sigma)
        self._Mf_ref = np.einsum("iq,jk->jiqk", F_ref, eye4).reshape(4 * nv, -1)
        self._F_sigma, self._F_ref = F_sigma, np.ascontiguousarray(F_ref)
        H_free = 2.0 * H0[free, free]
        self._H_free_inv = np.linalg.inv(H_free)  # yaw: unconstrained optimum

        # Constraints on the accelerations: Acc = Ca @ P (eps control points -> m/s^2). Each
        # row is (point p, type r) of constraint_rows: C[r] . acc[p] <= b[r].
        C, b = constraint_rows(settings, params)
        if settings.constraint_form == "continuous":
            # Tilt rows on the refined hull (tight where the manoeuvre saturates); the
            # vertical rows (thrust floor and ceiling) on the coarse hull, which bounds the
            # curve as well: they rarely bind, and each refined point costs QP rows.
            acc_basis = basis.derivative_basis(2)
            D2 = basis.derivative_matrix(2) / T**2
            refine = acc_basis.insert_knots_matrix(
                acc_basis.refined_knots(
                    settings.hull_refinement,
                    settings.hull_refinement_tail,
                    split=settings.replan_interval / T,
                )
            )
            Ca: FloatArray = np.vstack([refine @ D2, D2])
            m_t = refine.shape[0]
            pairs = [(q, r) for q in range(m_t) for r in range(4)]
            pairs += [(m_t + q, r) for q in range(D2.shape[0]) for r in (4, 5)]
        else:
            Ca = basis.evaluate(np.linspace(0.0, 1.0, settings.samples), 2) / T**2
            pairs = [(q, r) for q in range(Ca.shape[0]) for r in range(6)]
        row_point = np.array([q for q, _ in pairs], dtype=np.int64)
        row_type = np.array([r for _, r in pairs], dtype=np.int64)
        A_full = np.zeros((len(pairs), 3 * nv))
        for j in range(3):
            A_full[:, j * nv : (j + 1) * nv] = C[row_type, j : j + 1] * Ca[row_point][:, free]
        Ca_fixed = Ca[:, fixed] @ self._E_inv  # accelerations from sigma0 alone
        # rows fixed by sigma0: value = R_sigma @ sigma0.ravel() (sigma0 ordered [j, k])
        R_sigma = (C[row_type][:, :, None] * Ca_fixed[row_point][:, None, :]).reshape(
            len(pairs), 4 * c
        )
        # rows that involve free control points go to the QP (first), the others are checked
        reaches = np.linalg.norm(A_full, axis=1) > 1e-12
        order = np.argsort(~reaches, kind="stable")
        self._n_qp_rows = n_qp = int(np.count_nonzero(reaches))
        self._R_sigma = np.ascontiguousarray(R_sigma[order])
        self._Ca_fixed = np.ascontiguousarray(Ca_fixed)
        self._C_rows = C
        self._row_point = row_point[order]
        self._row_type = row_type[order]
        self._acc = np.empty((Ca.shape[0], 3))
        self._b_rows = b[row_type][order].copy()
        self._b_rows[:n_qp] -= BOUND_MARGIN
        self._lower = np.full(n_qp, -INFINITY)
        self.H = np.kron(np.eye(3), H_free)
        self.A = np.ascontiguousarray(A_full[order][:n_qp])
        self.backend: QpBackend = make_backend(
            solver or settings.solver, self.H, self.A, daqp_interface=daqp_interface
        )
        taylor = basis.taylor_matrix(T).reshape(-1, n)  # (s (p+1), n)
        # plan coefficients (s, p+1, 4).ravel() = C_sigma @ sigma0.ravel() + C_free @ free
        self._C_sigma = np.einsum("rk,jl->rjlk", taylor[:, fixed] @ self._E_inv, eye4).reshape(
            4 * taylor.shape[0], 4 * c
        )
        self._C_free = np.einsum("ri,jl->rjli", taylor[:, free], eye4).reshape(
            4 * taylor.shape[0], 4 * nv
        )
        self._coef_shape = (basis.spans.size - 1, p + 1, 4)
        self._T_sigma = np.ascontiguousarray(taylor[:, fixed] @ self._E_inv)
        self._T_free = np.ascontiguousarray(taylor[:, free])
        # buffers and argument tuples of the compiled re-plan (built once)
        self._span_ends = basis.spans * T
        self._f: FloatArray = np.empty(4 * nv)
        self._f_xyz, self._f_yaw = self._f[: 3 * nv], self._f[3 * nv :]
        self._upper: FloatArray = np.empty(n_qp)
        self._vector_args: tuple[Any, ...] = (
            self._F_sigma, self._F_ref, self._Ca_fixed, self._C_rows, self._row_point,
            self._row_type, self._b_rows, n_qp, self._acc, self._f, self._upper,
        )  # fmt: skip
        self._assemble_args = (
            self._H_free_inv, self._T_sigma, self._T_free, self._span_ends, np.empty(nv)
        )  # fmt: skip
        # a piecewise-linear reference (step, waypoints) is sampled inside the compiled kernel
        table = getattr(reference, "table", None)
        tab = table() if callable(table) else None
        self._ref_buffer: FloatArray = np.empty((self._node_times.size, 4))
        empty = (np.zeros(0), np.zeros((0, 4)))
        self._table = (np.ascontiguousarray(tab[0]), np.ascontiguousarray(tab[1])) if tab else empty
        self._vector_args = (*self._vector_args, *self._table, self._node_times)
        self._free = np.empty(4 * nv)
        self._start_violation = 0.0

        # DAQP through its C library: the whole re-plan is one compiled call
        self._workspace: Any = None  # cadc.outer.daqp_c.DaqpWorkspace on that path
        self._fused_data: Any = None
        if compiled and isinstance(self.backend, DaqpBackend) and self.backend.interface == "c":
            ws = self.backend.prepare(self._lower, self._f_xyz, self._upper)
            if ws is not None:
                self._workspace = ws
                daqp_args = (
                    ws.addresses, ws.result_ints, daqp_c.RESULT_FLAG_AT, daqp_c.RESULT_ITER_AT, ws.x
                )  # fmt: skip
                self._fused_data = _new_replan_data(
                    self._vector_args, daqp_args, self._assemble_args
                )
                # load the compiled kernel now (a NaN input returns at once, touching nothing),
                # so that the first re-plan's time is that of a re-plan
                _replan_fused(
                    np.full((4, c), np.nan), self._ref_buffer, 0.0, self._fused_data,
                    np.empty((self._T_sigma.shape[0], 4)), np.empty(self._span_ends.size),
                )  # fmt: skip

        self.plan: Plan | None = None
        self.stats = MpcStats()

    # ------------------------------------------------------------------ per re-plan
    def qp_vectors(self, t: float, sigma0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The vectors of the QP at time ``t`` from the initial condition ``sigma0`` (4, c).

        Returns
        -------
        f : (3 nv,) ndarray — linear cost of the x, y, z free control points
        upper : (rows,) ndarray — upper bounds of the QP rows
        f_yaw : (nv,) ndarray — linear cost of the yaw free control points
        """
        ref = self._evaluate_reference(t)
        if isinstance(ref, str):
            raise ValueError(ref)
        return self._vectors(t, np.ascontiguousarray(sigma0, dtype=float), ref)

    def _vectors(
        self, t: float, sigma0: FloatArray, ref: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n_qp, nv3 = self._n_qp_rows, 3 * self.n_free
        if self.compiled:
            empty = (np.zeros(0), np.zeros((0, 4)), self._node_times)
            args = (*self._vector_args[:-3], *empty)
            self._start_violation = _replan_vectors(sigma0, ref, t, *args)
            return self._f[:nv3].copy(), self._upper.copy(), self._f[nv3:].copy()
        gap = (sigma0[3, 0] - ref[0, 3]) / (2.0 * math.pi)
        turns = round(gap) if math.isfinite(gap) else 0
        if turns:  # unwrap the reference yaw next to the current one
            ref = ref.copy()
            ref[:, 3] += 2.0 * math.pi * turns
        s0 = sigma0.ravel()
        with np.errstate(over="ignore", invalid="ignore"):  # reported below, as NaN
            f = self._Mf_sigma @ s0 + self._Mf_ref @ ref.ravel()
            rows = self._b_rows - self._R_sigma @ s0  # slack of every row
        self._start_violation = float(max(-rows[n_qp:].min(initial=0.0), 0.0))
        if not (np.isfinite(f).all() and np.isfinite(rows).all()):  # as the compiled kernel
            self._start_violation = math.nan
        return f[:nv3], rows[:n_qp], f[nv3:]

    def solve(self, t: float, sigma0: FloatArray) -> MpcResult:
        """Solve the QP for a plan starting at ``t`` with initial condition ``sigma0`` (4, c).

        Never raises for an infeasible or failed solve or a malformed input (a bad time, a
        wrong shape, a reference that fails or returns the wrong shape): the status says what
        happened and ``plan`` is the previous plan (or a hold plan when there is none).
        """
        start = time.perf_counter()
        checked = self._checked_inputs(t, sigma0)
        if isinstance(checked, str):
            t_hold = float(t) if isinstance(t, int | float) and math.isfinite(t) else 0.0
            hold = np.zeros((4, self.n_fixed))  # a hold plan at the origin if no plan yet
            return self._fail(t_hold, hold, MpcStatus.INVALID_INPUT, start, 0, checked)
        t, sigma0, ref = checked
        if self._workspace is not None and self._workspace.ready:
            return self._solve_fused(t, sigma0, ref, start)
        if not np.isfinite(sigma0).all():
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, _NON_FINITE_START)
        if self.compiled:  # the lean path: vectors straight into preallocated buffers
            self._start_violation = _replan_vectors(sigma0, ref, t, *self._vector_args)
            f: FloatArray = self._f_xyz
            upper: FloatArray = self._upper
            f_yaw: FloatArray = self._f_yaw
        else:
            f, upper, f_yaw = self._vectors(t, sigma0, ref)
        if math.isnan(self._start_violation):
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, _BAD_VECTORS_DETAIL)
        if self._start_violation > START_TOLERANCE:
            detail = _infeasible_start(self._start_violation)
            return self._fail(t, sigma0, MpcStatus.INFEASIBLE_START, start, 0, detail)
        sol = self.backend.solve(f, upper, self._lower)
        if sol.status is not QpStatus.OPTIMAL or sol.x is None:
            status = (
                MpcStatus.INFEASIBLE
                if sol.status is QpStatus.INFEASIBLE
                else MpcStatus.SOLVER_ERROR
            )
            return self._fail(t, sigma0, status, start, sol.iterations, sol.detail)
        plan = self._assemble(t, sigma0, sol.x, f_yaw)
        elapsed = time.perf_counter() - start
        return MpcResult(plan, MpcStatus.OPTIMAL, False, elapsed, sol.iterations)

    def _checked_inputs(self, t: Any, sigma0: Any) -> tuple[float, FloatArray, FloatArray] | str:
        """(t, sigma0, reference at the nodes) as the kernels need them, or what is wrong."""
        try:
            t = float(t)
            sigma0 = np.ascontiguousarray(sigma0, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            return f"re-plan time and initial condition must be numbers: {exc}"
        if not math.isfinite(t):
            return f"non-finite re-plan time {t!r}"
        if sigma0.shape != (4, self.n_fixed):
            return f"initial condition of shape {sigma0.shape}, expected (4, {self.n_fixed})"
        if self.compiled and self._table[0].size > 0:
            return t, sigma0, self._ref_buffer  # the kernel samples the table itself
        ref = self._evaluate_reference(t)
        return ref if isinstance(ref, str) else (t, sigma0, ref)

    def _evaluate_reference(self, t: float) -> FloatArray | str:
        """The user's reference at the quadrature nodes, (nodes, 4) float64, or what is wrong."""
        try:
            ref = self.reference.evaluate_many(t + self._node_times)
            ref = np.ascontiguousarray(ref, dtype=np.float64)
        except Exception as exc:  # the user's code: report it, never crash the loop
            return f"the reference failed at t = {t:g}: {type(exc).__name__}: {exc}"
        if ref.shape != self._ref_buffer.shape:
            return f"the reference returned shape {ref.shape}, expected {self._ref_buffer.shape}"
        return ref

    def _solve_fused(
        self, t: float, sigma0: FloatArray, ref: FloatArray, start: float
    ) -> MpcResult:
        """:meth:`solve` as one compiled call (vectors, DAQP, plan)."""
        coeffs = np.empty((self._T_sigma.shape[0], 4))
        breaks = np.empty(self._span_ends.size)
        outcome, flag, iterations, violation = _replan_fused(
            sigma0, ref, t, self._fused_data, coeffs, breaks
        )
        self._start_violation = violation
        if outcome == _SOLVED and flag in daqp_c.ACCEPTED_FLAGS:
            plan = Plan(t, self.horizon, breaks, coeffs.reshape(self._coef_shape))
            elapsed = time.perf_counter() - start
            return MpcResult(plan, MpcStatus.OPTIMAL, False, elapsed, iterations)
        if outcome == _BAD_INPUT:
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, _NON_FINITE_START)
        if outcome == _BAD_VECTORS:
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, _BAD_VECTORS_DETAIL)
        if outcome == _BAD_START:
            detail = _infeasible_start(violation)
            return self._fail(t, sigma0, MpcStatus.INFEASIBLE_START, start, 0, detail)
        # DAQP failed, or gave a non-finite solution: its active set is stale, start afresh
        self._workspace.reset()
        if outcome == _BAD_SOLUTION and flag in daqp_c.ACCEPTED_FLAGS:
            detail = f"daqp exitflag {flag} with a non-finite solution"
        else:
            detail = f"daqp exitflag {flag}"
        infeasible = DaqpBackend.qp_status(flag) is QpStatus.INFEASIBLE
        status = MpcStatus.INFEASIBLE if infeasible else MpcStatus.SOLVER_ERROR
        return self._fail(t, sigma0, status, start, iterations, detail)

    def _assemble(
        self, t: float, sigma0: FloatArray, free_xyz: FloatArray, f_yaw: FloatArray
    ) -> Plan:
        """The plan from the QP's x, y, z solution and the yaw optimum ``-H^-1 f_yaw``."""
        if self.compiled:
            coeffs = np.empty((self._T_sigma.shape[0], 4))
            breaks = np.empty(self._span_ends.size)
            _assemble_coeffs(sigma0, free_xyz, f_yaw, *self._assemble_args, t, coeffs, breaks)
            return Plan(t, self.horizon, breaks, coeffs.reshape(self._coef_shape))
        else:
            free = self._free
            free[: free_xyz.size] = free_xyz
            free[free_xyz.size :] = -self._H_free_inv @ f_yaw
            coeffs = self._C_sigma @ sigma0.ravel() + self._C_free @ free
        return Plan(
            t0=t, horizon=self.horizon, breaks=t + self._span_ends,
            coeffs=coeffs.reshape(self._coef_shape),
        )  # fmt: skip

    def _fail(
        self, t: float, sigma0: FloatArray, status: MpcStatus, start: float, iters: int, detail: str
    ) -> MpcResult:
        # the previous plan, or (before the first) a hold plan at the finite part of sigma0
        plan = (
            self.plan
            if self.plan is not None
            else Plan.hold(
                t, self.horizon, np.nan_to_num(sigma0[0:3, 0]), float(np.nan_to_num(sigma0[3, 0]))
            )
        )
        return MpcResult(plan, status, True, time.perf_counter() - start, iters, detail)

    # ------------------------------------------------------------------ receding horizon
    def initial_condition(self, t: float, x: FloatArray, thrust: float) -> FloatArray:
        """The initial condition (4, c) of the plan starting at ``t``.

        ``"plan"``: the previous plan's flat outputs at ``t`` (a continuous reference);
        ``"measured"`` or no previous plan: position, velocity, yaw and yaw rate from the state,
        acceleration from the attitude and the applied thrust through eq. (6), and the higher
        derivatives from the previous plan (zero before the first plan).
        """
        c = self.n_fixed
        prev = self.plan.evaluate(t)[:, :c] if self.plan is not None else None
        if self.settings.initial_condition == "plan" and prev is not None:
            return prev
        sigma0 = measured_flat_state(x, thrust, self.params, c - 1)
        if prev is not None and c > 3:
            sigma0[:, 3:] = prev[:, 3:]
        if prev is not None:
            sigma0[3, 2:] = prev[3, 2:]
        return sigma0

    def step(self, t: float, x: FloatArray, thrust: float) -> MpcResult:
        """Re-plan at ``t`` from the measured state ``x`` (12,) and the applied thrust [N].

        Keeps flying the previous plan when the solve fails; counts solves and failures.
        """
        sigma0 = self.initial_condition(t, x, thrust)
        result = self.solve(t, sigma0)
        self.stats.solves += 1
        self.stats.solve_times_s.append(result.solve_time_s)
        if result.status is not MpcStatus.OPTIMAL:
            self.stats.failures += 1
            self.stats.events.append((t, result.status.value, result.detail))
        self.plan = result.plan
        return result
