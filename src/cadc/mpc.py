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
from typing import Protocol

import numpy as np

from cadc._typing import FloatArray
from cadc.bspline import BSplineBasis
from cadc.flatness import measured_flat_state
from cadc.params import QuadrotorParams
from cadc.plan import Plan
from cadc.qp import INFINITY, QpBackend, QpStatus, make_backend
from cadc.settings import MpcSettings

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
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True, slots=True)
class MpcResult:
    """Outcome of one re-plan: the plan to fly now, and what happened."""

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


class FlatnessMPC:
    """The outer loop: re-plans every ``replan_interval`` from the current initial condition.

    Parameters
    ----------
    settings : MpcSettings
    params : QuadrotorParams — the controller's model of the vehicle
    reference : object with ``evaluate_many(ts (k,)) -> (k, 4)`` — the user's y_r(t)
    solver : str, optional — QP backend name, overriding ``settings.solver``
    """

    def __init__(
        self,
        settings: MpcSettings,
        params: QuadrotorParams,
        reference: ReferenceLike,
        solver: str | None = None,
    ) -> None:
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
        self._F_sigma = 2.0 * H0[free, fixed] @ self._E_inv  # (nv, c)
        self._F_ref = -2.0 * G_ref[free]  # (nv, nodes + 1)
        H_free = 2.0 * H0[free, free]
        self._H_free_inv = np.linalg.inv(H_free)  # yaw: unconstrained optimum

        # Constraints on the accelerations: Acc = Ca @ P (eps control points -> m/s^2).
        if settings.constraint_form == "continuous":
            acc_basis = basis.derivative_basis(2)
            refine = acc_basis.insert_knots_matrix(
                acc_basis.refined_knots(settings.hull_refinement)
            )
            Ca: FloatArray = refine @ basis.derivative_matrix(2) / T**2
        else:
            Ca = basis.evaluate(np.linspace(0.0, 1.0, settings.samples), 2) / T**2
        C, b = constraint_rows(settings, params)
        m_pts = Ca.shape[0]
        A_full = np.zeros((m_pts * 6, 3 * nv))
        for j in range(3):
            A_full[:, j * nv : (j + 1) * nv] = np.kron(Ca[:, free], C[:, j : j + 1])
        # rows fixed by sigma0: value = R_sigma @ sigma0.T.ravel() (sigma0 ordered [k, j])
        R_sigma = np.kron(Ca[:, fixed] @ self._E_inv, C)
        b_full = np.tile(b, m_pts)
        # rows that involve free control points go to the QP (first), the others are checked
        order = np.argsort(np.linalg.norm(A_full, axis=1) <= 1e-12, kind="stable")
        self._n_qp_rows = n_qp = int(np.count_nonzero(np.linalg.norm(A_full, axis=1) > 1e-12))
        self._R_sigma = np.ascontiguousarray(R_sigma[order])
        self._b_rows = b_full[order].copy()
        self._b_rows[:n_qp] -= BOUND_MARGIN
        self._lower = np.full(n_qp, -INFINITY)
        self.H = np.kron(np.eye(3), H_free)
        self.A = np.ascontiguousarray(A_full[order][:n_qp])
        self.backend: QpBackend = make_backend(solver or settings.solver, self.H, self.A)
        taylor = basis.taylor_matrix(T).reshape(-1, n)  # (s (p+1), n)
        self._taylor_sigma = taylor[:, fixed] @ self._E_inv
        self._taylor_free = np.ascontiguousarray(taylor[:, free])
        self._coef_shape = (basis.spans.size - 1, p + 1, 4)
        self._span_ends = basis.spans * T
        self._start_violation = 0.0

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
        ref = self.reference.evaluate_many(t + self._node_times)
        if sigma0[3, 0] != ref[0, 3]:  # unwrap the reference yaw next to the current one
            ref = ref.copy()
            ref[:, 3] += 2.0 * math.pi * round((sigma0[3, 0] - ref[0, 3]) / (2.0 * math.pi))
        f_mat = self._F_sigma @ sigma0.T + self._F_ref @ ref  # (nv, 4)
        rows = self._b_rows - self._R_sigma @ sigma0.T.ravel()  # slack of every row
        n_qp = self._n_qp_rows
        self._start_violation = float(max(-rows[n_qp:].min(initial=0.0), 0.0))
        return f_mat[:, :3].T.ravel(), rows[:n_qp], f_mat[:, 3]

    def solve(self, t: float, sigma0: FloatArray) -> MpcResult:
        """Solve the QP for a plan starting at ``t`` with initial condition ``sigma0`` (4, c).

        Never raises for an infeasible or failed solve: the status says what happened and
        ``plan`` is the previous plan (or a hold plan when there is none).
        """
        start = time.perf_counter()
        sigma0 = np.asarray(sigma0, dtype=float)
        f, upper, f_yaw = self.qp_vectors(t, sigma0)
        if self._start_violation > START_TOLERANCE:
            return self._fail(
                t,
                sigma0,
                MpcStatus.INFEASIBLE_START,
                start,
                0,
                f"initial condition violates the constraints by {self._start_violation:.3g} m/s^2",
            )
        sol = self.backend.solve(f, upper, self._lower)
        if sol.status is not QpStatus.OPTIMAL or sol.x is None:
            status = (
                MpcStatus.INFEASIBLE
                if sol.status is QpStatus.INFEASIBLE
                else MpcStatus.SOLVER_ERROR
            )
            return self._fail(t, sigma0, status, start, sol.iterations, sol.detail)
        plan = self._assemble(t, sigma0, sol.x, -self._H_free_inv @ f_yaw)
        elapsed = time.perf_counter() - start
        return MpcResult(plan, MpcStatus.OPTIMAL, False, elapsed, sol.iterations)

    def _assemble(
        self, t: float, sigma0: FloatArray, free_xyz: FloatArray, free_yaw: FloatArray
    ) -> Plan:
        nv = self.n_free
        free = np.empty((nv, 4))
        free[:, :3] = free_xyz.reshape(3, nv).T
        free[:, 3] = free_yaw
        coeffs = self._taylor_sigma @ sigma0.T + self._taylor_free @ free
        return Plan(
            t0=t,
            horizon=self.horizon,
            breaks=t + self._span_ends,
            coeffs=coeffs.reshape(self._coef_shape),
            control_points=np.vstack([self._E_inv @ sigma0.T, free]),
        )

    def _fail(
        self, t: float, sigma0: FloatArray, status: MpcStatus, start: float, iters: int, detail: str
    ) -> MpcResult:
        plan = (
            self.plan
            if self.plan is not None
            else Plan.hold(t, self.horizon, sigma0[0:3, 0], float(sigma0[3, 0]))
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
