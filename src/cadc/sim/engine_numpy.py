"""The numpy engine: the closed loop on the stateful Python blocks of cadc.

It calls only the Python originals of each equation (the flat maps on the numpy evaluation of
the plan, the controllers, the actuator chain, the plants with RK4); the compiled engine runs
their twins, so each checks the other. Slow (about 250 µs per step) and plain to read.

Its controller side is :class:`cadc.Controller` (docs/guide/embedding.md), one ``update`` per step:
plant state
-> measurement -> ``Controller.update`` -> rotors -> plant.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cadc._typing import FloatArray
from cadc.controller import Controller
from cadc.flags import FLAG_SATURATED
from cadc.indices import PHI, POS, THETA, VEL, Z
from cadc.inner.control import InnerController
from cadc.models.motors import motor_step, thrust_scales_at
from cadc.models.plants import true_lumped_disturbance
from cadc.models.sensors import sensor_reading
from cadc.models.wind import (
    dryden_parameters,
    dryden_step,
    mean_wind_at,
    turbulence_ned,
    wind_airspeed,
)
from cadc.outer.mpc import FlatnessMPC
from cadc.scenario import Scenario
from cadc.sim.result import SimStatus, StepLog
from cadc.sim.setup import (
    DIVERGED_TILT_RAD,
    DIVERGED_TRACKING_M,
    PlanHistory,
    World,
    build_plant,
    divergence_verdict,
    hover_rotor_speeds,
)


def run_numpy(
    scenario: Scenario,
    mpc: FlatnessMPC,
    inner: InnerController,
    force: FloatArray,
    torque: FloatArray,
    log: StepLog,
    progress: Callable[[int], None] | None,
    world: World,
) -> tuple[SimStatus, str, int]:
    """The closed loop on the Python blocks of cadc (the numpy originals of every equation).

    Returns (status, message, steps done); ``progress`` is called with the steps done (their
    rows of ``log`` are final) after each re-plan's steps.
    """
    params = scenario.vehicle
    plant_params = scenario.plant_params()
    rigid = scenario.plant.model == "rigid-body"
    drag = world.drag if world.drag_on else None
    plant = build_plant(scenario, drag)
    dt, n_steps, per_replan = scenario.dt, scenario.n_steps, scenario.steps_per_replan
    x = plant.x
    # the controller side: what a user embeds (its first update plans and resets the law)
    controller = Controller.from_parts(mpc, inner, dt)
    omega = hover_rotor_speeds(params)
    z_turb = world.turbulence[0].copy()
    wmax2 = plant_params.max_rotor_speed**2
    plans = PlanHistory()
    for k in range(n_steps):
        t = k * dt
        log.x[k] = x
        y = (
            sensor_reading(k, x, log.x, world.noise, world.bias, world.dropped, world.faults,
                           world.delay)
            if world.sensing
            else x
        )  # fmt: skip
        out = controller.update(t, y)
        if out.replanned:
            assert controller.plan is not None
            plans.add(k, controller.plan)
        if progress is not None and k % per_replan == 0:
            progress(k)
        x_ref = out.x_ref
        flags = int(out.flags)
        # the rotors: the plant's own limits, motor lag, thrust scales
        if world.motors:
            commanded = out.rotor_speeds
            if np.any(commanded > world.max_speed):
                flags |= FLAG_SATURATED
            omega = motor_step(omega, commanded, world.tau, dt, world.min_speed, world.max_speed)
            scales = thrust_scales_at(
                t, world.base_scale, world.fault_rotor, world.fault_at, world.fault_scale
            )
            rotor_plant = scales * omega * omega
        else:
            rotor_plant = np.minimum(out.rotor_speeds_sq, wmax2)
            if np.any(rotor_plant != out.rotor_speeds_sq):
                flags |= FLAG_SATURATED  # the plant's rotors are weaker than the model's
            omega = np.sqrt(rotor_plant)
        # the wind at the vehicle (it acts only through the drag)
        wind: FloatArray = np.zeros(3)
        if world.windy:
            h = -x[Z]
            wind = mean_wind_at(world.mean20, h, world.shear)
            if world.turbulent:
                airspeed = wind_airspeed(x[VEL], wind, world.min_airspeed)
                par = dryden_parameters(h, world.w20)
                turbulence = turbulence_ned(z_turb, par[0:3], wind)
                z_turb = dryden_step(z_turb, world.turbulence[k + 1], par[3:6], airspeed, dt)
                wind = wind + turbulence
        log.x_ref[k] = x_ref
        log.u_cmd[k] = out.u_commanded
        log.u_applied[k] = out.u
        log.d_hat[k] = out.d_hat
        log.ref_accel[k] = out.ref_accel
        log.flags[k] = flags
        log.meas[k] = y
        if world.windy:  # else the row stays 0 (StepLog.empty)
            log.wind[k] = wind
        log.rotor_speed[k] = omega
        log.d_true[k] = true_lumped_disturbance(
            x, rotor_plant, out.u, force[k], torque[k], plant_params, params, rigid,
            drag, wind, omega,
        )  # fmt: skip
        x = plant.step(rotor_plant, force[k], torque[k], dt, wind, omega)
        if not np.all(np.isfinite(x)):
            return SimStatus.NON_FINITE, f"state became non-finite at t = {t + dt:.3f} s", k + 1
        err = float(np.linalg.norm(x[POS] - x_ref[POS]))
        if err > DIVERGED_TRACKING_M or max(abs(x[PHI]), abs(x[THETA])) > DIVERGED_TILT_RAD:
            verdict, message = divergence_verdict(
                log, k + 1, dt, plans, params, plant_params, world
            )
            return verdict, message, k + 1
    if progress is not None:
        progress(n_steps)
    return SimStatus.COMPLETED, "completed", n_steps
