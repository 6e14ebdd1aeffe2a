"""The peer: a nonlinear MPC of eq. (6), written the way a CasADi / do-mpc user would write it.

This is the controller a control engineer would write instead of cadc's flatness MPC, for the
benchmark of the same manoeuvre: direct multiple shooting on the nominal model eq. (6), one
(or a few) RK4 steps per shooting interval, IPOPT through :class:`casadi.Opti`, the problem
built once with the initial state and the reference samples as Opti parameters.

Cost, cadc's cost (21) with scalar weights times identity (``h = horizon / intervals``,
``p = [x, y, z, psi]``, ``a = [x'', y'', z'', psi'']``)::

    J = Q |p(t + T) - r(t + T)|^2 + int_t^{t+T} (R |p - r|^2 + S |a|^2) dtau

The accelerations are those of eq. (6), ``x'' = -(u/m) cos(phi) sin(theta)``,
``y'' = (u/m) sin(phi)``, ``z'' = -(u/m) cos(phi) cos(theta) + g`` and ``psi'' = u_psi``:
cadc's S term acts on the second derivative of all four flat outputs, so the yaw acceleration is
included too (it is zero on a manoeuvre without a yaw change). The integral is taken with the
step of the shooting intervals, in one of two ways (``stage_cost``):

- ``"rk4"`` (default): as a quadrature state of the same RK4 steps that integrate the state, the
  reference linear between two nodes -- the form of CasADi's own multiple-shooting example;
- ``"rectangle"``: ``sum_k h l(x_k, u_k)`` at the left node of each interval, the
  ``lterm(x_k, u_k)`` a do-mpc user writes (the ``k = 0`` tracking term is a constant).

Constraints: the initial state as an equality, ``|phi|, |theta| <= max_tilt`` at the nodes
``1..N`` (node 0 is the measured state: constraining it would make a slightly tilted
measurement infeasible), ``m eps <= u <= u_max`` on every interval, with
``eps = vertical_accel_margin`` (0.5 m/s^2, the thrust floor of cadc's ``z'' <= g - eps``) and
``u_max = params.max_thrust``. The pseudo-controls are unbounded, as in cadc. Between nodes the
tilt is not constrained, and the optimum uses that: with N = 30 (h = 0.2 s) the pitch swings
past the bound between the nodes (to about 55-65 deg on the 20 m step). ``tilt_at_substeps``
with ``rk4_steps > 1`` also bounds the tilt after every RK4 substep.

Warm start: each re-plan starts IPOPT from the previous solution shifted by the elapsed time
(rounded to whole intervals) and padded with its last node / input; the first solve starts from
hover at the initial state. Only the primal variables are warm-started (``opti.set_initial``),
which is what a user of Opti does; IPOPT's default (cold) barrier start is kept.

Timing: ``solve_time_s`` is the wall time of ``opti.solve()``, Opti's Python overhead included.
Opti builds the IPOPT instance lazily, so the first solve of a controller also pays for that
(about 0.1 s against about 7 ms for a warm re-plan with N = 30): report the median.

``casadi`` is an optional dependency (``pip install 'cadc[bench]'``); it is imported when a
controller is built, so importing this module without it does not fail.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError, ShapeError, SolverUnavailableError
from cadc.models.integrate import rk4_step
from cadc.models.nominal import nominal_dynamics
from cadc.params import QuadrotorParams

__all__ = ["CasadiNmpc", "NmpcRun", "NmpcSolution", "run_receding_horizon"]

#: IPOPT return statuses counted as a successful solve.
SUCCESS_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})


class _HasEvaluateMany(Protocol):
    def evaluate_many(self, ts: FloatArray) -> FloatArray:
        """(n,) times [s] -> (n, 4) ``[x, y, z, psi]``."""
        ...


ReferenceInput = _HasEvaluateMany | Callable[[FloatArray], FloatArray]


def _import_casadi() -> Any:
    try:
        import casadi
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise SolverUnavailableError(
            "the NMPC peer needs casadi (with IPOPT): pip install 'cadc[bench]'"
        ) from exc
    return casadi


def _reference_fn(reference: ReferenceInput) -> Callable[[FloatArray], FloatArray]:
    """``ts (n,) -> (n, 4)`` from an object with ``evaluate_many`` or such a callable."""
    evaluate = getattr(reference, "evaluate_many", None)
    if evaluate is None:
        if not callable(reference):
            raise ConfigError(
                "reference: expected an object with evaluate_many(ts) -> (n, 4) or a callable "
                f"ts (n,) -> (n, 4), got {type(reference).__name__}"
            )
        evaluate = reference

    def fn(ts: FloatArray) -> FloatArray:
        r = np.asarray(evaluate(np.asarray(ts, dtype=float)), dtype=float)
        if r.shape != (len(ts), 4):
            raise ShapeError(
                f"reference: expected ({len(ts)}, 4) [x, y, z, psi] samples, got {r.shape}"
            )
        return r

    return fn


@dataclass(frozen=True, slots=True)
class NmpcSolution:
    """Outcome of one NMPC solve.

    Attributes
    ----------
    t : float — re-plan instant [s]; node ``k`` is at ``t + k h``
    X : (12, N + 1) ndarray — predicted states at the nodes [m, m/s, rad, rad/s]
    U : (4, N) ndarray — inputs held over each interval [N, rad/s^2]
    status : str — IPOPT's return status (e.g. ``"Solve_Succeeded"``)
    success : bool — ``status`` is a success (or acceptable) status
    solve_time_s : float — wall time of ``opti.solve()`` [s] (``time.perf_counter``; the first
        solve of a controller includes Opti's lazy construction of the solver)
    iterations : int — IPOPT iterations (-1 when unknown)
    cost : float — objective value at the returned point
    """

    t: float
    X: FloatArray
    U: FloatArray
    status: str
    success: bool
    solve_time_s: float
    iterations: int = -1
    cost: float = math.nan


class CasadiNmpc:
    """Multiple-shooting NMPC of eq. (6) with IPOPT, built once, solved every re-plan.

    Parameters
    ----------
    params : QuadrotorParams — the controller's model of the vehicle
    horizon : float — prediction horizon T [s]
    intervals : int — shooting intervals N (step ``h = T / N``)
    max_tilt_deg : float — bound on ``|phi|`` and ``|theta|`` at the nodes [deg]
    terminal_weight, tracking_weight, acceleration_weight : float — Q, R, S of cost (21)
    vertical_accel_margin : float — thrust floor ``m * margin`` [m/s^2] (cadc's ``eps``)
    rk4_steps : int — RK4 steps per shooting interval
    stage_cost : {"rk4", "rectangle"} — how the running cost is integrated (module docstring)
    tilt_at_substeps : bool — also bound the tilt after each RK4 substep (``rk4_steps > 1``)
    tol : float or None — IPOPT ``tol``; None keeps IPOPT's default (1e-8)
    expand : bool — expand the MX graph to SX before solving (faster; a common Opti idiom)
    """

    def __init__(
        self,
        params: QuadrotorParams,
        horizon: float = 6.0,
        intervals: int = 30,
        max_tilt_deg: float = 45.0,
        terminal_weight: float = 1.0,
        tracking_weight: float = 1.0,
        acceleration_weight: float = 1.0,
        vertical_accel_margin: float = 0.5,
        rk4_steps: int = 1,
        stage_cost: str = "rk4",
        tilt_at_substeps: bool = False,
        tol: float | None = None,
        expand: bool = True,
    ) -> None:
        if not horizon > 0.0:
            raise ConfigError(f"horizon: expected > 0 s, got {horizon!r}")
        if intervals < 1 or rk4_steps < 1:
            raise ConfigError(
                f"intervals, rk4_steps: expected >= 1, got {intervals!r}, {rk4_steps!r}"
            )
        if not 0.0 < max_tilt_deg < 90.0:
            raise ConfigError(f"max_tilt_deg: expected in (0, 90), got {max_tilt_deg!r}")
        if stage_cost not in ("rk4", "rectangle"):
            raise ConfigError(f"stage_cost: expected 'rk4' or 'rectangle', got {stage_cost!r}")
        ca = _import_casadi()
        self.stage_cost = stage_cost
        self.params = params
        self.horizon = float(horizon)
        self.intervals = N = int(intervals)
        self.h = h = self.horizon / N
        self.max_tilt = math.radians(max_tilt_deg)
        self.min_thrust = params.mass * vertical_accel_margin
        self.max_thrust = params.max_thrust
        m, g = params.mass, params.gravity

        # Eq. (6) and the accelerations of the flat outputs, as SX functions.
        xs = ca.SX.sym("x", 12)
        us = ca.SX.sym("u", 4)
        phi, theta = xs[6], xs[7]
        a = us[0] / m
        acc = ca.vertcat(
            -a * ca.cos(phi) * ca.sin(theta),
            a * ca.sin(phi),
            -a * ca.cos(phi) * ca.cos(theta) + g,
        )
        xdot = ca.vertcat(xs[3:6], acc, xs[9:12], us[1:4])
        # One shooting interval: RK4 on the state and, for stage_cost="rk4", on the running
        # cost as a quadrature state, with the reference linear between the two nodes.
        r0 = ca.SX.sym("r0", 4)
        r1 = ca.SX.sym("r1", 4)
        tau = ca.SX.sym("tau")
        pos = [0, 1, 2, 8]
        e = xs[pos] - (r0 + (tau / h) * (r1 - r0))
        running = tracking_weight * ca.sumsqr(e) + acceleration_weight * ca.sumsqr(
            ca.vertcat(acc, us[3])
        )
        fq = ca.Function("fq", [xs, us, tau, r0, r1], [xdot, running])
        hs = h / rk4_steps
        xk, qk = xs, 0
        inner = []  # (phi, theta) after each substep but the last (the next node)
        for j in range(rk4_steps):
            tj = j * hs
            k1, q1 = fq(xk, us, tj, r0, r1)
            k2, q2 = fq(xk + 0.5 * hs * k1, us, tj + 0.5 * hs, r0, r1)
            k3, q3 = fq(xk + 0.5 * hs * k2, us, tj + 0.5 * hs, r0, r1)
            k4, q4 = fq(xk + hs * k3, us, tj + hs, r0, r1)
            xk = xk + (hs / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            qk = qk + (hs / 6.0) * (q1 + 2 * q2 + 2 * q3 + q4)
            if j < rk4_steps - 1:
                inner.append(xk[6:8])
        step = ca.Function("F", [xs, us, r0, r1], [xk, qk])
        tilt_inner = ca.Function("tilt_inner", [xs, us], [ca.vertcat(*inner)]) if inner else None
        rect = ca.Function(
            "L", [xs, us, r0], [h * ca.substitute(running, ca.vertcat(tau, r1), ca.vertcat(0, r0))]
        )

        opti = ca.Opti()
        X = opti.variable(12, N + 1)
        U = opti.variable(4, N)
        x0 = opti.parameter(12)
        ref = opti.parameter(4, N + 1)  # [x, y, z, psi] at t + k h, k = 0..N

        cost = 0
        for k in range(N):
            x_next, q = step(X[:, k], U[:, k], ref[:, k], ref[:, k + 1])
            opti.subject_to(X[:, k + 1] == x_next)
            cost += q if stage_cost == "rk4" else rect(X[:, k], U[:, k], ref[:, k])
        cost += terminal_weight * ca.sumsqr(X[pos, N] - ref[:, N])
        opti.minimize(cost)

        opti.subject_to(X[:, 0] == x0)
        opti.subject_to(opti.bounded(-self.max_tilt, X[6:8, 1:], self.max_tilt))
        if tilt_at_substeps and tilt_inner is not None:
            for k in range(N):
                opti.subject_to(
                    opti.bounded(-self.max_tilt, tilt_inner(X[:, k], U[:, k]), self.max_tilt)
                )
        opti.subject_to(opti.bounded(self.min_thrust, U[0, :], self.max_thrust))

        options: dict[str, Any] = {
            "print_time": False,
            "expand": expand,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
        }
        if tol is not None:
            options["ipopt.tol"] = float(tol)
        opti.solver("ipopt", options)

        self._ca = ca
        self._opti, self._X, self._U, self._x0, self._ref = opti, X, U, x0, ref
        self._node_offsets = h * np.arange(N + 1)
        self._previous: NmpcSolution | None = None

    # ------------------------------------------------------------------ warm start
    def _initial_guess(self, t: float, x0: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Previous solution shifted to ``t`` (whole intervals), or hover at ``x0``."""
        N = self.intervals
        prev = self._previous
        if prev is None:
            Xg = np.tile(x0[:, None], (1, N + 1))
            Ug = np.zeros((4, N))
            Ug[0] = self.params.hover_thrust
            return Xg, Ug
        s = max(round((t - prev.t) / self.h), 0)
        idx_x = np.minimum(np.arange(N + 1) + s, N)
        idx_u = np.minimum(np.arange(N) + s, N - 1)
        Xg = prev.X[:, idx_x].copy()
        Xg[:, 0] = x0
        return Xg, prev.U[:, idx_u].copy()

    def reset(self) -> None:
        """Forget the previous solution: the next solve starts from hover at its ``x0``."""
        self._previous = None

    # ------------------------------------------------------------------ per re-plan
    def solve(self, t: float, x0: FloatArray, reference: ReferenceInput) -> NmpcSolution:
        """Solve the NMPC from state ``x0`` at time ``t``.

        Never raises for a failed solve: ``success`` is False and ``X``, ``U`` are IPOPT's
        last iterate. Only a successful solution is kept for the next warm start.

        Parameters
        ----------
        t : float — re-plan instant [s]
        x0 : (12,) ndarray — current state [m, m/s, rad, rad/s]
        reference : object with ``evaluate_many(ts (n,)) -> (n, 4)``, or such a callable —
            the user's reference ``[x, y, z, psi]`` [m, m, m, rad]

        Returns
        -------
        NmpcSolution
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (12,):
            raise ShapeError(f"x0: expected (12,) state, got {x0.shape}")
        r = _reference_fn(reference)(t + self._node_offsets)  # (N + 1, 4)
        opti = self._opti
        opti.set_value(self._x0, x0)
        opti.set_value(self._ref, r.T)
        Xg, Ug = self._initial_guess(t, x0)
        opti.set_initial(self._X, Xg)
        opti.set_initial(self._U, Ug)

        start = time.perf_counter()
        try:
            sol: Any = opti.solve()
            failed = False
        except RuntimeError:
            sol = opti.debug
            failed = True
        elapsed = time.perf_counter() - start

        stats = opti.stats()
        status = str(stats.get("return_status", "unknown"))
        success = (not failed) and status in SUCCESS_STATUSES
        X = np.asarray(sol.value(self._X), dtype=float).reshape(12, self.intervals + 1)
        U = np.asarray(sol.value(self._U), dtype=float).reshape(4, self.intervals)
        try:
            cost = float(sol.value(opti.f))
        except RuntimeError:  # pragma: no cover - defensive
            cost = math.nan
        result = NmpcSolution(
            t=float(t),
            X=X,
            U=U,
            status=status,
            success=success,
            solve_time_s=elapsed,
            iterations=int(stats.get("iter_count", -1)),
            cost=cost,
        )
        if success:
            self._previous = result
        return result


@dataclass(frozen=True, slots=True)
class NmpcRun:
    """A closed-loop run of the NMPC on the nominal plant eq. (6).

    Attributes
    ----------
    t : (k,) ndarray — time grid [s] (step ``dt``, from 0 to ``duration``)
    x : (k, 12) ndarray — plant state [m, m/s, rad, rad/s]
    u : (k - 1, 4) ndarray — input applied over each step [N, rad/s^2]
    solve_times_s : list of float — wall time of each re-plan's solve [s]
    statuses : list of str — IPOPT status of each re-plan
    failures : int — re-plans whose solve did not succeed
    position_rmse_m : float — RMS of ``|p - p_r|`` against the user reference on the grid
    final_position_error_m : float — ``|p - p_r|`` at the last instant
    max_pitch_deg, max_roll_deg : float — largest ``|theta|``, ``|phi|`` on the grid [deg]
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    solve_times_s: list[float]
    statuses: list[str]
    failures: int
    position_rmse_m: float
    final_position_error_m: float
    max_pitch_deg: float
    max_roll_deg: float
    solutions: list[NmpcSolution] = field(default_factory=list, repr=False)

    @property
    def median_solve_time_s(self) -> float:
        """Median wall time of a re-plan [s]."""
        return float(np.median(self.solve_times_s)) if self.solve_times_s else math.nan


def _plant(
    u: FloatArray, d: FloatArray, params: QuadrotorParams
) -> Callable[[FloatArray], FloatArray]:
    """Eq. (6) with the input ``u`` (4,) and disturbance ``d`` (6,) held: ``x (12,) -> x_dot``."""

    def f(x: FloatArray) -> FloatArray:
        return nominal_dynamics(x, u, d, params)

    return f


def run_receding_horizon(
    params: QuadrotorParams,
    reference: ReferenceInput,
    duration: float = 15.0,
    replan_interval: float = 1.0,
    horizon: float = 6.0,
    intervals: int = 30,
    dt: float = 0.001,
    x0: FloatArray | None = None,
    **nmpc_options: Any,
) -> NmpcRun:
    """Closed loop of :class:`CasadiNmpc` on the nominal plant eq. (6), no disturbance.

    Every ``replan_interval`` the NMPC is solved from the current plant state; its inputs,
    piecewise constant per shooting interval, are applied to the plant, integrated with RK4 at
    ``dt`` (input held over the step), until the next re-plan. When a solve fails, the plant
    keeps flying the last successful solution (its inputs continued in time, the last one held
    past its horizon); before any success, hover thrust.

    Parameters
    ----------
    params : QuadrotorParams — vehicle (controller model and plant)
    reference : object with ``evaluate_many(ts (n,)) -> (n, 4)``, or such a callable
    duration : float — simulated time [s]
    replan_interval : float — re-plan period delta [s]
    horizon : float — prediction horizon T [s]
    intervals : int — shooting intervals N
    dt : float — plant integration step [s]
    x0 : (12,) ndarray, optional — initial state (default: hover at the origin)
    **nmpc_options — further keyword arguments of :class:`CasadiNmpc`

    Returns
    -------
    NmpcRun
    """
    if not dt > 0.0 or not duration > 0.0 or not replan_interval > 0.0:
        raise ConfigError(
            "dt, duration, replan_interval: expected > 0, got "
            f"{dt!r}, {duration!r}, {replan_interval!r}"
        )
    ref_fn = _reference_fn(reference)
    nmpc = CasadiNmpc(params, horizon=horizon, intervals=intervals, **nmpc_options)
    n_steps = round(duration / dt)
    steps_per_replan = max(round(replan_interval / dt), 1)
    t_grid = dt * np.arange(n_steps + 1)
    xs = np.empty((n_steps + 1, 12))
    us = np.empty((n_steps, 4))
    xs[0] = np.zeros(12) if x0 is None else np.asarray(x0, dtype=float)
    zero_d = np.zeros(6)
    hover = np.array([params.hover_thrust, 0.0, 0.0, 0.0])

    solve_times: list[float] = []
    statuses: list[str] = []
    solutions: list[NmpcSolution] = []
    failures = 0
    active: NmpcSolution | None = None
    for i in range(n_steps):
        t = t_grid[i]
        if i % steps_per_replan == 0:
            sol = nmpc.solve(t, xs[i], ref_fn)
            solve_times.append(sol.solve_time_s)
            statuses.append(sol.status)
            solutions.append(sol)
            if sol.success:
                active = sol
            else:
                failures += 1
        if active is None:
            u = hover
        else:
            k = min(math.floor((t - active.t) / nmpc.h + 1e-9), intervals - 1)
            u = active.U[:, k]
        us[i] = u
        xs[i + 1] = rk4_step(_plant(u, zero_d, params), xs[i], dt)

    r = ref_fn(t_grid)
    err = np.linalg.norm(xs[:, 0:3] - r[:, 0:3], axis=1)
    return NmpcRun(
        t=t_grid,
        x=xs,
        u=us,
        solve_times_s=solve_times,
        statuses=statuses,
        failures=failures,
        position_rmse_m=float(np.sqrt(np.mean(err**2))),
        final_position_error_m=float(err[-1]),
        max_pitch_deg=float(np.degrees(np.abs(xs[:, 7]).max())),
        max_roll_deg=float(np.degrees(np.abs(xs[:, 6]).max())),
        solutions=solutions,
    )
