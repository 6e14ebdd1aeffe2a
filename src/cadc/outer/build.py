"""Building the MPC's QP from its settings: every matrix, once, as a pure function.

The cost (21)/(33) per flat output, the initial condition (eq. 34 generalised), the constraint
rows of set (20) on the acceleration spline's control points (or at samples), and the maps from
a QP solution to the plan's Taylor coefficients. :class:`~cadc.outer.mpc.FlatnessMPC` holds the
result and does only the per-re-plan work.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from cadc._typing import FloatArray
from cadc.flat.bspline import BSplineBasis
from cadc.outer.qp import INFINITY
from cadc.outer.rows import THRUST_ROWS, TILT_ROWS, constraint_rows
from cadc.outer.spline import derivative_hull, initial_condition_map, output_cost
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

#: [m/s^2] the QP's bounds are tightened by this much so that a solver tolerance never
#: turns into a constraint violation of the plan.
BOUND_MARGIN = 1e-6


@dataclass(frozen=True, eq=False)
class QpMatrices:
    """The constant data of the MPC's QP and of its plan extraction (see :func:`build_qp`)."""

    horizon: Any
    basis: Any
    n_fixed: Any
    n_free: Any
    E_inv: Any
    node_times: Any
    Mf_sigma: Any
    Mf_ref: Any
    F_sigma: Any
    F_ref: Any
    H_free_inv: Any
    n_qp_rows: Any
    R_sigma: Any
    Ca_fixed: Any
    C_rows: Any
    row_point: Any
    row_type: Any
    acc: Any
    b_rows: Any
    lower: Any
    H: Any
    A: Any
    C_sigma: Any
    C_free: Any
    coef_shape: Any
    T_sigma: Any
    T_free: Any


def build_qp(settings: MpcSettings, params: QuadrotorParams) -> QpMatrices:
    """Every matrix of the MPC for ``settings`` and the controller's model ``params``."""
    T = settings.horizon
    horizon = T
    basis = BSplineBasis.clamped(settings.degree, settings.interior_knots)
    n, p = basis.n, basis.degree
    c = n_fixed = settings.continuity + 1
    n_free = nv = n - c
    fixed, free = slice(0, c), slice(c, n)

    # Initial condition (eq. 34 generalised): sigma0[r] = N^(r)(0) P / T^r, r < c.
    E_inv = initial_condition_map(basis, T, c)

    # Cost (33) per output: P' H0 P - 2 P' g, g = G_ref @ r_nodes.
    H0, G_ref, node_times = output_cost(
        basis,
        T,
        settings.terminal_weight,
        settings.tracking_weight,
        settings.acceleration_weight,
    )
    F_sigma = 2.0 * H0[free, fixed] @ E_inv  # (nv, c)
    F_ref = -2.0 * G_ref[free]  # (nv, nodes + 1)
    eye4 = np.eye(4)
    # Flattened so that a re-plan is two matrix-vector products: f = [x, y, z, yaw] blocks
    # from sigma0.ravel() (order [output, derivative]) and ref.ravel() (order [node, output]).
    Mf_sigma = np.kron(eye4, F_sigma)
    Mf_ref = np.einsum("iq,jk->jiqk", F_ref, eye4).reshape(4 * nv, -1)
    F_sigma, F_ref = F_sigma, np.ascontiguousarray(F_ref)
    H_free = 2.0 * H0[free, free]
    H_free_inv = np.linalg.inv(H_free)  # yaw: unconstrained optimum

    # Constraints on the accelerations: Acc = Ca @ P (eps control points -> m/s^2). Each
    # row is (point p, type r) of constraint_rows: C[r] . acc[p] <= b[r].
    C, b = constraint_rows(settings, params)
    if settings.constraint_form == "continuous":
        # Tilt rows on the refined hull (tight where the manoeuvre saturates); the
        # vertical rows (thrust floor and ceiling) on the coarse hull, which bounds the
        # curve as well: they rarely bind, and each refined point costs QP rows.
        D2 = basis.derivative_matrix(2) / T**2
        refined = derivative_hull(
            basis,
            T,
            2,
            settings.hull_refinement,
            settings.hull_refinement_tail,
            split=settings.replan_interval / T,
        )
        Ca: FloatArray = np.vstack([refined, D2])
        m_t = refined.shape[0]
        pairs = [(q, r) for q in range(m_t) for r in TILT_ROWS]
        pairs += [(m_t + q, r) for q in range(D2.shape[0]) for r in THRUST_ROWS]
    else:
        Ca = basis.evaluate(np.linspace(0.0, 1.0, settings.samples), 2) / T**2
        pairs = [(q, r) for q in range(Ca.shape[0]) for r in range(6)]
    row_point = np.array([q for q, _ in pairs], dtype=np.int64)
    row_type = np.array([r for _, r in pairs], dtype=np.int64)
    A_full = np.zeros((len(pairs), 3 * nv))
    for j in range(3):
        A_full[:, j * nv : (j + 1) * nv] = C[row_type, j : j + 1] * Ca[row_point][:, free]
    Ca_fixed = Ca[:, fixed] @ E_inv  # accelerations from sigma0 alone
    # rows fixed by sigma0: value = R_sigma @ sigma0.ravel() (sigma0 ordered [j, k])
    R_sigma = (C[row_type][:, :, None] * Ca_fixed[row_point][:, None, :]).reshape(len(pairs), 4 * c)
    # rows that involve free control points go to the QP (first), the others are checked
    reaches = np.linalg.norm(A_full, axis=1) > 1e-12
    order = np.argsort(~reaches, kind="stable")
    n_qp_rows = n_qp = int(np.count_nonzero(reaches))
    R_sigma = np.ascontiguousarray(R_sigma[order])
    Ca_fixed = np.ascontiguousarray(Ca_fixed)
    C_rows = C
    row_point = row_point[order]
    row_type = row_type[order]
    acc = np.empty((Ca.shape[0], 3))
    b_rows = b[row_type].copy()  # row_type is already in QP order
    b_rows[:n_qp] -= BOUND_MARGIN
    lower = np.full(n_qp, -INFINITY)
    H = np.kron(np.eye(3), H_free)
    A = np.ascontiguousarray(A_full[order][:n_qp])
    taylor = basis.taylor_matrix(T).reshape(-1, n)  # (s (p+1), n)
    # plan coefficients (s, p+1, 4).ravel() = C_sigma @ sigma0.ravel() + C_free @ free
    C_sigma = np.einsum("rk,jl->rjlk", taylor[:, fixed] @ E_inv, eye4).reshape(
        4 * taylor.shape[0], 4 * c
    )
    C_free = np.einsum("ri,jl->rjli", taylor[:, free], eye4).reshape(4 * taylor.shape[0], 4 * nv)
    coef_shape = (basis.spans.size - 1, p + 1, 4)
    T_sigma = np.ascontiguousarray(taylor[:, fixed] @ E_inv)
    T_free = np.ascontiguousarray(taylor[:, free])
    return QpMatrices(
        horizon=horizon,
        basis=basis,
        n_fixed=n_fixed,
        n_free=n_free,
        E_inv=E_inv,
        node_times=node_times,
        Mf_sigma=Mf_sigma,
        Mf_ref=Mf_ref,
        F_sigma=F_sigma,
        F_ref=F_ref,
        H_free_inv=H_free_inv,
        n_qp_rows=n_qp_rows,
        R_sigma=R_sigma,
        Ca_fixed=Ca_fixed,
        C_rows=C_rows,
        row_point=row_point,
        row_type=row_type,
        acc=acc,
        b_rows=b_rows,
        lower=lower,
        H=H,
        A=A,
        C_sigma=C_sigma,
        C_free=C_free,
        coef_shape=coef_shape,
        T_sigma=T_sigma,
        T_free=T_free,
    )


#: how many distinct (settings, vehicle model) QPs :func:`shared_qp` keeps per process
SHARED_QPS = 16
_SHARED: OrderedDict[str, QpMatrices] = OrderedDict()
_SHARED_LOCK = threading.Lock()


def shared_qp(settings: MpcSettings, params: QuadrotorParams) -> QpMatrices:
    """:func:`build_qp`, built once per process for each distinct ``(settings, params)``.

    The matrices depend on nothing else, so the flights of a campaign that share the MPC's
    settings and the controller's model of the vehicle share one build (the last
    :data:`SHARED_QPS` are kept). Each call returns its own copy of every array: an MPC moves
    its bounds in place and writes into its buffers, and no two MPCs may share them. The numbers
    are :func:`build_qp`'s, bit for bit.
    """
    key = f"{settings.model_dump_json()}|{params.model_dump_json()}"
    with _SHARED_LOCK:  # threads of one worker may build MPCs at once
        q = _SHARED.get(key)
        if q is None:
            q = build_qp(settings, params)
            _SHARED[key] = q
            while len(_SHARED) > SHARED_QPS:
                _SHARED.popitem(last=False)
        else:
            _SHARED.move_to_end(key)
    copies = {
        f.name: getattr(q, f.name).copy()
        for f in dataclasses.fields(q)
        if isinstance(getattr(q, f.name), np.ndarray)
    }
    return dataclasses.replace(q, **copies)
