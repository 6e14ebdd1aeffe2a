"""The compiled engine: the inner steps between two re-plans in one numba kernel.

The kernel only orchestrates: every equation it evaluates is the compiled twin that sits beside
its Python original (flat maps, control laws, observer, actuator chain, plant, felt disturbance),
and the numpy engine (:mod:`cadc.sim.engine_numpy`) runs the originals, so the two engines check
each other (``tests/test_engines.py``). The MPC re-plans between kernel calls (one compiled call
of its own per re-plan).

The kernel's inputs travel as three named tuples: :class:`LoopData` (what stays constant during
a run), :class:`LoopState` (what the loop advances) and the :class:`~cadc.sim.result.StepLog`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from cadc._numba import constant, kernel, steps, twin
from cadc._typing import FloatArray
from cadc.flags import (
    FLAG_COMMAND_REJECTED,
    FLAG_MEASUREMENT_REJECTED,
    FLAG_SATURATED,
)
from cadc.flat.plan import reference_at_nb
from cadc.indices import PHI, THETA
from cadc.inner.control import (
    LAW_CHADC,
    CompositeController,
    InnerController,
    IntegralHinfController,
    error_state_nb,
    law_advance_nb,
)
from cadc.inner.step import law_arrays, law_feedback_nb
from cadc.models.actuators import actuate_nb, wrench_from_rotors_nb, wrench_to_pseudo_nb
from cadc.models.motors import motor_step_nb, thrust_scales_at_nb
from cadc.models.nominal import nominal_dynamics_nb
from cadc.models.plants import (
    held_drag_nb,
    nominal_step_nb,
    plant_derivative_nb,
    plant_work,
    rigid_body_step_nb,
    true_lumped_disturbance_nb,
)
from cadc.models.rigid_body import (
    from_flat_state,
    lumped_disturbance_nb,
    to_flat_state,
    to_flat_state_nb,
)
from cadc.models.sensors import sensor_reading_nb
from cadc.models.wind import (
    dryden_parameters_nb,
    dryden_step_nb,
    mean_wind_at_nb,
    turbulence_ned_nb,
    wind_airspeed_nb,
)
from cadc.outer.mpc import FlatnessMPC
from cadc.params import P_GRAVITY, P_MASS, P_WMAX2
from cadc.scenario import Scenario
from cadc.sim.result import SimStatus, StepLog
from cadc.sim.setup import (
    DIVERGED_TILT_RAD,
    DIVERGED_TRACKING_M,
    PlanHistory,
    World,
    divergence_verdict,
    empty_world,
    hover_rotor_speeds,
)

STATUS_RUNNING, STATUS_DIVERGED, STATUS_NON_FINITE = 0, 1, 2


class LoopData(NamedTuple):
    """What the kernel reads and never changes during a run.

    ``cp``/``pp``: packed parameters of the controller's model and of the plant
    (:attr:`~cadc.params.QuadrotorParams.packed`); ``K`` (4, 12), (4, 16) or SE(3)'s (4, 3),
    ``L`` (6, 12), ``Phi`` (6, 6), ``Gamma`` (6, 16): the law's gains and the discretised
    observer; ``envelope``, ``S``, ``pv``, ``E``, ``Gamma_d``: the scheme
    (:class:`~cadc.inner.step.LawArrays`); ``force``, ``torque`` (n, 3): the body-frame
    disturbance per step [N, N m].
    """

    dt: float
    rigid: bool
    law: int
    cp: FloatArray
    pp: FloatArray
    K: FloatArray
    L: FloatArray
    Phi: FloatArray
    Gamma: FloatArray
    envelope: bool
    S: FloatArray
    pv: FloatArray
    E: FloatArray
    Gamma_d: FloatArray
    force: FloatArray
    torque: FloatArray
    diverged_m: float
    diverged_tilt: float


class LoopState(NamedTuple):
    """What the kernel advances in place: plant state ``s`` (12,) (rigid body: [p, v, eta,
    Omega]; nominal: eq. 6), observer state ``xi`` (6,), the baseline's integrals (4,), the
    last disturbance estimate (6,), held while measurements are rejected, the actual rotor
    speeds ``omega`` (4,) [rad/s] and the normalised Dryden filter state ``z`` (5,)."""

    s: FloatArray
    xi: FloatArray
    integral: FloatArray
    d_hat: FloatArray
    omega: FloatArray
    z: FloatArray


@twin
def measurement_nb(k, xt, log, world, y):  # pragma: no cover - compiled
    """What the controllers see at step ``k`` (12,) into ``y``: the true state ``xt`` as it is,
    or the sensors' reading of it (:func:`~cadc.models.sensors.sensor_reading_nb`)."""
    if world.sensing:
        sensor_reading_nb(k, xt, log.x, world.noise, world.bias, world.dropped, world.faults,
                          world.delay, y)  # fmt: skip
    else:
        for i in range(12):
            y[i] = xt[i]


@steps
def run_steps(  # pragma: no cover
    k0, k1, breaks, coeffs, mpc_flag, data, world, state, log, pw, arrays
):
    """:func:`run_segment`'s loop, in the work ``arrays`` it allocated (no allocation and no
    reference counting here: see :data:`cadc._numba.steps`).

    Returns (status, steps done). Per step: the true state and the measurement, the reference
    pair from the plan, the law, the actuator chain of the controller's model, the law's update
    with the applied input, the rotors (the plant's limits, motor lag, thrust scales), the wind,
    the felt disturbance, RK4 of the plant (with drag), the log row.
    """
    cp, pp, s = data.cp, data.pp, state.s
    m, g = cp[P_MASS], cp[P_GRAVITY]
    (sig, x, xt, wc, scales, wind, wbar, wt, par, znext, x_zero, xr, ur, xe, dh, ufb, ucmd,
     uapp, rc, ra, rpl, wpl, upl, dpl, k1v, dtrue, tmp, work, w_cmd, w_app, dn,
     tmp2, ework) = arrays  # fmt: skip
    k2v, k3v, k4v, st = pw.k2, pw.k3, pw.k4, pw.st
    for k in range(k0, k1):
        t = k * data.dt
        # -- the true eq. (6) state of the plant, and what the controllers measure of it
        if data.rigid:
            to_flat_state_nb(s, xt, tmp)
        else:
            for i in range(12):
                xt[i] = s[i]
        for i in range(12):
            log.x[k, i] = xt[i]
        measurement_nb(k, xt, log, world, x)
        flags = mpc_flag
        # -- reference pair from the plan (hover hold where the flat map is singular)
        flags |= reference_at_nb(breaks, coeffs, t, m, g, sig, xr, ur)
        finite = True
        for i in range(12):
            if not math.isfinite(x[i]):
                finite = False
        # -- inner law
        if finite:
            error_state_nb(x, xr, xe)
            flags |= law_feedback_nb(data.envelope, data.law, x, xr, ur, xe, state.xi,
                                     state.integral, data.K, data.L, data.S, data.pv, data.E, cp,
                                     ufb, dh, work, ework)  # fmt: skip
            for i in range(4):
                ucmd[i] = ur[i] + ufb[i]
        else:
            flags |= FLAG_MEASUREMENT_REJECTED
            for i in range(4):
                ucmd[i] = ur[i]
        cmd_ok = True
        for i in range(4):
            if not math.isfinite(ucmd[i]):
                cmd_ok = False
        if not cmd_ok:
            ucmd[0], ucmd[1], ucmd[2], ucmd[3] = m * g, 0.0, 0.0, 0.0
            flags |= FLAG_COMMAND_REJECTED
        # -- actuator chain (controller's model; a rejected measurement acts as level hover)
        if actuate_nb(x if finite else x_zero, ucmd, cp, uapp, rc, ra, w_cmd, w_app, tmp,
                      data.envelope):  # fmt: skip
            flags |= FLAG_SATURATED
        # -- the law's own state, advanced with the applied input
        if finite:
            for i in range(4):
                ufb[i] = uapp[i] - ur[i]
            law_advance_nb(data.envelope, data.law, x, xr, ur, uapp[0], xe, ufb, state.xi,
                           state.integral, data.Phi, data.Gamma, data.Gamma_d, data.dt, m, g,
                           flags, work, ework)  # fmt: skip
        # -- rotors: the plant's own limits, motor lag and thrust scales
        if world.motors:
            for i in range(4):
                wc[i] = math.sqrt(ra[i])
                if wc[i] > world.max_speed:
                    flags |= FLAG_SATURATED
            motor_step_nb(state.omega, wc, world.tau, data.dt, world.min_speed, world.max_speed,
                          state.omega)  # fmt: skip
            thrust_scales_at_nb(t, world.base_scale, world.fault_rotor, world.fault_at,
                                world.fault_scale, scales)  # fmt: skip
            for i in range(4):
                rpl[i] = scales[i] * state.omega[i] * state.omega[i]
        else:
            for i in range(4):
                v = ra[i]
                if v > pp[P_WMAX2]:
                    v = pp[P_WMAX2]
                    flags |= FLAG_SATURATED
                rpl[i] = v
                state.omega[i] = math.sqrt(v)
        wrench_from_rotors_nb(rpl, pp, wpl)
        # -- wind at the vehicle (it acts only through the drag)
        if world.windy:
            h = -xt[2]
            mean_wind_at_nb(world.mean20, h, world.shear, wbar)
            for i in range(3):
                wind[i] = wbar[i]
            if world.turbulent:
                airspeed = wind_airspeed_nb(xt[3:6], wbar, world.min_airspeed)
                dryden_parameters_nb(h, world.w20, par)
                turbulence_ned_nb(state.z, par[0:3], wbar, wt)
                for i in range(3):
                    wind[i] += wt[i]
                dryden_step_nb(state.z, world.turbulence[k + 1], par[3:6], airspeed, data.dt,
                               znext)  # fmt: skip
                for i in range(5):
                    state.z[i] = znext[i]
        Fk = data.force[k]
        Mk = data.torque[k]
        if data.rigid:
            plant_derivative_nb(s, wpl, Fk, Mk, pp, world.drag_on, world.drag, wind, state.omega,
                                k1v, pw)  # fmt: skip
            true_lumped_disturbance_nb(xt, k1v, True, uapp, cp, dtrue, dn, tmp, tmp2)
            rigid_body_step_nb(s, wpl, Fk, Mk, pp, data.dt, k1v, world.drag_on, world.drag, wind,
                               state.omega, pw)  # fmt: skip
        else:
            held_drag_nb(xt, Fk, Mk, world.drag_on, world.drag, wind, state.omega, pw)
            wrench_to_pseudo_nb(xt, wpl, pp, upl, tmp)
            lumped_disturbance_nb(xt, pw.fm[0:3], pw.fm[3:6], pp, dpl, tmp)
            nominal_dynamics_nb(s, upl, dpl, pp[P_MASS], pp[P_GRAVITY], k1v)
            true_lumped_disturbance_nb(xt, k1v, False, uapp, cp, dtrue, dn, tmp, tmp2)
            nominal_step_nb(s, upl, dpl, pp, data.dt, k1v, k2v, k3v, k4v, st)
        # -- log
        for i in range(12):
            log.meas[k, i] = x[i]
            log.x_ref[k, i] = xr[i]
        if world.windy:  # else the row stays 0 (untouched, so never resident: StepLog.empty)
            for i in range(3):
                log.wind[k, i] = wind[i]
        for i in range(4):
            log.rotor_speed[k, i] = state.omega[i]
            log.u_cmd[k, i] = ucmd[i]
            log.u_applied[k, i] = uapp[i]
        for i in range(6):
            log.d_true[k, i] = dtrue[i]
            log.d_hat[k, i] = dh[i]
        log.ref_accel[k, 0], log.ref_accel[k, 1], log.ref_accel[k, 2] = (
            sig[0, 2],
            sig[1, 2],
            sig[2, 2],
        )
        log.flags[k] = flags
        # -- health of the new state
        for i in range(12):
            if not math.isfinite(s[i]):
                return STATUS_NON_FINITE, k + 1
        ex, ey, ez = s[0] - xr[0], s[1] - xr[1], s[2] - xr[2]
        if math.sqrt(ex * ex + ey * ey + ez * ez) > data.diverged_m:
            return STATUS_DIVERGED, k + 1
        if abs(s[PHI]) > data.diverged_tilt or abs(s[THETA]) > data.diverged_tilt:
            return STATUS_DIVERGED, k + 1
    return STATUS_RUNNING, k1


@kernel
def run_segment(k0, k1, breaks, coeffs, mpc_flag, data, world, state, log, pw):  # pragma: no cover
    """Run inner steps ``k0 .. k1-1`` on the plan (``breaks``, ``coeffs``).

    Returns (status, steps done). Allocates the work arrays and runs :func:`run_steps` in them.
    """
    sig = np.empty((4, 5))
    x = np.empty(12)
    xt = np.empty(12)
    wc = np.empty(4)
    scales = np.empty(4)
    wind = np.zeros(3)
    wbar = np.empty(3)
    wt = np.empty(3)
    par = np.empty(6)
    znext = np.empty(5)
    x_zero = np.zeros(12)
    xr = np.empty(12)
    ur = np.empty(4)
    xe = np.empty(12)
    dh = state.d_hat
    ufb = np.empty(4)
    ucmd = np.empty(4)
    uapp = np.empty(4)
    rc = np.empty(4)
    ra = np.empty(4)
    rpl = np.empty(4)
    wpl = np.empty(4)
    upl = np.empty(4)
    dpl = np.empty(6)
    k1v = np.empty(12)
    dtrue = np.empty(6)
    tmp = np.empty(3)
    work = np.empty(64)
    w_cmd = np.empty(4)
    w_app = np.empty(4)
    dn = np.empty(12)
    tmp2 = np.empty(3)
    ework = np.empty(64)
    arrays = (sig, x, xt, wc, scales, wind, wbar, wt, par, znext, x_zero, xr, ur, xe, dh, ufb,
              ucmd, uapp, rc, ra, rpl, wpl, upl, dpl, k1v, dtrue, tmp, work, w_cmd, w_app, dn,
              tmp2, ework)  # fmt: skip
    return run_steps(k0, k1, breaks, coeffs, mpc_flag, data, world, state, log, pw, arrays)


def loop_data(
    scenario: Scenario,
    inner: InnerController,
    force: FloatArray,
    torque: FloatArray,
    world: World,
) -> tuple[LoopData, LoopState]:
    """The kernel's inputs for a scenario and a built inner controller (state not yet reset)."""
    rigid = scenario.plant.model == "rigid-body"
    x0 = scenario.initial_state()
    s = from_flat_state(x0) if rigid else x0.copy()
    try:
        law = law_arrays(inner)  # the law's kind and arrays, read-only, as the Controller's
    except TypeError:  # pragma: no cover - a new controller must get a compiled law
        raise TypeError(f"no compiled law for {type(inner).__name__}; use engine='numpy'") from None
    # the estimate a law starts from: none yet (0) for CHADC's observer; the baseline has none
    d_hat = np.zeros(6) if isinstance(inner, CompositeController) else np.full(6, np.nan)
    data = LoopData(
        dt=float(scenario.dt),
        rigid=rigid,
        law=law.law,
        cp=constant(scenario.vehicle.packed),
        pp=constant(scenario.plant_params().packed),
        K=law.K,
        L=law.L,
        Phi=law.Phi,
        Gamma=law.Gamma,
        envelope=law.envelope,
        S=law.S,
        pv=law.pv,
        E=law.E,
        Gamma_d=law.Gamma_d,
        force=constant(force),
        torque=constant(torque),
        diverged_m=DIVERGED_TRACKING_M,
        diverged_tilt=DIVERGED_TILT_RAD,
    )
    state = LoopState(
        s=s,
        xi=np.zeros(6),
        integral=np.zeros(4),
        d_hat=d_hat,
        omega=hover_rotor_speeds(scenario.vehicle),
        z=world.turbulence[0].copy() if world.turbulent else np.zeros(5),
    )
    return data, state


_warm = False


def warm_up() -> None:
    """Load the kernel from numba's cache (or compile it) with a zero-step call per plant kind."""
    global _warm
    if _warm:
        return
    for rigid in (True, False):
        z = lambda *shape: constant(np.zeros(shape))  # noqa: E731 - as loop_data's
        data = LoopData(
            1e-3, rigid, LAW_CHADC, z(38), z(38), z(4, 12), z(6, 12), z(6, 6), z(6, 16),
            False, z(2, 2), z(16), z(4), z(6, 3), z(1, 3), z(1, 3), 1.0, 1.0,
        )  # fmt: skip
        state = LoopState(*(np.zeros(n) for n in (12, 6, 4, 6, 4, 5)))
        run_segment(0, 0, np.array([0.0, 1.0]), np.zeros((1, 8, 4)), 0, data, empty_world(1),
                    state, StepLog.empty(1), plant_work())  # fmt: skip
    _warm = True


def run_numba(
    scenario: Scenario,
    mpc: FlatnessMPC,
    inner: InnerController,
    force: FloatArray,
    torque: FloatArray,
    log: StepLog,
    progress: Callable[[int], None] | None,
    world: World,
) -> tuple[SimStatus, str, int]:
    """The closed loop with the compiled inner loop; same contract as the numpy engine."""
    params = scenario.vehicle
    data, state = loop_data(scenario, inner, force, torque, world)
    pw = plant_work()
    x_meas = np.empty(12)
    dt, n_steps, per_replan = scenario.dt, scenario.n_steps, scenario.steps_per_replan
    thrust = params.hover_thrust
    plans = PlanHistory()
    k = 0
    while k < n_steps:
        t = k * dt
        x_true = to_flat_state(state.s) if data.rigid else state.s.copy()
        measurement_nb(k, x_true, log, world, x_meas)
        mpc.set_disturbance(state.d_hat if k > 0 else None)
        res = mpc.step(t, x_meas, thrust)
        plan = res.plan
        plans.add(k, plan)
        if k == 0:
            x_ref = np.empty(12)
            reference_at_nb(plan.breaks, plan.coeffs, t, params.mass, params.gravity,
                            np.empty((4, 5)), x_ref, np.empty(4))  # fmt: skip
            inner.reset(x_meas if np.isfinite(x_meas).all() else x_ref, x_ref)
            if isinstance(inner, CompositeController):
                state.xi[:] = inner.observer.xi
        k_end = min(k + per_replan, n_steps)
        status, k = run_segment(
            k, k_end, np.ascontiguousarray(plan.breaks), np.ascontiguousarray(plan.coeffs),
            res.step_flags, data, world, state, log, pw,
        )  # fmt: skip
        thrust = float(log.u_applied[k - 1, 0])
        if status == STATUS_NON_FINITE:
            return SimStatus.NON_FINITE, f"state became non-finite at t = {k * dt:.3f} s", k
        if status == STATUS_DIVERGED:
            verdict, message = divergence_verdict(
                log, k, dt, plans, params, scenario.plant_params(), world, compiled=True
            )
            return verdict, message, k
        if progress is not None:
            progress(k)
    if isinstance(inner, CompositeController):
        inner.observer.xi[:] = state.xi
    elif isinstance(inner, IntegralHinfController):
        inner.integral[:] = state.integral
    return SimStatus.COMPLETED, "completed", n_steps
