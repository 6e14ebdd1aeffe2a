"""Keeping the MPC's QP feasible: the projected start, the relaxed re-plan, the eased start.

Three pure pieces the receding horizon (:meth:`cadc.outer.mpc.FlatnessMPC.step`) uses when the
plain QP cannot be solved (``docs/recursive-feasibility.md`` gives the argument):

- :func:`project_start` pulls a start acceleration that lies outside set (20) back onto it,
  along the ray to zero acceleration (a level hover, inside the set), and says how far out it
  was;
- :class:`RelaxedQp` replaces the convex-hull rows that touch the fixed control points (which
  the fixed points alone may violate while the curve is within the bounds) by set (20) on the
  plan's own acceleration on the inner loop's grid over the flown interval, finds the least
  slack that makes the rows feasible (stage 1, a linear program) and solves the MPC's cost
  under the rows relaxed by it (stage 2);
- :func:`eased_start` scales the start's jerk and snap (which no sensor measures) by the
  largest share in [0, 1] with which the plain QP is feasible, when the relaxed plan would
  leave set (20) on the dt grid of its horizon (:func:`plan_violation`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cadc._typing import FloatArray
from cadc.flat.bspline import BSplineBasis
from cadc.flat.plan import Plan
from cadc.outer.build import BOUND_MARGIN
from cadc.outer.qp import INFINITY, QpStatus, make_backend

#: a row whose coefficients on the initial condition are below this is "free only"
FIXED_ROW_TOL = 1e-12
#: weight of the flown interval's slack against that of the later hull rows in stage 1
GRID_PRIORITY = 1e3
#: [m/s^2] added to the stage-1 slacks in stage 2, tried in turn: the LP solver's feasibility
#: tolerance (1e-7) can leave stage 2 just infeasible at the LP's slack
SLACK_MARGINS = (1e-7, 1e-5, 1e-3)
#: an eased start takes this fraction of the largest feasible share (strictly feasible, so the
#: QP solver's tolerance cannot turn it infeasible; docs/recursive-feasibility.md)
EASE_BACKOFF = 0.99


def project_start(
    acc: FloatArray, C: FloatArray, b: FloatArray, margin: float
) -> tuple[FloatArray, float]:
    """``acc`` (3,) scaled toward zero onto ``C[:, :3] acc <= b - margin``; and its violation.

    Zero acceleration satisfies every row (``b > margin``), so the ray from it to ``acc``
    crosses the boundary once: the scale is the smallest ``(b_r - margin) / (C_r . acc)``.
    Returns the projected acceleration and ``max(C acc - b, 0)`` before projection [m/s^2].
    """
    a = np.asarray(acc, dtype=float)
    lhs = C[:, 0] * a[0] + C[:, 1] * a[1] + C[:, 2] * a[2]  # in this order, as start_nb
    violation = float(max((lhs - b).max(), 0.0))
    over = lhs > b - margin
    if not np.any(over):
        return a.copy(), violation
    scale = float(np.min((b[over] - margin) / lhs[over]))
    return a * min(max(scale, 0.0), 1.0), violation


def projected(
    sigma0: FloatArray, C: FloatArray, b: FloatArray, margin: float
) -> tuple[FloatArray, float]:
    """The start ``sigma0`` (4, c) with its acceleration projected ``margin`` inside set (20)
    when it lies outside (:func:`project_start`), and how far outside it was [m/s^2].

    On the boundary, a jerk or snap that points outward would leave the set at once: a
    projected start begins at rest in its higher derivatives (x, y, z).
    """
    acc = sigma0[0:3, 2]
    if not np.isfinite(acc).all():
        return sigma0, 0.0
    inside, violation = project_start(acc, C, b, margin)
    if violation > 0.0:
        sigma0 = sigma0.copy()
        sigma0[0:3, 2] = inside
        sigma0[0:3, 3:] = 0.0
    return sigma0, violation


def eased_start(
    sigma0: FloatArray,
    A: FloatArray,
    R_sigma: FloatArray,
    b_rows: FloatArray,
    C: FloatArray,
    b: FloatArray,
    margin: float,
) -> tuple[FloatArray, FloatArray, float]:
    """``sigma0`` (4, c) at rest in its x, y, z jerk and snap, those jerk and snap, and the
    share ``lam`` of them that the eased start ``rest + lam * step`` takes: the largest share
    in [0, 1] with which the plain QP is feasible, times :data:`EASE_BACKOFF`.

    The acceleration is first pulled ``margin`` inside set (20) (:func:`project_start`, which
    leaves a start that deep inside as it is). At ``lam = 0`` the constant-acceleration
    continuation is a point of the QP: every control point of its acceleration spline is the
    start's, so every row holds with ``margin - BOUND_MARGIN`` to spare. The rows are affine in
    ``(v, lam)``, so the feasible shares are an interval ``[0, lam*]``, ``lam*`` a linear
    program, and every share below ``lam*`` is strictly feasible.

    ``A`` (rows, 3 nv): the QP's rows; ``R_sigma`` (all rows, 4 c) on ``sigma0.ravel()`` and
    ``b_rows`` (all rows,): the QP's rows first, then those no free control point reaches.
    """
    base = np.array(sigma0, dtype=float)
    base[0:3, 2] = project_start(base[0:3, 2], C, b, margin)[0]
    step = np.zeros_like(base)
    step[0:3, 3:] = base[0:3, 3:]
    base[0:3, 3:] = 0.0
    rows = b_rows - R_sigma @ base.ravel()  # the rows' slack at lam = 0
    per_share = R_sigma @ step.ravel()
    m, n = A.shape
    A_lp = np.zeros((rows.size, n + 1))
    A_lp[:m, :n] = A
    A_lp[:, n] = per_share
    cost = np.zeros(n + 1)
    cost[n] = -1.0
    bounds = [(None, None)] * n + [(0.0, 1.0)]
    share = 0.0
    if np.isfinite(A_lp).all() and np.isfinite(rows).all():
        from scipy.optimize import linprog  # lazily, as in relaxed_replan: few flights ease

        try:
            lp = linprog(cost, A_ub=A_lp, b_ub=rows, bounds=bounds, method="highs")
        except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - defensive
            lp = None
        if lp is not None and lp.status == 0 and lp.x is not None and np.isfinite(lp.x[n]):
            share = EASE_BACKOFF * float(min(max(lp.x[n], 0.0), 1.0))
    return base, step, share


def plan_violation(plan: Plan, times: FloatArray, C: FloatArray, b: FloatArray) -> float:
    """Largest violation [m/s^2] of set (20) (``C`` (6, 4), ``b`` (6,)) by ``plan``'s
    acceleration at ``times`` [s] (vectorised over the spans, as :meth:`Plan.evaluate`)."""
    t = np.asarray(times, dtype=float)
    k = np.clip(np.searchsorted(plan.breaks, t, side="right") - 1, 0, plan.coeffs.shape[0] - 1)
    tau = np.maximum(t - plan.breaks[k], 0.0)
    j = np.arange(2, plan.coeffs.shape[1])
    weights = j * (j - 1) * tau[:, None] ** (j - 2)  # d^2/dt^2 of tau^j
    acc = np.einsum("kj,kjo->ko", weights, plan.coeffs[k][:, 2:, :3])
    return float(max((acc @ C[:, :3].T - b).max(initial=0.0), 0.0))


def sample_rows(
    basis: BSplineBasis,
    horizon: float,
    E_inv: FloatArray,
    C: FloatArray,
    b: FloatArray,
    times: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Set (20) on the plan's own acceleration at ``times`` [s from the re-plan]: the rows
    ``A v <= b - R sigma0`` on the free control points ``v`` (x, y, z blocks).

    Returns ``A`` (k 6, 3 nv), ``R`` (k 6, 4 c) on ``sigma0.ravel()`` and ``b`` (k 6,).
    """
    c = E_inv.shape[0]
    N = basis.evaluate(np.asarray(times, dtype=float) / horizon, 2) / horizon**2  # (k, n)
    fixed, free = N[:, :c] @ E_inv, N[:, c:]
    k, nv = free.shape
    point = np.repeat(np.arange(k), C.shape[0])
    kind = np.tile(np.arange(C.shape[0]), k)
    A = np.zeros((point.size, 3 * nv))
    for j in range(3):
        A[:, j * nv : (j + 1) * nv] = C[kind, j : j + 1] * free[point]
    R = (C[kind][:, :, None] * fixed[point][:, None, :]).reshape(point.size, 4 * c)
    # rows no free control point reaches (the start itself) are constants: the projected start
    # meets them, and a zero row would break the QP solver's row scaling
    keep = np.linalg.norm(A, axis=1) > FIXED_ROW_TOL
    return A[keep], R[keep], b[kind][keep] - BOUND_MARGIN


class RelaxedSolution(NamedTuple):
    x: FloatArray | None  # the x, y, z free control points, or None when no plan was found
    slack: float  # [m/s^2] relaxation of the rows on the flown interval's grid
    slack_hull: float = 0.0  # [m/s^2] relaxation of the later hull rows on the fixed points
    detail: str = ""


class RelaxedQp:
    """The QP in which the hull rows that touch the initial condition give way to the plan's
    own acceleration on the grid of the flown interval, both softened by a least slack.

    Rows: the hull rows that reach only free control points (hard); the hull rows that touch
    the fixed ones (softened by ``s_hull``); set (20) at the grid ``times`` (softened by
    ``s``). Stage 1 is the linear program ``min W s + s_hull`` (``W`` = :data:`GRID_PRIORITY`);
    stage 2 the MPC's cost under the rows relaxed by those slacks.

    Parameters
    ----------
    A, R_sigma : (rows, 3 nv), (rows, 4 c) — the QP's hull rows and their coefficients on the
        initial condition
    A_grid, R_grid, b_grid : the grid rows (:func:`sample_rows`)
    solver : the QP backend's name (built on the MPC's ``H`` and the stacked rows)
    H : (3 nv, 3 nv) — the QP's Hessian
    """

    def __init__(
        self,
        A: FloatArray,
        R_sigma: FloatArray,
        A_grid: FloatArray,
        R_grid: FloatArray,
        b_grid: FloatArray,
        solver: str,
        H: FloatArray,
    ) -> None:
        self.soft = np.linalg.norm(R_sigma, axis=1) > FIXED_ROW_TOL
        self.R_grid, self.b_grid = R_grid, b_grid
        self.A_all = np.ascontiguousarray(np.vstack([A, A_grid]))
        n, m_hull, m_grid = A.shape[1], A.shape[0], A_grid.shape[0]
        self._n_hull = m_hull
        # stage 1 columns [v, s, s_hull]
        col_s = np.concatenate([np.zeros(m_hull), -np.ones(m_grid)])
        col_h = np.concatenate([-self.soft.astype(float), np.zeros(m_grid)])
        self._A_lp = np.hstack([self.A_all, col_s[:, None], col_h[:, None]])
        self._c_lp = np.zeros(n + 2)
        self._c_lp[n], self._c_lp[n + 1] = GRID_PRIORITY, 1.0
        self._bounds = [(None, None)] * n + [(0.0, None), (0.0, None)]
        self._lower = np.full(self.A_all.shape[0], -INFINITY)
        # stage 2 on unit rows: the grid rows next to the start are tiny (the free control
        # points reach them as tau^3), and DAQP declared such problems infeasible unscaled
        self._scale = 1.0 / np.linalg.norm(self.A_all, axis=1)
        unit = np.ascontiguousarray(self.A_all * self._scale[:, None])
        self.backend = make_backend(solver, H, unit, daqp_interface="python")

    def solve(self, f: FloatArray, upper_hull: FloatArray, sigma0: FloatArray) -> RelaxedSolution:
        """Stage 1 (the least slacks), then stage 2 (the MPC's cost under the relaxed rows)."""
        upper = np.concatenate([upper_hull, self.b_grid - self.R_grid @ sigma0.ravel()])
        if not np.isfinite(upper).all():
            return RelaxedSolution(None, 0.0, 0.0, "non-finite rows")
        # imported here: scipy.optimize costs 0.4 s and 20 MB, and most flights never relax
        from scipy.optimize import linprog

        try:
            lp = linprog(
                self._c_lp, A_ub=self._A_lp, b_ub=np.minimum(upper, INFINITY),
                bounds=self._bounds, method="highs",
            )  # fmt: skip
        except (ValueError, np.linalg.LinAlgError) as exc:  # pragma: no cover - defensive
            return RelaxedSolution(None, 0.0, 0.0, f"relaxation failed: {exc}")
        if lp.status != 0 or lp.x is None or not np.isfinite(lp.x).all():
            return RelaxedSolution(None, 0.0, 0.0, f"no relaxation found: {lp.message}")
        # the slacks the LP's point needs (its solver's tolerance can understate them)
        excess = self.A_all @ lp.x[:-2] - upper
        s = float(max(lp.x[-2], excess[self._n_hull :].max(initial=0.0), 0.0))
        soft_excess = excess[: self._n_hull][self.soft]
        s_hull = float(max(lp.x[-1], soft_excess.max(initial=0.0), 0.0))
        detail = ""
        for margin in SLACK_MARGINS:  # the LP's tolerance can leave stage 2 just infeasible
            relaxed = upper.copy()
            relaxed[self._n_hull :] += s + margin
            relaxed[: self._n_hull] += self.soft * (s_hull + margin)
            sol = self.backend.solve(f, relaxed * self._scale, self._lower)
            if sol.status is QpStatus.OPTIMAL and sol.x is not None:
                return RelaxedSolution(sol.x, s, s_hull)
            detail = sol.detail
        return RelaxedSolution(None, s, s_hull, f"relaxed QP failed: {detail}")
