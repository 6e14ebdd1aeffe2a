"""The constrained flatness MPC of section 4: B-spline flat outputs, a small QP per re-plan.

Cost (21)/(33): ``Q |z(t+T) - z_r(t+T)|^2 + int (R |z - z_r|^2 + S |z''|^2) dtau`` with scalar
weights times identity. The first ``c = continuity + 1`` control points of every output are
fixed by the initial condition (eq. 34 generalised: the lower-triangular system of the basis
derivatives at eps = 0 is solved, not hard-coded). The constraints (20), generalised to a tilt
bound alpha (``|x''|, |y''| <= tan(alpha) (g - z'')``) plus the thrust floor and ceiling of
docs/guide/paper.md (erratum 4), are imposed either on the control points of the acceleration
spline after knot insertion (``constraint_form = "continuous"``: by the convex-hull property
they then hold at every instant) or at sample points (``"samples"``, the paper's form).

Every matrix is built once in the constructor; a re-plan only forms the vectors that depend on
the initial condition and the reference, and solves. Yaw enters no constraint, so its control
points have a closed-form optimum (a precomputed linear map) and the QP holds x, y, z only.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flat.plan import Plan
from cadc.outer.build import shared_qp
from cadc.outer.qp import DaqpBackend, QpBackend, QpStatus, make_backend
from cadc.outer.recovery import RelaxedQp, eased_start, plan_violation, projected, sample_rows
from cadc.outer.replan import (
    BAD_INPUT,
    BAD_SOLUTION,
    BAD_START,
    BAD_VECTORS,
    BAD_VECTORS_DETAIL,
    NON_FINITE_START,
    SOLVED,
    START_TOLERANCE,
    assemble_coeffs,
    infeasible_start,
    new_replan_data,
    replan_fused,
    replan_vectors,
)
from cadc.outer.rows import ShiftedRows, constraint_rows
from cadc.outer.start import initial_condition, start_nb
from cadc.outer.status import SOLVED_STATUSES as SOLVED_STATUSES
from cadc.outer.status import MpcResult as MpcResult
from cadc.outer.status import MpcStats as MpcStats
from cadc.outer.status import MpcStatus as MpcStatus
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings, hover_feasibility_problem

#: [m/s^2] how far inside every row of set (20) level hover stays when the rows are shifted by
#: a force estimate (:meth:`FlatnessMPC.set_disturbance`)
HOVER_SLACK = 1.0


class ReferenceLike(Protocol):
    def evaluate_many(self, ts: FloatArray) -> FloatArray:
        """(k,) times [s] -> (k, 4) [x, y, z, psi]."""
        ...


#: [m/s^2] a start outside set (20) is projected this far inside it
PROJECTION_MARGIN = 1e-3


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
        grid_dt: float = 1e-3,
    ) -> None:
        problem = hover_feasibility_problem(
            settings, params.mass, params.gravity, params.max_thrust
        )
        if problem is not None:
            raise ConfigError(problem)
        self.compiled = compiled
        self.grid_dt = float(grid_dt) if grid_dt > 0.0 else 1e-3
        self.settings = settings
        self.params = params
        self.reference = reference
        q = shared_qp(settings, params)
        self.horizon = q.horizon
        self.basis = q.basis
        self.n_fixed = q.n_fixed
        self.n_free = q.n_free
        self._E_inv = q.E_inv
        self._node_times = q.node_times
        self._Mf_sigma = q.Mf_sigma
        self._Mf_ref = q.Mf_ref
        self._F_sigma = q.F_sigma
        self._F_ref = q.F_ref
        self._H_free_inv = q.H_free_inv
        self._n_qp_rows = q.n_qp_rows
        self._R_sigma = q.R_sigma
        self._Ca_fixed = q.Ca_fixed
        self._C_rows = q.C_rows
        self._row_point = q.row_point
        self._row_type = q.row_type
        self._acc = q.acc
        self._b_rows = q.b_rows
        self._lower = q.lower
        self.H = q.H
        self.A = q.A
        self._C_sigma = q.C_sigma
        self._C_free = q.C_free
        self._coef_shape = q.coef_shape
        self._T_sigma = q.T_sigma
        self._T_free = q.T_free
        T, nv, c, n_qp, basis = q.horizon, q.n_free, q.n_fixed, q.n_qp_rows, q.basis
        self.backend: QpBackend = make_backend(
            solver or settings.solver, self.H, self.A, daqp_interface=daqp_interface
        )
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
        self._vector_base = self._vector_args
        self._ref_buffer: FloatArray = np.empty((self._node_times.size, 4))
        self._bind_reference(reference)
        self._free = np.empty(4 * nv)
        self._start_violation = 0.0

        # DAQP through its C library: the whole re-plan is one compiled call
        self._workspace: Any = None  # cadc.outer.daqp_c.DaqpWorkspace on that path
        self._fused_data: Any = None
        if compiled and isinstance(self.backend, DaqpBackend) and self.backend.interface == "c":
            ws = self.backend.prepare(self._lower, self._f_xyz, self._upper)
            if ws is not None:
                self._workspace = ws
                daqp_args = self.backend.compiled_handle()
                self._daqp_args = daqp_args
                self._fused_data = new_replan_data(
                    self._vector_args, daqp_args, self._assemble_args
                )
                # load the compiled kernel now (a NaN input returns at once, touching nothing),
                # so that the first re-plan's time is that of a re-plan
                replan_fused(
                    np.full((4, c), np.nan), self._ref_buffer, 0.0, self._fused_data,
                    np.empty((self._T_sigma.shape[0], 4)), np.empty(self._span_ends.size),
                )  # fmt: skip

        self.plan: Plan | None = None
        self._no_plan = (np.zeros(2), np.zeros((1, q.coef_shape[1], 4)))  # start_nb's "none"
        self._sig = np.empty((4, 5))
        #: the start of each re-plan in one compiled call (:func:`cadc.outer.start.start_nb`)
        self.compiled_start = compiled
        self.stats = MpcStats()
        self._C6, self._b6 = constraint_rows(settings, params)
        # the disturbance-aware rows move these bounds in place (the compiled re-plan holds them)
        self._shifted = ShiftedRows(self._C6, self._b6, self._C_rows[self._row_type], self._b_rows)
        self._solver_name = solver or settings.solver
        self._relaxer: RelaxedQp | None = None  # built on first need
        self._position: FloatArray | None = None  # measured position of the current step
        self._holding = False  # the current plan is a hover-and-hold plan
        #: per re-plan (in order): True makes that re-plan fail (``[faults]``)
        self.forced_failures: Any = None

    def _bind_reference(self, reference: ReferenceLike) -> None:
        """Fly ``reference`` from the next re-plan on; a piecewise-linear one (step,
        waypoints) is sampled inside the compiled kernel from its table."""
        self.reference = reference
        table = getattr(reference, "table", None)
        tab = table() if callable(table) else None
        empty = (np.zeros(0), np.zeros((0, 4)))
        self._table = (np.ascontiguousarray(tab[0]), np.ascontiguousarray(tab[1])) if tab else empty
        self._vector_args = (*self._vector_base, *self._table, self._node_times)
        if getattr(self, "_fused_data", None) is not None:
            self._fused_data = new_replan_data(
                self._vector_args, self._daqp_args, self._assemble_args
            )

    def set_reference(self, reference: ReferenceLike) -> None:
        """Change the user's y_r(t): the next re-plan (:meth:`step`, :meth:`solve`) tracks it."""
        self._bind_reference(reference)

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
            self._start_violation = replan_vectors(sigma0, ref, t, *args)
            return self._f[:nv3].copy(), self._upper.copy(), self._f[nv3:].copy()
        f, rows = self._vectors_numpy(sigma0, ref)
        self._start_violation = float(max(-rows[n_qp:].min(initial=0.0), 0.0))
        if not (np.isfinite(f).all() and np.isfinite(rows).all()):  # as the compiled kernel
            self._start_violation = math.nan
        return f[:nv3], rows[:n_qp], f[nv3:]

    def _vectors_numpy(self, sigma0: FloatArray, ref: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The whole cost vector (4 nv,) and the slack of every row, in numpy."""
        gap = (sigma0[3, 0] - ref[0, 3]) / (2.0 * math.pi)
        turns = round(gap) if math.isfinite(gap) else 0
        if turns:  # unwrap the reference yaw next to the current one
            ref = ref.copy()
            ref[:, 3] += 2.0 * math.pi * turns
        s0 = sigma0.ravel()
        with np.errstate(over="ignore", invalid="ignore"):  # reported by the caller, as NaN
            f = self._Mf_sigma @ s0 + self._Mf_ref @ ref.ravel()
            rows = self._b_rows - self._R_sigma @ s0  # slack of every row
        return f, rows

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
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, NON_FINITE_START)
        if self.compiled:  # the lean path: vectors straight into preallocated buffers
            self._start_violation = replan_vectors(sigma0, ref, t, *self._vector_args)
            f: FloatArray = self._f_xyz
            upper: FloatArray = self._upper
            f_yaw: FloatArray = self._f_yaw
        else:
            f, upper, f_yaw = self._vectors(t, sigma0, ref)
        if math.isnan(self._start_violation):
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, BAD_VECTORS_DETAIL)
        if self._start_violation > START_TOLERANCE:
            detail = infeasible_start(self._start_violation)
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
        outcome, flag, iterations, violation = replan_fused(
            sigma0, ref, t, self._fused_data, coeffs, breaks
        )
        self._start_violation = violation
        if outcome == SOLVED and DaqpBackend.accepts(flag):
            plan = Plan(t, self.horizon, breaks, coeffs.reshape(self._coef_shape))
            elapsed = time.perf_counter() - start
            return MpcResult(plan, MpcStatus.OPTIMAL, False, elapsed, iterations)
        if outcome == BAD_INPUT:
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, NON_FINITE_START)
        if outcome == BAD_VECTORS:
            return self._fail(t, sigma0, MpcStatus.INVALID_INPUT, start, 0, BAD_VECTORS_DETAIL)
        if outcome == BAD_START:
            detail = infeasible_start(violation)
            return self._fail(t, sigma0, MpcStatus.INFEASIBLE_START, start, 0, detail)
        # DAQP failed, or gave a non-finite solution: its active set is stale, start afresh
        self._workspace.reset()
        if outcome == BAD_SOLUTION and DaqpBackend.accepts(flag):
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
            assemble_coeffs(sigma0, free_xyz, f_yaw, *self._assemble_args, t, coeffs, breaks)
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
        # the fallback chain: the previous plan while it covers the interval to the next
        # re-plan (its remaining horizon); then (or before the first plan) a hover-and-hold
        # plan at the measured position (the finite part of sigma0 where none is known)
        prev = self.plan
        if prev is not None and prev.t_end >= t + self.settings.replan_interval - 1e-9:
            elapsed = time.perf_counter() - start
            return MpcResult(prev, status, True, elapsed, iters, detail, hold=self._holding)
        # where a value is not finite (a bad measurement): the previous plan's, else zero
        # (never nan_to_num: an inf would become a finite 1.8e308 and poison every re-plan)
        last = prev.evaluate(t)[:, 0] if prev is not None else np.zeros(4)
        last = np.where(np.isfinite(last), last, 0.0)
        here = np.where(np.isfinite(sigma0[:, 0]), sigma0[:, 0], last)
        pos = self._position
        if pos is None or not np.isfinite(pos).all():
            pos = here[0:3]
        plan = Plan.hold(t, self.horizon, np.array(pos, dtype=float), float(here[3]))
        elapsed = time.perf_counter() - start
        return MpcResult(plan, status, True, elapsed, iters, detail, hold=True)

    def _relaxed(self, t: float, sigma0: FloatArray, failed: MpcResult) -> MpcResult:
        """The re-plan with the rows on the fixed control points relaxed by the least slack
        (:class:`cadc.outer.recovery.RelaxedQp`), or ``failed`` when even that finds none."""
        start = time.perf_counter()
        ref = self._evaluate_reference(t)
        if isinstance(ref, str):
            return failed
        f, rows = self._vectors_numpy(np.ascontiguousarray(sigma0, dtype=float), ref)
        if not (np.isfinite(f).all() and np.isfinite(rows).all()):
            return failed
        nv3, n_qp = 3 * self.n_free, self._n_qp_rows
        if self._relaxer is None:
            steps = max(round(self.settings.replan_interval / self.grid_dt), 1)
            times = np.linspace(0.0, self.settings.replan_interval, steps + 1)
            grid = sample_rows(self.basis, self.horizon, self._E_inv, self._C6, self._b6, times)
            hull_sigma = self._R_sigma[:n_qp]
            self._relaxer = RelaxedQp(self.A, hull_sigma, *grid, self._solver_name, self.H)
        sol = self._relaxer.solve(f[:nv3], rows[:n_qp], sigma0)
        if sol.x is None:
            failed = failed._replace(detail=f"{failed.detail}; {sol.detail}")
            return self._eased(t, sigma0, failed, math.inf)
        plan = self._assemble(t, np.ascontiguousarray(sigma0), sol.x, f[nv3:])
        elapsed = failed.solve_time_s + time.perf_counter() - start
        detail = (
            f"{failed.detail}; re-solved on the flown grid (slack {sol.slack:.3g} m/s^2, "
            f"later hull rows {sol.slack_hull:.3g} m/s^2)"
        )
        relaxed = MpcResult(plan, MpcStatus.RELAXED, False, elapsed, 0, detail, slack=sol.slack)
        # the whole horizon on the dt grid: its flown interval, and the rest that a fallback flies
        dt_grid = t + np.arange(0.0, self.horizon, self.grid_dt)
        leaves = plan_violation(plan, dt_grid, self._C6, self._b6)
        return relaxed if leaves == 0.0 else self._eased(t, sigma0, relaxed, leaves)

    def _eased(self, t: float, sigma0: FloatArray, relaxed: MpcResult, leaves: float) -> MpcResult:
        """The plain QP from the start with its jerk and snap eased (the largest share of them
        it honours, :func:`cadc.outer.recovery.eased_start`), when the relaxed re-plan found no
        plan or one that leaves set (20) by ``leaves`` on the dt grid; else ``relaxed``."""
        start = time.perf_counter()
        rows = (self.A, self._R_sigma, self._b_rows, self._C6, self._b6, PROJECTION_MARGIN)
        rest, step, share = eased_start(sigma0, *rows)
        res = self.solve(t, rest + share * step)
        if res.status is not MpcStatus.OPTIMAL and share > 0.0:  # at rest the QP is feasible
            share, res = 0.0, self.solve(t, rest)
        if res.status is not MpcStatus.OPTIMAL:
            # no plan known to keep the bounds: a failure, and the fallback chain goes on (the
            # previous plan, then a hold plan), never the relaxed plan that leaves the set
            why = (
                f"that plan leaves the bounds by {leaves:.3g} m/s^2 on the dt grid"
                if math.isfinite(leaves)
                else "no relaxed plan"
            )
            detail = (
                f"{relaxed.detail}; {why}, and the eased re-solve failed too "
                f"({res.status.value}: {res.detail or 'no detail'})"
            )
            fell = self._fail(t, sigma0, MpcStatus.EASE_FAILED, start, 0, detail)
            return fell._replace(solve_time_s=relaxed.solve_time_s + fell.solve_time_s)
        detail = (
            f"{relaxed.detail}; that plan leaves the bounds by {leaves:.3g} m/s^2 on the dt grid:"
            f" the start's jerk and snap eased to {share:.3g} of theirs (the plain QP)"
        )
        el = relaxed.solve_time_s + time.perf_counter() - start
        return res._replace(status=MpcStatus.RELAXED, solve_time_s=el, detail=detail, eased=True)

    def initial_condition(self, t: float, x: FloatArray, thrust: float) -> FloatArray:
        """The initial condition (4, c) of the plan starting at ``t``
        (:func:`cadc.outer.start.initial_condition` after the current plan)."""
        from_plan = self.settings.initial_condition == "plan"
        return initial_condition(self.plan, from_plan, t, x, thrust, self.params, self.n_fixed)

    def _compiled_start(self, t: float, x: FloatArray, thrust: float) -> tuple[FloatArray, float]:
        """:meth:`initial_condition` then :meth:`projected_start` in one compiled call."""
        sigma0, p = np.empty((4, self.n_fixed)), self.plan
        breaks, coeffs = (p.breaks, p.coeffs) if p is not None else self._no_plan
        from_plan = self.settings.initial_condition == "plan"
        m, g = self.params.mass, self.params.gravity
        excess = start_nb(
            breaks, coeffs, p is not None, from_plan, t, x, thrust, m, g, self._C6, self._b6,
            PROJECTION_MARGIN, sigma0, self._sig,
        )  # fmt: skip
        return sigma0, excess

    def projected_start(self, sigma0: FloatArray) -> tuple[FloatArray, float]:
        """``sigma0`` with its acceleration projected onto set (20) when it lies outside, and
        how far outside it was [m/s^2] (:func:`cadc.outer.recovery.projected`)."""
        return projected(sigma0, self._C6, self._b6, PROJECTION_MARGIN)

    @property
    def daqp_solve_time(self) -> float | None:
        """[s] DAQP's own clock of the last fused re-plan's solve (None off that path)."""
        return None if self._workspace is None else self._workspace.solve_time

    @property
    def shift(self) -> FloatArray:
        """[m/s^2] (3,) the force estimate the rows are shifted by now."""
        return self._shifted.shift

    def set_disturbance(self, d_hat: FloatArray | None) -> None:
        """Shift the rows by the force estimate ``d_hat`` (6,) [m/s^2, rad/s^2] for the next
        re-plans (:class:`cadc.outer.rows.ShiftedRows`; ``disturbance_step``,
        :data:`HOVER_SLACK`); nothing unless ``disturbance_rows``."""
        if not self.settings.disturbance_rows:
            return
        if self._shifted.update(d_hat, self.settings.disturbance_step, HOVER_SLACK):
            self._relaxer = None  # its grid rows hold the old bounds

    def reset_disturbance(self) -> None:
        """The rows of set (20) unshifted, as a new MPC's (a new flight's start)."""
        self._relaxer = None if self._shifted.reset() else self._relaxer  # (held the shift)

    def step(self, t: float, x: FloatArray, thrust: float) -> MpcResult:
        """Re-plan at ``t`` from the measured state ``x`` (12,) and the applied thrust [N] (on
        the rows :meth:`set_disturbance` shifted last).

        Never loses the plan: a start outside set (20) is projected onto it; an infeasible QP
        is re-solved with the rows on the fixed control points relaxed (from an eased start if
        that plan leaves the set); a failed re-plan flies the previous plan while it covers the
        next interval, then a hover-and-hold plan at the measured position. Counts all that.
        """
        x = np.asarray(x, dtype=float)
        self._position = x[0:3].copy() if x.shape == (12,) else None
        fast = self.compiled_start and x.shape == (12,) and isinstance(t, float | int)
        if fast and math.isfinite(t):
            x = np.ascontiguousarray(x)
            sigma0, excess = self._compiled_start(float(t), x, float(thrust))
        else:
            sigma0, excess = self.projected_start(self.initial_condition(t, x, thrust))
        index = self.stats.solves
        forced = self.forced_failures
        if forced is not None and index < len(forced) and bool(forced[index]):
            detail = "injected QP failure ([faults] qp_failure_probability)"
            result = self._fail(t, sigma0, MpcStatus.FORCED_FAILURE, time.perf_counter(), 0, detail)
        else:
            result = self.solve(t, sigma0)
            if result.status in (MpcStatus.INFEASIBLE_START, MpcStatus.INFEASIBLE):
                result = self._relaxed(t, sigma0, result)
        result = result._replace(start_violation=excess)
        st = self.stats
        st.solves += 1
        st.solve_times_s.append(result.solve_time_s)
        st.start_violation_max = max(st.start_violation_max, excess)
        if result.status is MpcStatus.RELAXED:
            st.relaxed += 1
            st.slack_max = max(st.slack_max, result.slack)
            st.eased += result.eased
            st.relaxations.append((t, result.detail))
        elif result.status is not MpcStatus.OPTIMAL:
            st.failures += 1
            st.ease_failed += result.status is MpcStatus.EASE_FAILED
            st.events.append((t, result.status.value, result.detail))
        if result.fallback:
            if result.hold:
                st.fallbacks_hold += 1
            else:
                st.fallbacks_previous += 1
        self.plan = result.plan
        self._holding = result.hold
        return result
