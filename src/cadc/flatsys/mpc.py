"""The B-spline MPC of section 4 for any :class:`~cadc.flatsys.system.FlatSystem`.

Every flat output is a B-spline over the horizon (the same basis for all); the first
``c = continuity + 1`` control points of each are fixed by the re-plan's initial condition, the
others are the QP's variables. The cost (21)/(33), the initial condition and the hull rows are
cadc's per-output pieces (:mod:`cadc.outer.spline`, which the quadrotor's MPC builds from too);
what is generic here is only their assembly over ``q`` outputs and over the system's
:class:`~cadc.flatsys.system.FlatRow` s, each imposed on the refined control polygon of the
derivative it reads (its own control polygon for a row marked not ``refined``), so that it
holds at every instant of the plan (convex-hull property). The QP is solved by DAQP,
warm-started, through :class:`cadc.outer.qp.DaqpBackend` (or any backend of
:func:`cadc.outer.qp.make_backend`).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from math import factorial

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flat.bspline import BSplineBasis
from cadc.flatsys.system import FlatRow, FlatSystem, check_system
from cadc.outer.qp import INFINITY, QpStatus, make_backend
from cadc.outer.spline import derivative_hull, initial_condition_map, output_cost

#: [row's unit] every row's bound is tightened by this much, so that a solver tolerance never
#: turns into a violation of the plan
ROW_MARGIN = 1e-6

#: the reference: times (k,) [s] -> flat outputs' values (k, q)
Reference = Callable[[FloatArray], FloatArray]


@dataclass(frozen=True)
class FlatMpcSettings:
    """The generic MPC's settings (the quadrotor's :class:`~cadc.settings.MpcSettings` minus
    what is the quadrotor's).

    Attributes
    ----------
    horizon : float — [s] T
    replan_interval : float — [s] delta
    degree : int — B-spline degree p (at least ``flat_order`` so the maps' derivatives exist)
    interior_knots : tuple of float — in (0, 1), increasing
    continuity : int — derivatives matched at a re-plan (c = continuity + 1 fixed points)
    terminal_weight, tracking_weight, acceleration_weight : float — Q, R, S of eq. (21)
    hull_refinement : int — knots inserted per span overlapping the first ``replan_interval``
    hull_refinement_tail : int — knots inserted per later span
    solver : str — QP backend (daqp by default)
    """

    horizon: float = 6.0
    replan_interval: float = 0.5
    degree: int = 7
    interior_knots: tuple[float, ...] = (0.1, 0.2, 0.3, 0.45, 0.6, 0.8)
    continuity: int = 4
    terminal_weight: float = 1.0
    tracking_weight: float = 1.0
    acceleration_weight: float = 1.0
    hull_refinement: int = 4
    hull_refinement_tail: int = 2
    solver: str = "daqp"

    def __post_init__(self) -> None:
        if not 0.0 < self.replan_interval <= self.horizon:
            raise ConfigError(
                f"replan_interval must be in (0, horizon = {self.horizon}], "
                f"got {self.replan_interval}"
            )
        knots = np.asarray(self.interior_knots, dtype=float)
        if knots.size and (np.any(np.diff(knots) <= 0) or knots[0] <= 0 or knots[-1] >= 1):
            raise ConfigError(f"interior_knots must increase inside (0, 1), got {knots}")
        if self.degree + 1 + knots.size <= self.continuity + 1:
            raise ConfigError(
                f"continuity {self.continuity} fixes every control point of a degree "
                f"{self.degree} spline with {knots.size} interior knots: add knots"
            )


class PlanStatus(enum.Enum):
    SOLVED = "solved"
    INFEASIBLE_START = "infeasible_start"  # a row fixed by the initial condition is violated
    QP_FAILED = "qp_failed"  # the previous plan is kept


@dataclass(frozen=True, eq=False)
class FlatPlan:
    """``q`` flat outputs from ``t0``, as per-span Taylor polynomials in seconds.

    Attributes
    ----------
    t0 : float — [s] start
    breaks : (s + 1,) ndarray — [s] span boundaries
    coeffs : (s, p + 1, q) ndarray — ``sigma_j(t) = sum_i coeffs[k, i, j] (t - breaks[k])^i``
    """

    t0: float
    breaks: FloatArray
    coeffs: FloatArray

    @classmethod
    def hold(cls, t0: float, values: FloatArray, horizon: float, degree: int = 7) -> FlatPlan:
        """A plan that holds the outputs at ``values`` (q,)."""
        coeffs = np.zeros((1, degree + 1, len(values)))
        coeffs[0, 0] = values
        return cls(float(t0), np.array([t0, t0 + horizon]), coeffs)

    def evaluate(self, t: float, order: int) -> FloatArray:
        """(q, order + 1) the outputs and their derivatives ``0 .. order``; past the end, the
        final values with zero derivatives.

        Parameters
        ----------
        t : float — [s] time
        order : int — highest derivative
        """
        b, C = self.breaks, self.coeffs
        p = C.shape[1] - 1
        hold = t >= b[-1]
        k = C.shape[0] - 1 if hold else int(np.clip(np.searchsorted(b, t, "right") - 1, 0, None))
        tau = (b[-1] - b[-2]) if hold else max(t - b[k], 0.0)
        out = np.zeros((C.shape[2], order + 1))
        for r in range(min(order, p) + 1):
            i = np.arange(r, p + 1)
            w = np.array([factorial(j) / factorial(j - r) for j in i]) * tau ** (i - r)
            out[:, r] = w @ C[k, r:, :]
        if hold:
            out[:, 1:] = 0.0
        return out

    def evaluate_many(self, times: FloatArray, order: int) -> FloatArray:
        """(q, order + 1, N) :meth:`evaluate` at ``N`` instants at once, the time axis last (the
        layout a :class:`~cadc.flatsys.jet.Jet` with a trailing axis takes).

        Parameters
        ----------
        times : (N,) ndarray — [s]
        order : int — highest derivative
        """
        t = np.asarray(times, dtype=float)
        b, C = self.breaks, self.coeffs
        p = C.shape[1] - 1
        hold = t >= b[-1]
        span = np.clip(np.searchsorted(b, t, "right") - 1, 0, None)
        k = np.where(hold, C.shape[0] - 1, np.minimum(span, C.shape[0] - 1))
        tau = np.where(hold, b[-1] - b[-2], np.maximum(t - b[k], 0.0))
        out = np.zeros((C.shape[2], order + 1, t.size))
        Ck = C[k]  # (N, p + 1, q): each instant's span
        powers = tau[:, None] ** np.arange(p + 1)  # (N, p + 1)
        for r in range(min(order, p) + 1):
            fact = np.array([factorial(j) / factorial(j - r) for j in range(r, p + 1)])
            out[:, r, :] = np.einsum("Ni,Niq->qN", fact * powers[:, : p + 1 - r], Ck[:, r:, :])
        out[:, 1:, hold] = 0.0
        return out


@dataclass(frozen=True)
class PlanResult:
    """One re-plan.

    Attributes
    ----------
    plan : FlatPlan — the plan to fly (the previous one when the QP failed)
    status : PlanStatus
    iterations : int — the QP solver's
    """

    plan: FlatPlan
    status: PlanStatus
    iterations: int = 0


class FlatMpc:
    """The receding-horizon B-spline MPC of a :class:`FlatSystem`; matrices built once.

    Parameters
    ----------
    system : FlatSystem
    settings : FlatMpcSettings, optional
    """

    def __init__(self, system: FlatSystem, settings: FlatMpcSettings | None = None) -> None:
        check_system(system)
        s = settings or FlatMpcSettings()
        if s.degree < system.flat_order:
            raise ConfigError(f"degree {s.degree} < the system's flat order {system.flat_order}")
        self.system, self.settings = system, s
        T = s.horizon
        basis = BSplineBasis.clamped(s.degree, s.interior_knots)
        self.basis, self.q = basis, len(system.output_names)
        n, c = basis.n, s.continuity + 1
        self.c, nv = c, n - c
        fixed, free = slice(0, c), slice(c, n)
        self.E_inv = initial_condition_map(basis, T, c)
        H0, G_ref, self.node_times = output_cost(
            basis, T, s.terminal_weight, s.tracking_weight, s.acceleration_weight
        )
        self.F_sigma = 2.0 * H0[free, fixed] @ self.E_inv  # f_j = F_sigma sigma0_j + F_ref r_j
        self.F_ref = -2.0 * G_ref[free]
        H = np.kron(np.eye(self.q), 2.0 * H0[free, free])
        # Rows: a . (hull point of sigma^(r)) <= b for every refined control point.
        rows: list[FloatArray] = []
        fixed_rows: list[FloatArray] = []
        bounds: list[float] = []
        self.rows: tuple[FlatRow, ...] = system.constraint_rows()
        hulls: dict[tuple[int, bool], FloatArray] = {}
        for row in self.rows:
            key = (row.order, row.refined)
            if key not in hulls:  # a row that is not refined: no knot inserted
                hulls[key] = derivative_hull(
                    basis,
                    T,
                    row.order,
                    s.hull_refinement if row.refined else 0,
                    s.hull_refinement_tail if row.refined else 0,
                    split=s.replan_interval / T,
                )
            M = hulls[key]
            a = np.asarray(row.coeffs, dtype=float)
            rows.append(np.hstack([a[j] * M[:, free] for j in range(self.q)]))
            # the same rows' part fixed by sigma0: (m, q c) acting on sigma0.ravel()
            fixed_rows.append(np.hstack([a[j] * M[:, fixed] @ self.E_inv for j in range(self.q)]))
            bounds += [row.bound - ROW_MARGIN] * M.shape[0]
        A = np.vstack(rows) if rows else np.zeros((0, self.q * nv))
        self.R_sigma = np.vstack(fixed_rows) if rows else np.zeros((0, self.q * c))
        self.b = np.asarray(bounds, dtype=float)
        self.reaches = np.linalg.norm(A, axis=1) > 1e-12
        self.A = np.ascontiguousarray(A[self.reaches])
        self.lower = np.full(self.A.shape[0], -INFINITY)
        self.H = H  # (q nv, q nv) the QP's Hessian, one block per output
        self.backend = make_backend(s.solver, H, self.A)
        taylor = basis.taylor_matrix(T)  # (s, p + 1, n)
        self.T_fixed = taylor[:, :, fixed] @ self.E_inv
        self.T_free = taylor[:, :, free]
        self.span_starts = basis.spans * T
        self.plan: FlatPlan | None = None

    def solve(self, t0: float, sigma0: FloatArray, reference: Reference) -> PlanResult:
        """Plan from ``t0`` with the outputs' first derivatives fixed.

        Returns the new plan, or the previous one (a hold at ``sigma0`` before any) with the
        status saying why.

        Parameters
        ----------
        t0 : float — [s] re-plan time
        sigma0 : (q, >= c) ndarray — derivatives ``0 .. c-1`` of the flat outputs at ``t0``
        reference : callable, times (k,) [s] -> (k, q) — what the plan tracks
        """
        s0 = np.asarray(sigma0, dtype=float)[:, : self.c]
        r = np.asarray(reference(t0 + self.node_times), dtype=float).reshape(-1, self.q)
        f = np.concatenate([self.F_sigma @ s0[j] + self.F_ref @ r[:, j] for j in range(self.q)])
        upper_all = self.b - self.R_sigma @ s0.ravel()
        if np.any(upper_all[~self.reaches] < -1e-9):
            return self._keep(t0, s0, PlanStatus.INFEASIBLE_START)
        sol = self.backend.solve(f, upper_all[self.reaches], self.lower)
        if sol.status is not QpStatus.OPTIMAL or sol.x is None:
            return self._keep(t0, s0, PlanStatus.QP_FAILED, sol.iterations)
        free = sol.x.reshape(self.q, -1)
        coeffs = np.stack(
            [self.T_fixed @ s0[j] + self.T_free @ free[j] for j in range(self.q)], axis=-1
        )
        self.plan = FlatPlan(float(t0), t0 + self.span_starts, coeffs)
        return PlanResult(self.plan, PlanStatus.SOLVED, sol.iterations)

    def _keep(self, t0: float, s0: FloatArray, status: PlanStatus, it: int = 0) -> PlanResult:
        if self.plan is None:
            self.plan = FlatPlan.hold(t0, s0[:, 0], self.settings.horizon, self.basis.degree)
        return PlanResult(self.plan, status, it)

    def row_values(self, sigma: FloatArray) -> FloatArray:
        """(rows,) ``a . sigma^(r) - b`` of every :class:`FlatRow` at one instant (<= 0 holds).

        Parameters
        ----------
        sigma : (q, >= max order + 1) ndarray — flat outputs and derivatives
        """
        return np.array([row.value(sigma) for row in self.rows])
