"""The divergence verdict: ``beyond_authority`` only where the rotors could not have followed
the plan against the disturbance that acted (cadc.sim.setup.divergence_verdict)."""

from __future__ import annotations

import numpy as np
import pytest

from cadc import QuadrotorParams
from cadc.flags import FLAG_SATURATED
from cadc.flat.plan import Plan
from cadc.indices import POS
from cadc.models.actuators import rotor_speeds_squared, wrench_from_rotors
from cadc.models.rotation import rotation_matrix
from cadc.scenario import Scenario, load_scenario
from cadc.sim import simulate
from cadc.sim.result import SimStatus, StepLog
from cadc.sim.setup import (
    AUTHORITY_MIN_INFEASIBLE_S,
    PlanHistory,
    build_world,
    divergence_verdict,
    empty_world,
    hover_rotor_speeds,
    required_rotor_thrusts,
)

P = QuadrotorParams()
DT = 1e-3
E3 = np.array([0.0, 0.0, 1.0])


def _hold(z=-5.0):
    plans = PlanHistory()
    plans.add(0, Plan.hold(0.0, 6.0, np.array([0.0, 0.0, z]), 0.0))
    return plans


def _hover_log(n, d_true=None, drift=0.0, saturated=True):
    """A flight held at hover by rotors at their hover speeds, with a lumped disturbance
    ``d_true`` (6,) and the position drifting off the plan by ``drift`` m/s."""
    log = StepLog.empty(n, sensing=False)
    t = np.arange(n) * DT
    log.x[:] = 0.0
    log.x[:, 2] = -5.0
    log.x[:, 0] = drift * t
    log.x_ref[:] = 0.0
    log.x_ref[:, 2] = -5.0
    log.u_applied[:] = [P.hover_thrust, 0.0, 0.0, 0.0]
    log.u_cmd[:] = log.u_applied
    log.d_true[:] = 0.0 if d_true is None else d_true
    log.rotor_speed[:] = hover_rotor_speeds(P)
    log.flags[:] = FLAG_SATURATED if saturated else 0
    return log


def _old_rule(log, k_end, dt):
    """The verdict cadc gave before: rotors saturated in half of the last 0.2 s while the
    tracking error grew (saturation alone, whether or not the rotors could have followed)."""
    k0 = max(k_end - round(0.2 / dt), 0)
    sat = np.count_nonzero(log.flags[k0:k_end] & FLAG_SATURATED) / (k_end - k0)
    size = np.linalg.norm(log.x[k0:k_end, POS] - log.x_ref[k0:k_end, POS], axis=1)
    return sat >= 0.5 and size[-1] > size[0]


def test_required_thrusts_at_hover_are_the_hover_rotor_speeds():
    log = _hover_log(100)
    req = required_rotor_thrusts(log, np.arange(100), DT, _hold(), P, P, empty_world(100))
    expected = rotor_speeds_squared(np.array([P.hover_thrust, 0.0, 0.0, 0.0]), P)
    np.testing.assert_allclose(req.required, np.tile(expected, (100, 1)), rtol=1e-12)
    assert not req.infeasible.any()
    np.testing.assert_allclose(req.high, P.max_rotor_speed**2)


def test_saturation_while_the_error_grows_is_not_beyond_authority_when_rotors_could_follow():
    """A flight whose rotors saturated all along while it drifted away (the old rule's
    beyond_authority) but with no disturbance: the rotors could have held the plan."""
    n = 1500
    log = _hover_log(n, drift=20.0)
    assert _old_rule(log, n, DT)
    status, message = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert status is SimStatus.DIVERGED
    assert "could have followed" in message and "stayed within the rotors' range" in message
    assert "saturated in 100%" in message and "mostly along x" in message


def test_a_disturbance_beyond_the_thrust_is_beyond_authority():
    """A lateral 40 m/s^2 needs sqrt(g^2 + 40^2) m = 20.6 N: more than the 17.3 N of the
    rotors."""
    n = 1500
    d = np.array([40.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    log = _hover_log(n, d_true=d, drift=20.0)
    req = required_rotor_thrusts(log, np.arange(n), DT, _hold(), P, P, empty_world(n))
    need = P.mass * np.hypot(P.gravity, 40.0)
    assert need > P.max_thrust
    np.testing.assert_allclose(wrench_from_rotors(req.required[0], P)[0], need, rtol=1e-12)
    assert req.infeasible.all()
    status, message = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert status is SimStatus.BEYOND_AUTHORITY
    assert "beyond authority" in message and "rotor" in message


def test_a_short_excursion_beyond_the_rotors_is_not_enough():
    n = 1500
    log = _hover_log(n, drift=20.0)
    short = round(0.5 * AUTHORITY_MIN_INFEASIBLE_S / DT)
    log.d_true[n - 300 : n - 300 + short, 0] = 40.0
    status, message = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert status is SimStatus.DIVERGED and "for only 0.050 s" in message
    log.d_true[n - 300 : n - 300 + 2 * short, 0] = 40.0
    assert divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))[0] is (
        SimStatus.BEYOND_AUTHORITY
    )


def test_a_yaw_torque_beyond_the_rotors_is_beyond_authority():
    """The rotors' yaw torque is at most 2 k_m omega_max^2 = 0.43 N m at hover thrust's
    balance; a 100 rad/s^2 yaw disturbance on J_z = 9e-3 needs 0.9 N m."""
    n = 1500
    log = _hover_log(n, d_true=np.array([0, 0, 0, 0, 0, 100.0]))
    status, _ = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert status is SimStatus.BEYOND_AUTHORITY
    log.d_true[:, 5] = 10.0  # 0.09 N m: within what the rotors give
    assert divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))[0] is SimStatus.DIVERGED


@pytest.mark.parametrize("motors", [False, True])
def test_the_external_force_and_torque_are_recovered_exactly_from_a_flight(motors):
    """On a simulated flight (rigid body, body-frame step force and torque), the required
    wrench against a hold plan is ``|-m g e3 - R F|`` and ``-M``: what the disturbance was,
    with lagging motors of unequal thrust too (their shortfall is the rotors', not in it)."""
    raw = load_scenario("paper-square").model_dump()
    raw["duration"] = 2.5
    if motors:
        raw["plant"]["motors"] = {"time_constant": 0.03, "thrust_scale": [0.9, 1.0, 1.05, 1.1]}
    sc = Scenario.model_validate(raw)
    r = simulate(sc, engine="numpy")
    log = StepLog(r.x, r.x_ref, r.u_cmd, r.u_applied, r.d_true, r.d_hat, r.ref_accel, r.flags,
                  r.wind, r.x_meas, r.rotor_speeds)  # fmt: skip
    steps = np.arange(1200, 2400, 37)  # the first step disturbance acts from 1 s
    world = build_world(sc)
    req = required_rotor_thrusts(log, steps, sc.dt, _hold(0.0), sc.vehicle, sc.plant_params(),
                                 world)  # fmt: skip
    F, M = np.array([1.0, 1.0, 1.0]), np.array([0.1, -0.1, 0.1])
    for i, k in enumerate(steps):
        R = rotation_matrix(r.x[k, 6:9])
        w = wrench_from_rotors(req.required[i], sc.plant_params())
        need = np.linalg.norm(-P.mass * P.gravity * E3 - R @ F)
        assert w[0] == pytest.approx(need, rel=1e-9)
        np.testing.assert_allclose(w[1:4], -M, rtol=1e-8, atol=1e-10)


def test_a_dead_rotor_is_beyond_authority_with_its_number():
    """From 1 s on rotor 2 gives nothing: no allocation of three rotors holds yaw at hover."""
    raw = load_scenario("paper-step20").model_dump()
    raw["duration"] = 6.0
    raw["faults"] = {"rotor": [{"rotor": 2, "at": 1.0, "thrust_scale": 0.0}]}
    r = simulate(Scenario.model_validate(raw))
    assert r.status is SimStatus.BEYOND_AUTHORITY, r.message
    assert "rotor 2" in r.message


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_an_unstable_law_diverges_although_the_rotors_could_follow(engine):
    """An SE(3) attitude loop with next to no rate damping oscillates until the rotors
    saturate and the vehicle tumbles: the rotors could have held hover, so it is diverged."""
    raw = load_scenario("paper-step20").model_dump()
    raw.update(duration=6.0, disturbances=[])
    raw["inner"] = {"controller": "se3", "se3": {"kR": [3000.0, 3000.0, 300.0],
                                                 "kOmega": [0.5, 0.5, 10.0]}}  # fmt: skip
    r = simulate(Scenario.model_validate(raw), engine=engine)
    assert r.status is SimStatus.DIVERGED, r.message
    assert "could have followed" in r.message and "roll" in r.message
    log = StepLog(r.x, r.x_ref, r.u_cmd, r.u_applied, r.d_true, r.d_hat, r.ref_accel, r.flags,
                  r.wind, r.x_meas, r.rotor_speeds)  # fmt: skip
    assert _old_rule(log, len(r.t), 1e-3)  # which called it beyond authority


def test_the_compiled_rows_are_the_python_rows():
    """required_row_nb, the compiled engine's verdict, against required_rotor_thrusts' numpy
    rows: a real flight with lagging unequal motors and a rotor fault, against two plans (a
    plan the MPC made and a hold plan), steps before and after the fault, and a NaN step."""
    raw = load_scenario("windy-square").model_dump()
    raw["duration"] = 2.5
    raw["faults"] = {"rotor": [{"rotor": 3, "at": 1.2, "thrust_scale": 0.6}]}
    raw["plant"]["mass"] = 1.15 * raw["vehicle"]["mass"]  # the model and the plant apart
    raw["plant"]["inertia"] = [0.9 * j for j in raw["vehicle"]["inertia"]]
    sc = Scenario.model_validate(raw)
    r = simulate(sc, engine="numpy")
    log = StepLog(r.x.copy(), r.x_ref, r.u_cmd, r.u_applied, r.d_true, r.d_hat, r.ref_accel,
                  r.flags, r.wind, r.x_meas, r.rotor_speeds)  # fmt: skip
    log.x[1501, 4] = np.nan  # one of the steps below
    from cadc.outer.mpc import FlatnessMPC

    plans = _hold(-1.0)
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    plans.add(1000, mpc.step(1.0, r.x[1000], sc.vehicle.hover_thrust).plan)
    steps = np.arange(500, 2400, 7)
    world = build_world(sc)
    args = (log, steps, sc.dt, plans, sc.vehicle, sc.plant_params(), world)
    py, nb = required_rotor_thrusts(*args), required_rotor_thrusts(*args, compiled=True)
    np.testing.assert_allclose(nb.required, py.required, rtol=1e-12, atol=1e-6)
    np.testing.assert_array_equal(np.isnan(nb.required), np.isnan(py.required))
    assert np.isnan(py.required).any() and np.isfinite(py.required).any()
    np.testing.assert_array_equal(nb.low, py.low)
    np.testing.assert_array_equal(nb.high, py.high)
    np.testing.assert_array_equal(nb.infeasible, py.infeasible)
    assert py.high[0].sum() > py.high[-1].sum()  # the fault is in the bounds
