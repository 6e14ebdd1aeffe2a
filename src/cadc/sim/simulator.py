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
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from cadc._typing import FloatArray
from cadc.disturbances import sample_disturbances
from cadc.errors import ConfigError
from cadc.inner.build import Gains
from cadc.outer.mpc import FlatnessMPC
from cadc.scenario import Scenario
from cadc.sim.engine_numpy import run_numpy
from cadc.sim.logfile import ParquetStream
from cadc.sim.metrics import compute_metrics
from cadc.sim.result import SimulationResult, StepLog
from cadc.sim.setup import (
    World,
    build_inner_controller,
    build_world,
    disturbance_event_times,
)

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
    inputs: FlightInputs | None = None,
    scratch: LogScratch | None = None,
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
    inputs : FlightInputs, optional — :func:`flight_inputs` of this scenario with any
        controller (what the controllers of one flight share: a campaign draws them once)
    scratch : LogScratch, optional — holds the log of the caller's previous flight, refilled
        and reused when it has this flight's length and layout (a campaign's worker keeps
        one); the result's arrays are then views of it, valid until the next flight reuses it

    Returns
    -------
    SimulationResult — with ``status`` completed, diverged, beyond authority or non-finite
    state; never raises for a run-time failure (a failed solve, a bad measurement), only for
    bad configuration.
    """
    if not isinstance(scenario, Scenario):
        raise ConfigError(
            f"simulate flies quadrotor scenarios, got a {type(scenario).__name__}: a crane "
            "scenario flies with cadc.sim.crane.fly_crane (or cadc run)"
        )
    if controller is not None:
        scenario = scenario.with_controller(controller)
    if engine not in ENGINES:
        raise ConfigError(f"engine: expected 'compiled' or 'numpy', got {engine!r}")
    engine_name = "numpy" if engine == "python" else engine
    params = scenario.vehicle
    dt, n_steps = scenario.dt, scenario.n_steps
    if inputs is None:
        inputs = flight_inputs(scenario)
    elif inputs.times.size != n_steps:
        raise ConfigError(f"inputs: {inputs.times.size} steps, the scenario has {n_steps}")
    times, force, torque, y_ref, world, event_times = inputs
    mpc = FlatnessMPC(scenario.mpc, params, scenario.reference, solver=solver, grid_dt=dt)
    inner = build_inner_controller(scenario.inner, params, dt, gains)
    log = StepLog.empty(n_steps, world.sensing, reuse=scratch.log if scratch else None)
    if scratch is not None:
        scratch.log = log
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
        event_times=event_times,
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


@dataclass
class LogScratch:
    """A log kept from one flight to the next (:func:`simulate`'s ``scratch``)."""

    log: StepLog | None = None


class FlightInputs(NamedTuple):
    """What every controller of one flight flies through, drawn before the flight: the steps'
    times [s] (n,), the disturbance's force and torque (n, 3) [N, N m], the user's reference
    (n, 4) [m, rad], the :class:`~cadc.sim.setup.World` (every random number, from the seed)
    and the disturbance's event times [s]. None of it depends on ``[inner]``."""

    times: FloatArray
    force: FloatArray
    torque: FloatArray
    y_ref: FloatArray
    world: World
    event_times: list[float]


def flight_inputs(scenario: Scenario) -> FlightInputs:
    """The :class:`FlightInputs` of ``scenario`` (the same for any ``inner.controller``)."""
    times = np.arange(scenario.n_steps) * scenario.dt
    force, torque = sample_disturbances(scenario.disturbances, times)
    y_ref = scenario.reference.evaluate_many(times)
    world = build_world(scenario)  # every random number of the flight, drawn from its seed
    return FlightInputs(times, force, torque, y_ref, world, disturbance_event_times(scenario))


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
