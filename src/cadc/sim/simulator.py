"""The multi-rate closed loop: plant at dt, inner loop at dt, MPC every replan_interval.

Per inner step ``k`` (time ``t = k dt``): evaluate the active plan (flatness maps -> x_ref,
u_ref), run the inner controller on the measured state (actuator chain and limits inside),
record the true lumped disturbance the plant feels relative to the controller's eq. (6), then
integrate the plant over the step with the applied rotor speeds and the scenario's disturbance
held (RK4). Every ``replan_interval`` the MPC re-plans first.

Two engines run the same loop: ``"python"`` calls the stateful blocks of cadc (the reference
implementation), ``"compiled"`` runs the inner steps between two re-plans in one numba kernel
(``cadc.sim.engine_numba``); tests hold them to the same trajectory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from cadc._typing import FloatArray
from cadc.disturbances import sample_disturbances
from cadc.errors import ConfigError, SingularityError
from cadc.flat.flatness import flat_to_state_input
from cadc.flat.plan import Plan
from cadc.inner.control import (
    CompositeController,
    InnerController,
    IntegralHinfController,
    StepFlag,
)
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains, load_gains, paper_gains
from cadc.models.actuators import wrench_from_rotors
from cadc.models.nominal import nominal_dynamics
from cadc.models.plants import NominalPlant, Plant, RigidBodyPlant
from cadc.models.rigid_body import rigid_body_dynamics
from cadc.models.rotation import euler_rate_matrix, euler_rate_matrix_dot
from cadc.outer.mpc import FlatnessMPC
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.settings import InnerSettings
from cadc.sim.metrics import compute_metrics
from cadc.sim.result import SimStatus, SimulationResult, StepLog

Engine = Literal["python", "compiled"]

#: [m] the run is declared diverged when the vehicle is this far from the plan
DIVERGED_TRACKING_M = 25.0
#: [rad] ... or when roll or pitch pass this angle (eq. 6 and Psi are meaningless beyond)
DIVERGED_TILT_RAD = np.radians(85.0)


def resolve_gains(inner: InnerSettings, params: QuadrotorParams) -> ChadcGains | IntegralHinfGains:
    """The gains an ``[inner]`` table asks for: the paper's, synthesised, or read from a file.

    The paper prints no baseline gains: for ``controller = "hinf-integral"`` both ``"paper"``
    and ``"synthesize"`` synthesise it (SPEC §4.8) at the smallest gamma the bounded real lemma
    reaches with its largest gain entry no larger than that of the CHADC gains the same
    ``gains`` setting gives (the paper's 154, or the synthesised CHADC's): both inner loops
    fly with the same gain budget. ``inner.baseline_max_gain`` sets another budget.
    """
    if inner.gains in ("paper", "synthesize"):
        # cvxpy (the LMI solvers) is imported only when gains are synthesised
        if inner.gains == "paper":
            chadc = paper_gains(params)
        else:
            from cadc.inner.synthesis.lmi import synthesize_chadc

            chadc = synthesize_chadc(params, gamma=inner.gamma, lam=inner.lam)
        if inner.controller == "chadc":
            return chadc
        from cadc.inner.synthesis.baseline import synthesize_integral_hinf

        budget = inner.baseline_max_gain
        return synthesize_integral_hinf(
            params,
            integral_weight=inner.integral_weight,
            max_gain=float(np.max(np.abs(chadc.K))) if budget is None else budget,
            radius=12.0,
        )
    gains = load_gains(inner.gains)
    wanted = ChadcGains if inner.controller == "chadc" else IntegralHinfGains
    if not isinstance(gains, wanted):
        raise ConfigError(
            f"inner.gains: {inner.gains} holds gains of another controller than "
            f"inner.controller = {inner.controller!r}"
        )
    return gains


def build_inner_controller(
    inner: InnerSettings,
    params: QuadrotorParams,
    dt: float,
    gains: ChadcGains | IntegralHinfGains | None = None,
) -> InnerController:
    """The inner controller of ``inner``, with ``gains`` if given, else :func:`resolve_gains`."""
    if gains is None:
        gains = resolve_gains(inner, params)
    wanted = ChadcGains if inner.controller == "chadc" else IntegralHinfGains
    if not isinstance(gains, wanted):
        raise ConfigError(
            f"gains: got {type(gains).__name__} for inner.controller = {inner.controller!r}"
        )
    if isinstance(gains, ChadcGains):
        return CompositeController(gains.K, gains.L, params, dt, observer=inner.observer_enabled)
    return IntegralHinfController(gains.K, params, dt)


def build_plant(scenario: Scenario) -> Plant:
    params = scenario.plant_params()
    x0 = scenario.initial_state()
    if scenario.plant.model == "rigid-body":
        return RigidBodyPlant(params, x0)
    return NominalPlant(params, x0)


def disturbance_event_times(scenario: Scenario) -> list[float]:
    """Times at which the disturbance changes (starts and stops) within the run."""
    out = []
    for d in scenario.disturbances:
        start = float(d.start)
        out.append(start)
        stop = getattr(d, "stop", None)
        if stop is None and hasattr(d, "duration"):
            stop = start + float(d.duration)
        if stop is not None:
            out.append(float(stop))
    return sorted(t for t in set(out) if 0.0 <= t < scenario.duration)


def true_lumped_disturbance(
    x: FloatArray,
    rotor_sq: FloatArray,
    u_applied: FloatArray,
    force: FloatArray,
    torque: FloatArray,
    plant_params: QuadrotorParams,
    model_params: QuadrotorParams,
    rigid: bool,
) -> FloatArray:
    """(6,) what the plant's accelerations differ by from eq. (6) of the controller's model.

    This is the lumped ``d`` the observer estimates: external forces and torques and any
    mismatch between the plant and the controller's model, but not the rotor saturation (the
    observer sees the applied input).
    """
    nominal = nominal_dynamics(x, u_applied, np.zeros(6), model_params)
    if not rigid:
        from cadc.models.rigid_body import lumped_disturbance

        d = lumped_disturbance(x, force, torque, plant_params)
        wrench = wrench_from_rotors(rotor_sq, plant_params)
        from cadc.models.actuators import wrench_to_pseudo

        u_plant = wrench_to_pseudo(x, wrench, plant_params)
        actual = nominal_dynamics(x, u_plant, d, plant_params)
    else:
        eta, eta_dot = x[6:9], x[9:12]
        Psi = euler_rate_matrix(eta)
        s = x.copy()
        s[9:12] = Psi @ eta_dot
        sdot = rigid_body_dynamics(
            s, wrench_from_rotors(rotor_sq, plant_params), force, torque, plant_params
        )
        actual = nominal.copy()
        actual[3:6] = sdot[3:6]
        actual[9:12] = np.linalg.solve(
            Psi, sdot[9:12] - euler_rate_matrix_dot(eta, eta_dot) @ eta_dot
        )
    return np.concatenate([actual[3:6] - nominal[3:6], actual[9:12] - nominal[9:12]])


def _reference_at(
    plan: Plan, t: float, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """x_ref (12,), u_ref (4,), plan acceleration (3,), flags: the flat map of the plan at t."""
    sigma = plan.evaluate(t)
    try:
        x_ref, u_ref = flat_to_state_input(sigma, params)
        return x_ref, u_ref, sigma[0:3, 2], 0
    except SingularityError:
        x_ref = np.zeros(12)
        x_ref[0:3] = sigma[0:3, 0]
        x_ref[8] = sigma[3, 0]
        return (
            x_ref,
            np.array([params.hover_thrust, 0, 0, 0]),
            sigma[0:3, 2],  # the plan's own acceleration, so the violation metric sees it
            int(StepFlag.REFERENCE_SINGULAR),
        )


def simulate(
    scenario: Scenario,
    *,
    controller: str | None = None,
    engine: Engine = "compiled",
    progress: Callable[[float], None] | None = None,
    solver: str | None = None,
    gains: ChadcGains | IntegralHinfGains | None = None,
) -> SimulationResult:
    """Run a scenario in closed loop and compute its metrics (SPEC §7, §8).

    Parameters
    ----------
    scenario : Scenario
    controller : str, optional — override ``inner.controller`` ("chadc" | "hinf-integral")
    engine : "compiled" (default, numba) or "python" (the reference implementation)
    progress : callable, optional — called with the fraction done after each re-plan
    solver : str, optional — QP backend, overriding ``mpc.solver``
    gains : ChadcGains or IntegralHinfGains, optional — gains resolved beforehand (a campaign
        synthesises them once and ships them to its workers) instead of from ``inner.gains``

    Returns
    -------
    SimulationResult — with ``status`` completed, diverged or non-finite state; never raises
    for a run-time failure (a failed solve, a bad measurement), only for bad configuration.
    """
    if controller is not None:
        scenario = scenario.with_controller(controller)
    if engine not in ("python", "compiled"):
        raise ConfigError(f"engine: expected 'python' or 'compiled', got {engine!r}")
    params = scenario.vehicle
    dt, n_steps = scenario.dt, scenario.n_steps
    times = np.arange(n_steps) * dt
    force, torque = sample_disturbances(scenario.disturbances, times)
    mpc = FlatnessMPC(scenario.mpc, params, scenario.reference, solver=solver)
    inner = build_inner_controller(scenario.inner, params, dt, gains)
    y_ref = scenario.reference.evaluate_many(times)

    log = StepLog.empty(n_steps)

    if engine == "compiled":
        from cadc.sim.engine_numba import run_compiled, warm_up

        warm_up()  # load (or compile) the kernel outside the timed loop
    start_wall = time.perf_counter()
    if engine == "compiled":
        status, message, k_done = run_compiled(scenario, mpc, inner, force, torque, log, progress)
    else:
        status, message, k_done = _run_python(scenario, mpc, inner, force, torque, log, progress)
    wall = time.perf_counter() - start_wall

    sl = slice(0, max(k_done, 1))
    result = SimulationResult(
        scenario=scenario.name,
        controller=scenario.inner.controller,
        status=status,
        message=message,
        t=times[sl],
        x=log.x[sl],
        x_ref=log.x_ref[sl],
        u_cmd=log.u_cmd[sl],
        u_applied=log.u_applied[sl],
        d_true=log.d_true[sl],
        d_hat=log.d_hat[sl],
        y_ref=y_ref[sl],
        ref_accel=log.ref_accel[sl],
        flags=log.flags[sl],
        mpc_solve_times_s=np.asarray(mpc.stats.solve_times_s),
        mpc_failures=mpc.stats.failures,
        mpc_events=list(mpc.stats.events),
        wall_time_s=wall,
        duration_s=scenario.duration,
    )
    result.metrics = compute_metrics(
        scenario=scenario.name,
        controller=scenario.inner.controller,
        status=status.value,
        t=result.t,
        x=result.x,
        x_ref=result.x_ref,
        y_ref=result.y_ref,
        ref_accel=result.ref_accel,
        u_applied=result.u_applied,
        flags=result.flags,
        duration_s=scenario.duration,
        mpc_solve_times_s=result.mpc_solve_times_s,
        mpc_failures=result.mpc_failures,
        wall_time_s=wall,
        mpc_settings=scenario.mpc,
        params=params,
        event_times=disturbance_event_times(scenario),
    )
    result.metrics["mpc"]["events"] = [
        {"time_s": t, "status": s, "detail": d} for t, s, d in result.mpc_events
    ]
    result.metrics["engine"] = engine
    return result


def _run_python(
    scenario: Scenario,
    mpc: FlatnessMPC,
    inner: InnerController,
    force: FloatArray,
    torque: FloatArray,
    log: StepLog,
    progress: Callable[[float], None] | None,
) -> tuple[SimStatus, str, int]:
    params = scenario.vehicle
    plant_params = scenario.plant_params()
    rigid = scenario.plant.model == "rigid-body"
    plant = build_plant(scenario)
    dt, n_steps, per_replan = scenario.dt, scenario.n_steps, scenario.steps_per_replan
    x = plant.x
    thrust = params.hover_thrust
    plan: Plan | None = None
    mpc_flag = 0
    for k in range(n_steps):
        t = k * dt
        if k % per_replan == 0:
            res = mpc.step(t, x, thrust)
            plan = res.plan
            mpc_flag = int(StepFlag.MPC_FALLBACK) if res.fallback else 0
            if k == 0:
                inner.reset(x, _reference_at(plan, t, params)[0])
            if progress is not None:
                progress(k / n_steps)
        assert plan is not None
        x_ref, u_ref, acc, ref_flag = _reference_at(plan, t, params)
        out = inner.step(x, x_ref, u_ref)
        log.x[k] = x
        log.x_ref[k] = x_ref
        log.u_cmd[k] = out.u_commanded
        log.u_applied[k] = out.u_applied
        log.d_hat[k] = out.d_hat
        log.ref_accel[k] = acc
        log.flags[k] = out.flags | mpc_flag | ref_flag
        rotor_plant = np.minimum(out.rotor_sq_applied, plant_params.max_rotor_speed**2)
        if np.any(rotor_plant != out.rotor_sq_applied):
            log.flags[k] |= StepFlag.SATURATED  # the plant's rotors are weaker than the model's
        log.d_true[k] = true_lumped_disturbance(
            x, rotor_plant, out.u_applied, force[k], torque[k], plant_params, params, rigid
        )
        thrust = float(out.u_applied[0])
        x = plant.step(rotor_plant, force[k], torque[k], dt)
        if not np.all(np.isfinite(x)):
            return SimStatus.NON_FINITE, f"state became non-finite at t = {t + dt:.3f} s", k + 1
        err = float(np.linalg.norm(x[0:3] - x_ref[0:3]))
        if err > DIVERGED_TRACKING_M or max(abs(x[6]), abs(x[7])) > DIVERGED_TILT_RAD:
            return (
                SimStatus.DIVERGED,
                f"diverged at t = {t + dt:.3f} s: tracking error {err:.1f} m, "
                f"roll {np.degrees(x[6]):.0f} deg, pitch {np.degrees(x[7]):.0f} deg",
                k + 1,
            )
    if progress is not None:
        progress(1.0)
    return SimStatus.COMPLETED, "completed", n_steps
