"""The multi-rate closed loop: plant at dt, inner loop at dt, MPC every replan_interval.

Per inner step ``k`` (time ``t = k dt``): evaluate the active plan (flatness maps -> x_ref,
u_ref), run the inner controller on the measured state (actuator chain and limits inside),
record the true lumped disturbance the plant feels relative to the controller's eq. (6), then
integrate the plant over the step with the applied rotor speeds and the scenario's disturbance
held (RK4). Every ``replan_interval`` the MPC re-plans first.

Two engines run the same loop: ``"compiled"`` (default) runs the inner steps between two
re-plans in one numba kernel (:mod:`cadc.sim.engine_numba`), ``"numpy"`` calls the stateful
Python blocks (:mod:`cadc.sim.engine_numpy`; ``"python"`` is an alias); tests hold them to the
same trajectory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from cadc.disturbances import sample_disturbances
from cadc.errors import ConfigError
from cadc.inner.build import Gains
from cadc.outer.mpc import FlatnessMPC
from cadc.scenario import Scenario
from cadc.sim.engine_numpy import run_numpy
from cadc.sim.logfile import ParquetStream
from cadc.sim.metrics import compute_metrics
from cadc.sim.result import SimulationResult, StepLog
from cadc.sim.setup import build_inner_controller, build_world, disturbance_event_times

Engine = Literal["compiled", "numpy", "python"]
ENGINES = ("compiled", "numpy", "python")


def simulate(
    scenario: Scenario,
    *,
    controller: str | None = None,
    engine: Engine = "compiled",
    progress: Callable[[float], None] | None = None,
    solver: str | None = None,
    gains: Gains | None = None,
    log_stream: ParquetStream | None = None,
) -> SimulationResult:
    """Run a scenario in closed loop and compute its metrics (docs/reference/cli.md,
    docs/reference/api.md).

    Parameters
    ----------
    scenario : Scenario
    controller : str, optional — override ``inner.controller`` ("chadc" | "hinf-integral" | "se3")
    engine : "compiled" (default, numba) or "numpy" (the Python blocks; "python" is an alias)
    progress : callable, optional — called with the fraction done after each re-plan
    solver : str, optional — QP backend, overriding ``mpc.solver``
    gains : ChadcGains or IntegralHinfGains, optional — gains resolved beforehand (a campaign
        synthesises them once and ships them to its workers) instead of from ``inner.gains``
    log_stream : ParquetStream, optional — writes ``log.parquet`` while the flight runs
        (opened and ended here; the caller closes it, which raises what its writer raised)

    Returns
    -------
    SimulationResult — with ``status`` completed, diverged, beyond authority or non-finite
    state; never raises for a run-time failure (a failed solve, a bad measurement), only for
    bad configuration.
    """
    if controller is not None:
        scenario = scenario.with_controller(controller)
    if engine not in ENGINES:
        raise ConfigError(f"engine: expected 'compiled' or 'numpy', got {engine!r}")
    engine_name = "numpy" if engine == "python" else engine
    params = scenario.vehicle
    dt, n_steps = scenario.dt, scenario.n_steps
    times = np.arange(n_steps) * dt
    force, torque = sample_disturbances(scenario.disturbances, times)
    mpc = FlatnessMPC(scenario.mpc, params, scenario.reference, solver=solver, grid_dt=dt)
    inner = build_inner_controller(scenario.inner, params, dt, gains)
    y_ref = scenario.reference.evaluate_many(times)
    world = build_world(scenario)  # every random number of the flight, drawn from its seed
    log = StepLog.empty(n_steps, sensing=world.sensing)
    if world.qp_failures.any():  # [faults] qp_failure_probability: those re-plans fail
        mpc.forced_failures = world.qp_failures

    if engine_name == "compiled":
        from cadc.sim.engine_numba import run_numba, warm_up

        warm_up()  # load (or compile) the kernel outside the timed loop
        run = run_numba
    else:
        run = run_numpy
    steps_done = _steps_callback(progress, log_stream, n_steps)
    if log_stream is not None:
        log_stream.open(log.blocks(times))
    start_wall = time.perf_counter()
    try:
        status, message, k_done = run(scenario, mpc, inner, force, torque, log, steps_done, world)
    except BaseException:
        if log_stream is not None:
            log_stream.end(None)
        raise
    wall = time.perf_counter() - start_wall
    if log_stream is not None:
        log_stream.end(max(k_done, 1))  # the rows of the result below

    sl = slice(0, max(k_done, 1))
    t = times[sl]
    solve_times = np.asarray(mpc.stats.solve_times_s)
    metrics = compute_metrics(
        scenario=scenario.name,
        controller=scenario.inner.controller,
        status=status.value,
        t=t,
        x=log.x[sl],
        x_ref=log.x_ref[sl],
        y_ref=y_ref[sl],
        ref_accel=log.ref_accel[sl],
        u_applied=log.u_applied[sl],
        flags=log.flags[sl],
        duration_s=scenario.duration,
        mpc_solve_times_s=solve_times,
        mpc_failures=mpc.stats.failures,
        mpc_events=mpc.stats.events,
        mpc_stats=mpc.stats,
        wall_time_s=wall,
        mpc_settings=scenario.mpc,
        params=params,
        event_times=disturbance_event_times(scenario),
        engine=engine_name,
    )
    return SimulationResult(
        scenario=scenario.name,
        controller=scenario.inner.controller,
        status=status,
        message=message,
        t=t,
        x=log.x[sl],
        x_ref=log.x_ref[sl],
        u_cmd=log.u_cmd[sl],
        u_applied=log.u_applied[sl],
        d_true=log.d_true[sl],
        d_hat=log.d_hat[sl],
        y_ref=y_ref[sl],
        ref_accel=log.ref_accel[sl],
        flags=log.flags[sl],
        wind=log.wind[sl],
        x_meas=log.meas[sl],
        rotor_speeds=log.rotor_speed[sl],
        mpc_solve_times_s=solve_times,
        mpc_failures=mpc.stats.failures,
        mpc_events=list(mpc.stats.events),
        wall_time_s=wall,
        duration_s=scenario.duration,
        metrics=metrics,
    )


def _steps_callback(
    progress: Callable[[float], None] | None, stream: ParquetStream | None, n_steps: int
) -> Callable[[int], None] | None:
    """What the engine calls with the steps it has done: the log's stream learns which rows
    are final, the progress callback the fraction done."""
    if stream is None and progress is None:
        return None
    if stream is None:
        assert progress is not None
        return lambda k: progress(k / n_steps)
    if progress is None:
        return stream.advance

    def both(k: int) -> None:
        stream.advance(k)
        progress(k / n_steps)

    return both
