"""What both engines start from: gains, the inner controller, the plant, the run's limits."""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numpy as np

from cadc._numba import twin
from cadc._typing import BoolArray, FloatArray, IntArray
from cadc.flags import FLAG_SATURATED
from cadc.flat.plan import Plan, reference_at, reference_at_nb
from cadc.indices import ATT, PHI, POS, THETA, VEL

# the inner controller's construction lives with the inner loop (cadc.Controller shares it)
from cadc.inner.build import build_inner_controller as build_inner_controller
from cadc.inner.build import resolve_gains as resolve_gains
from cadc.models.actuators import (
    pseudo_to_wrench,
    pseudo_to_wrench_nb,
    rotor_speeds_squared,
    rotor_speeds_squared_nb,
    wrench_from_rotors,
    wrench_from_rotors_nb,
)
from cadc.models.drag import DragModel, rotor_positions
from cadc.models.motors import thrust_scales_at, thrust_scales_at_nb
from cadc.models.nominal import nominal_dynamics, nominal_dynamics_nb
from cadc.models.plants import NominalPlant, Plant, RigidBodyPlant
from cadc.models.rotation import rotation_matrix, rotation_matrix_nb
from cadc.params import P_GRAVITY, P_MASS, QuadrotorParams
from cadc.scenario import Scenario
from cadc.sim.result import SimStatus, StepLog
from cadc.world import draw_world

#: [m] the run is declared diverged when the vehicle is this far from the plan
DIVERGED_TRACKING_M = 25.0
#: [rad] ... or when roll or pitch pass this angle (eq. 6 and Psi are meaningless beyond)
DIVERGED_TILT_RAD = float(np.radians(85.0))


def build_plant(scenario: Scenario, drag: DragModel | None = None) -> Plant:
    """The numpy engine's plant, with ``drag`` (``[plant.drag]`` as arrays) if any."""
    params = scenario.plant_params()
    x0 = scenario.initial_state()
    if scenario.plant.model == "rigid-body":
        return RigidBodyPlant(params, x0, drag)
    return NominalPlant(params, x0, drag)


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


class World(NamedTuple):
    """What the real world adds to the plant side of the loop (docs/real-world.md), as arrays for
    both
    engines; every random number is drawn here, before the flight (:func:`cadc.world.draw_world`).

    ``sensing``: the controllers see :func:`~cadc.models.sensors.sensor_reading` (noise (n, 12),
    bias (12,), dropped (n,), channel faults (n, 12), delay) instead of the true state.
    ``motors``: first-order rotor speeds (tau, min/max speed) and per-rotor thrust scales (base
    (4,), rotor faults). ``windy``: mean wind at 20 ft (3,) with shear, Dryden turbulence (w20,
    airspeed floor, white noise (n + 1, 5)). ``drag_on``: the plant's drag. Absent tables give
    ``False`` flags and the loop flies exactly as without them.
    """

    sensing: bool
    noise: FloatArray
    bias: FloatArray
    dropped: BoolArray
    faults: FloatArray
    delay: int
    motors: bool
    tau: float
    min_speed: float
    max_speed: float
    base_scale: FloatArray
    fault_rotor: IntArray
    fault_at: FloatArray
    fault_scale: FloatArray
    windy: bool
    mean20: FloatArray
    shear: bool
    w20: float
    min_airspeed: float
    turbulent: bool
    turbulence: FloatArray
    drag_on: bool
    drag: DragModel
    qp_failures: BoolArray


def build_world(scenario: Scenario) -> World:
    """The :class:`World` of a scenario: its tables as arrays and its random draws (``seed``)."""
    n = scenario.n_steps
    n_replans = -(-n // scenario.steps_per_replan)
    draws = draw_world(
        scenario.seed, n, n_replans, scenario.wind, scenario.sensors, scenario.faults
    )
    sensors, faults, wind = scenario.sensors, scenario.faults, scenario.wind
    motors, drag = scenario.plant.motors, scenario.plant.drag
    plant = scenario.plant_params()
    rotor_faults = faults.rotor_arrays() if faults is not None else (
        np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    )  # fmt: skip
    channel = draws.channel_faults
    sensing = sensors is not None or (channel is not None and faults is not None
                                      and faults.nan_probability > 0.0)  # fmt: skip
    zeros12 = np.zeros((n if sensing else 1, 12))
    return World(
        sensing=sensing,
        noise=draws.sensor_noise if draws.sensor_noise is not None else zeros12,
        bias=sensors.bias() if sensors is not None else np.zeros(12),
        dropped=(
            draws.dropped if draws.dropped is not None else np.zeros(len(zeros12), dtype=bool)
        ),
        faults=channel if channel is not None and sensing else zeros12,
        delay=sensors.delay_steps if sensors is not None else 0,
        motors=motors is not None or rotor_faults[0].size > 0,
        tau=motors.time_constant if motors is not None else 0.0,
        min_speed=motors.min_speed if motors is not None else 0.0,
        max_speed=float(
            motors.max_speed if motors is not None and motors.max_speed else plant.max_rotor_speed
        ),
        base_scale=np.asarray(motors.thrust_scale if motors is not None else (1.0,) * 4, float),
        fault_rotor=rotor_faults[0],
        fault_at=rotor_faults[1],
        fault_scale=rotor_faults[2],
        windy=wind is not None,
        mean20=np.asarray(wind.mean if wind is not None else (0.0, 0.0, 0.0), float),
        shear=wind is not None and wind.shear == "log",
        w20=wind.w20_mps if wind is not None else 0.0,
        min_airspeed=wind.min_airspeed if wind is not None else 1.0,
        turbulent=draws.turbulence is not None,
        turbulence=draws.turbulence if draws.turbulence is not None else np.zeros((1, 5)),
        drag_on=drag is not None,
        drag=DragModel(
            np.asarray(drag.parasitic if drag else (0.0,) * 3, float),
            np.asarray(drag.rotor if drag else (0.0,) * 3, float),
            rotor_positions(plant.arm_length),
        ),
        qp_failures=(
            draws.qp_failures if draws.qp_failures is not None else np.zeros(n_replans, bool)
        ),
    )


def empty_world(n_steps: int) -> World:
    """A :class:`World` with no table (the paper's ideal world), typed as :func:`build_world`'s."""
    return World(
        False, np.zeros((1, 12)), np.zeros(12), np.zeros(1, dtype=bool), np.zeros((1, 12)), 0,
        False, 0.0, 0.0, 1.0, np.ones(4), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0),
        False, np.zeros(3), False, 0.0, 1.0, False, np.zeros((1, 5)),
        False, DragModel(np.zeros(3), np.zeros(3), np.zeros((4, 3))), np.zeros(n_steps, bool),
    )  # fmt: skip


def hover_rotor_speeds(params: QuadrotorParams) -> FloatArray:
    """(4,) [rad/s] the rotor speeds that hold ``params``' vehicle in hover (motors start there)."""
    wrench = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    return np.sqrt(np.maximum(rotor_speeds_squared(wrench, params), 0.0))


#: [s] the window before a divergence in which the verdict looks at what the rotors were asked
AUTHORITY_WINDOW_S = 1.0
#: [s] the least time in that window with a required wrench outside the rotors' range that
#: makes a divergence ``beyond_authority``
AUTHORITY_MIN_INFEASIBLE_S = 0.1
#: relative slack on the rotor bounds (rounding of the mixing inverse)
_BOUND_SLACK = 1e-9


class PlanHistory:
    """The plans a flight flew, each from the step it started at (what the verdict needs to
    evaluate the plan exactly at the steps before a divergence). Keeps the latest ``keep``."""

    def __init__(self, keep: int = 64) -> None:
        self._starts: list[int] = []
        self._plans: list[Plan] = []
        self._keep = keep

    def add(self, k: int, plan: Plan) -> None:
        """``plan`` is flown from step ``k`` on."""
        self._starts.append(int(k))
        self._plans.append(plan)
        if len(self._starts) > self._keep:
            del self._starts[0], self._plans[0]

    def at(self, k: int) -> Plan | None:
        """The plan flown at step ``k`` (None when it is no longer, or not yet, held)."""
        i = bisect.bisect_right(self._starts, k) - 1
        return self._plans[i] if i >= 0 else None


class RequiredRotors(NamedTuple):
    """What following the plan against the disturbance that acted asked of the rotors, per step.

    ``required`` (n, 4): the thrust each rotor had to give, as the squared rotor speed of a
    full-strength rotor [rad^2/s^2] (``mixing^-1 [u_req, M_req]`` of the plant); ``low``,
    ``high`` (n, 4): what each rotor can give, ``scale_i [omega_min^2, omega_max^2]``;
    ``infeasible`` (n,) bool: a rotor's requirement outside its range (NaN rows: False).
    """

    required: FloatArray
    low: FloatArray
    high: FloatArray
    infeasible: BoolArray


def required_rotor_thrusts(
    log: StepLog,
    steps: IntArray,
    dt: float,
    plans: PlanHistory,
    model: QuadrotorParams,
    plant: QuadrotorParams,
    world: World,
    compiled: bool = False,
) -> RequiredRotors:
    """The rotor thrusts that following the plan exactly against the disturbance that acted
    would have needed, at the log's ``steps`` (the verdict's criterion;
    docs/guide/extra/verdicts.md). ``compiled``: each step's row by :func:`required_row_nb`
    (the compiled engine's verdict; the same numbers to rounding).

    The external force and torque that acted at step k come from the log, exactly: the true
    lumped disturbance ``d`` is the plant's acceleration minus eq. (6) of the controller's
    model with the input its actuator chain applied, so (NED, body FRD)

    - ``F_ext = m_p (xdd - g e3) + T_p R e3`` [N], with ``xdd`` = eq. (6)'s translational
      acceleration at (x, u_applied) plus ``d[0:3]`` and ``T_p`` the thrust the plant's rotors
      gave (``mixing_p (s omega^2)``, thrust scales ``s``);
    - ``M_ext = J_p (Psi (u_bar_applied + d[3:6]) + Psi_dot eta_dot) + Omega x J_p Omega - M_p``
      [N m], the plant's angular acceleration (Remark 1) less the rotors' torque ``M_p``.

    What the rotors had to give to fly the plan (its flat maps at t = k dt: acceleration
    ``a_plan``, reference state ``x_ref`` and angular acceleration ``u_bar_ref``):

    - thrust ``u_req = |m_p (a_plan - g e3) - F_ext|`` [N] (the thrust vector's length; the
      attitude is free to point it);
    - torques ``M_req = J_p (Psi_ref u_bar_ref + Psi_dot_ref eta_dot_ref) + Omega_ref x J_p
      Omega_ref - M_ext`` [N m] (Remark 1 at the plan's attitude and rates);
    - per rotor ``r = mixing_p^-1 [u_req, M_req]`` [rad^2/s^2], against the range
      ``s_i [omega_min^2, omega_max^2]`` of the plant's rotors (``[plant.motors]`` limits,
      thrust scales and rotor faults at t; ``omega_min = 0`` without motors).

    Where the rotors delivered what the chain applied (no lag, no faults, the plant as the
    model), ``F_ext = m d[0:3]`` and ``u_req = |m (a_plan - g e3 - d[0:3])|``.
    """
    steps = np.asarray(steps, dtype=np.int64)
    n = steps.size
    if compiled:
        return _required_compiled(log, steps, dt, plans, model, plant, world)
    required = np.full((n, 4), np.nan)
    low = np.zeros((n, 4))
    high = np.zeros((n, 4))
    e3 = np.array([0.0, 0.0, 1.0])
    m_p, g = plant.mass, plant.gravity
    w_min2, w_max2 = _rotor_range(world, plant)
    for i, k in enumerate(steps):
        t = float(k) * dt
        scales = (
            thrust_scales_at(t, world.base_scale, world.fault_rotor, world.fault_at,
                             world.fault_scale)
            if world.motors
            else np.ones(4)
        )  # fmt: skip
        low[i], high[i] = scales * w_min2, scales * w_max2
        plan = plans.at(int(k))
        x, u_app, d = log.x[k], log.u_applied[k], log.d_true[k]
        omega_rot = log.rotor_speed[k]
        if plan is None or not (
            np.isfinite(x).all() and np.isfinite(u_app).all() and np.isfinite(d).all()
            and np.isfinite(omega_rot).all()
        ):  # fmt: skip
            continue
        x_ref, u_ref, a_plan, _ = reference_at(plan, t, model)
        w_plant = wrench_from_rotors(scales * omega_rot**2, plant)
        R = rotation_matrix(x[ATT])
        xdd = nominal_dynamics(x, u_app, d, model)[VEL]
        f_ext = m_p * (xdd - g * e3) + w_plant[0] * (R @ e3)
        eta_dd = u_app[1:4] + d[3:6]
        m_ext = pseudo_to_wrench(x, np.concatenate([[0.0], eta_dd]), plant)[1:4] - w_plant[1:4]
        thrust = float(np.linalg.norm(m_p * (a_plan - g * e3) - f_ext))
        m_plan = pseudo_to_wrench(x_ref, u_ref, plant)[1:4]
        required[i] = rotor_speeds_squared(np.concatenate([[thrust], m_plan - m_ext]), plant)
    return _checked(required, low, high, w_max2)


def _rotor_range(world: World, plant: QuadrotorParams) -> tuple[float, float]:
    """[rad^2/s^2] the squared rotor speeds a full-strength rotor of the plant can run at."""
    if world.motors:
        return world.min_speed**2, world.max_speed**2
    return 0.0, plant.max_rotor_speed**2


def _checked(
    required: FloatArray, low: FloatArray, high: FloatArray, w_max2: float
) -> RequiredRotors:
    """The rows with ``infeasible``: a finite row with a rotor outside its range."""
    slack = _BOUND_SLACK * w_max2
    with np.errstate(invalid="ignore"):
        outside = (required < low - slack) | (required > high + slack)
    infeasible = np.any(outside, axis=1) & np.isfinite(required).all(axis=1)
    return RequiredRotors(required, low, high, infeasible)


def _bounds(world: World, plant: QuadrotorParams, t: float, scales: FloatArray) -> None:
    """The plant's rotors' thrust scales at ``t`` into ``scales`` (4,)."""
    if world.motors:
        thrust_scales_at_nb(
            t, world.base_scale, world.fault_rotor, world.fault_at, world.fault_scale, scales
        )
    else:
        scales[:] = 1.0


def _required_compiled(
    log: StepLog,
    steps: IntArray,
    dt: float,
    plans: PlanHistory,
    model: QuadrotorParams,
    plant: QuadrotorParams,
    world: World,
) -> RequiredRotors:
    """:func:`required_rotor_thrusts` with each step's row from :func:`required_row_nb`."""
    n = steps.size
    required = np.full((n, 4), np.nan)
    low, high = np.zeros((n, 4)), np.zeros((n, 4))
    w_min2, w_max2 = _rotor_range(world, plant)
    cm, cp = model.packed, plant.packed
    scales, work = np.ones(4), np.empty(64)
    sig, x_ref, u_ref, R = np.empty((4, 5)), np.empty(12), np.empty(4), np.empty((3, 3))
    for i, k in enumerate(steps):
        t = float(k) * dt
        _bounds(world, plant, t, scales)
        low[i], high[i] = scales * w_min2, scales * w_max2
        plan = plans.at(int(k))
        if plan is None:
            continue
        required_row_nb(
            log.x[k], log.u_applied[k], log.d_true[k], log.rotor_speed[k], scales,
            plan.breaks, plan.coeffs, t, cm, cp, required[i], sig, x_ref, u_ref, R, work,
        )  # fmt: skip
    return _checked(required, low, high, w_max2)


@twin
def _finite_nb(v):  # pragma: no cover - compiled
    for i in range(v.size):
        if not math.isfinite(v[i]):
            return False
    return True


@twin
def required_row_nb(
    x, u_app, d, omega_rot, scales, breaks, coeffs, t, cm, cp, out, sig, x_ref, u_ref, R, work
):  # pragma: no cover - compiled
    """One row of :func:`required_rotor_thrusts` into ``out`` (4,) [rad^2/s^2]: the plan
    (``breaks``, ``coeffs``) at ``t`` against the disturbance of the logged step (state ``x``,
    applied input ``u_app``, lumped disturbance ``d``, rotor speeds ``omega_rot``, thrust
    ``scales``); ``cm``, ``cp``: the model's and the plant's packed parameters. Leaves ``out``
    as it is (NaN) where the logged step is not finite. ``R`` (3, 3), ``work`` (64,)."""
    if not (_finite_nb(x) and _finite_nb(u_app) and _finite_nb(d) and _finite_nb(omega_rot)):
        return
    m, g, m_p = cm[P_MASS], cm[P_GRAVITY], cp[P_MASS]
    reference_at_nb(breaks, coeffs, t, m, g, sig, x_ref, u_ref)
    rot, w_plant, w, v4 = work[0:4], work[4:8], work[8:12], work[12:16]
    xdd, tmp = work[16:28], work[28:31]
    for i in range(4):
        rot[i] = scales[i] * omega_rot[i] ** 2
    wrench_from_rotors_nb(rot, cp, w_plant)
    rotation_matrix_nb(x[PHI], x[THETA], x[8], R)
    nominal_dynamics_nb(x, u_app, d, m, g, xdd)
    # F_ext = m_p (xdd - g e3) + T_p R e3; the thrust u_req = |m_p (a_plan - g e3) - F_ext|
    f0 = m_p * (xdd[3] - 0.0) + w_plant[0] * R[0, 2]
    f1 = m_p * (xdd[4] - 0.0) + w_plant[0] * R[1, 2]
    f2 = m_p * (xdd[5] - g) + w_plant[0] * R[2, 2]
    r0 = m_p * (sig[0, 2] - 0.0) - f0
    r1 = m_p * (sig[1, 2] - 0.0) - f1
    r2 = m_p * (sig[2, 2] - g) - f2
    thrust = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    v4[0] = 0.0
    for i in range(3):
        v4[1 + i] = u_app[1 + i] + d[3 + i]
    pseudo_to_wrench_nb(x, v4, cp, w, tmp)  # the plant's torque from the motion, less M_p
    e0, e1, e2 = w[1] - w_plant[1], w[2] - w_plant[2], w[3] - w_plant[3]
    pseudo_to_wrench_nb(x_ref, u_ref, cp, w, tmp)  # what the plan's attitude needs
    v4[0], v4[1], v4[2], v4[3] = thrust, w[1] - e0, w[2] - e1, w[3] - e2
    rotor_speeds_squared_nb(v4, cp, out)


def divergence_verdict(
    log: StepLog,
    k_end: int,
    dt: float,
    plans: PlanHistory,
    model: QuadrotorParams,
    plant: QuadrotorParams,
    world: World,
    compiled: bool = False,
) -> tuple[SimStatus, str]:
    """The status and message of a run that diverged at step ``k_end`` (its last row k_end-1).

    ``beyond_authority`` only where the simulator shows that the rotors could not have
    followed the plan: in the :data:`AUTHORITY_WINDOW_S` before the divergence, the rotor
    thrusts that following it against the disturbance that acted needed
    (:func:`required_rotor_thrusts`) lay outside what the plant's rotors can give for at least
    :data:`AUTHORITY_MIN_INFEASIBLE_S` in all (``compiled``: rows by :func:`required_row_nb`).
    Otherwise ``diverged``: the rotors could have
    followed, and the message says what the controller did (the tilt it reached, how often its
    rotors saturated, the axis along which the error grew).
    """
    last = max(k_end - 1, 0)
    k0 = max(k_end - max(round(AUTHORITY_WINDOW_S / dt), 1), 0)
    steps = np.arange(k0, k_end)
    req = required_rotor_thrusts(log, steps, dt, plans, model, plant, world, compiled)
    infeasible_s = float(np.count_nonzero(req.infeasible)) * dt
    window_s = (k_end - k0) * dt
    saturated = float(np.count_nonzero(log.flags[k0:k_end] & FLAG_SATURATED)) / max(steps.size, 1)
    x = log.x[last]
    err = x[POS] - log.x_ref[last, POS]
    size = float(np.linalg.norm(err))
    axis = "xyz"[int(np.argmax(np.abs(err)))] if np.isfinite(err).all() else "?"
    t_end = k_end * dt
    did = (
        f"tracking error {size:.1f} m, mostly along {axis}; roll "
        f"{np.degrees(x[PHI]):.0f} deg, pitch {np.degrees(x[THETA]):.0f} deg; rotors saturated "
        f"in {100.0 * saturated:.0f}% of the last {window_s:.1f} s"
    )
    # (at least one step: with a step over twice the threshold, none would pass it)
    if req.infeasible.any() and infeasible_s >= AUTHORITY_MIN_INFEASIBLE_S - 0.5 * dt:
        i = int(np.flatnonzero(req.infeasible)[-1])
        r, lo, hi = req.required[i], req.low[i], req.high[i]
        rotor = int(np.argmax(np.maximum(lo - r, r - hi)))
        full = world.max_speed**2 if world.motors else plant.max_rotor_speed**2
        ratio = r / full  # of a full-strength rotor's maximum (a fault lowers what it can)
        return SimStatus.BEYOND_AUTHORITY, (
            f"beyond authority at t = {t_end:.3f} s: following the plan against the "
            f"disturbance that acted needed rotor thrusts outside what the rotors can give for "
            f"{infeasible_s:.2f} s of the last {window_s:.1f} s (at t = {steps[i] * dt:.3f} s "
            f"rotor {rotor + 1} had to give {100.0 * ratio[rotor]:.1f}% of a full rotor's "
            f"maximum thrust, it could give {100.0 * lo[rotor] / full:.1f}-"
            f"{100.0 * hi[rotor] / full:.1f}%); "
            f"{did}"
        )
    where = (
        "the required rotor thrusts stayed within the rotors' range"
        if infeasible_s == 0.0
        else f"the required rotor thrusts left the rotors' range for only {infeasible_s:.3f} s"
    )
    return SimStatus.DIVERGED, (
        f"diverged at t = {t_end:.3f} s although the rotors could have followed the plan "
        f"({where} in the last {window_s:.1f} s): {did}"
    )
