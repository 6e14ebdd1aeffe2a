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


# -- the verdict's wiring, word for word ----------------------------------------------------------


def _message(log, k_end, dt, plans, world, beyond):
    """The verdict's message rebuilt from its parts: the window of the last second (at least one
    step, at most the flight), the required rows of those steps, the saturation flags, the last
    row's error and attitude."""
    from cadc.sim.setup import AUTHORITY_WINDOW_S

    k0 = max(k_end - max(round(AUTHORITY_WINDOW_S / dt), 1), 0)
    steps = np.arange(k0, k_end)
    req = required_rotor_thrusts(log, steps, dt, plans, P, P, world)
    sat = np.count_nonzero(log.flags[k0:k_end] & FLAG_SATURATED) / len(steps)
    x = log.x[k_end - 1]
    err = x[POS] - log.x_ref[k_end - 1, POS]
    axis = "xyz"[int(np.argmax(np.abs(err)))] if np.isfinite(err).all() else "?"
    window = (k_end - k0) * dt
    did = (
        f"tracking error {np.linalg.norm(err):.1f} m, mostly along {axis}; roll "
        f"{np.degrees(x[6]):.0f} deg, pitch {np.degrees(x[7]):.0f} deg; rotors saturated in "
        f"{100 * sat:.0f}% of the last {window:.1f} s"
    )
    bad = np.flatnonzero(req.infeasible)
    infeasible = len(bad) * dt
    if not beyond:
        where = (
            "the required rotor thrusts stayed within the rotors' range"
            if not len(bad)
            else f"the required rotor thrusts left the rotors' range for only {infeasible:.3f} s"
        )
        return (
            f"diverged at t = {k_end * dt:.3f} s although the rotors could have followed the "
            f"plan ({where} in the last {window:.1f} s): {did}"
        )
    i = bad[-1]
    r, lo, hi = req.required[i], req.low[i], req.high[i]
    rotor = int(np.argmax(np.maximum(lo - r, r - hi)))
    full = P.max_rotor_speed**2
    return (
        f"beyond authority at t = {k_end * dt:.3f} s: following the plan against the disturbance "
        f"that acted needed rotor thrusts outside what the rotors can give for {infeasible:.2f} s "
        f"of the last {window:.1f} s (at t = {steps[i] * dt:.3f} s rotor {rotor + 1} had to give "
        f"{100 * r[rotor] / full:.1f}% of a full rotor's maximum thrust, it could give "
        f"{100 * lo[rotor] / full:.1f}-{100 * hi[rotor] / full:.1f}%); {did}"
    )


def _tilted_log(n, last=None):
    """A hover log of ``n`` rows whose row ``last`` (default the last) is off along y by 2.5 m,
    rolled 10 and pitched -20 deg, and the row before it off along x; a third of the steps
    saturated."""
    last = n - 1 if last is None else last
    log = _hover_log(n, saturated=False)
    log.flags[::3] = FLAG_SATURATED
    log.x[last - 1, 0] = 9.0
    log.x[last, 1], log.x[last, 6], log.x[last, 7] = -2.5, np.radians(10), np.radians(-20)
    return log


def test_a_diverged_verdict_word_for_word_and_its_window():
    n = 1500
    log = _tilted_log(n + 5, last=n - 1)  # rows past k_end are never read
    log.x[n:, 0] = 50.0
    log.d_true[n - 50 : n, 0] = 40.0  # 50 steps beyond the rotors: 0.050 s, too short
    got = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n + 5))
    assert got == (SimStatus.DIVERGED, _message(log, n, DT, _hold(), empty_world(n), False))
    assert "for only 0.050 s in the last 1.0 s" in got[1]
    assert "tracking error 2.5 m, mostly along y; roll 10 deg, pitch -20 deg" in got[1]
    assert "saturated in 33% of the last 1.0 s" in got[1]
    assert got[1].startswith("diverged at t = 1.500 s although")
    log.d_true[:] = 0.0
    clean = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))[1]
    assert "(the required rotor thrusts stayed within the rotors' range in the last 1.0 s)" in (
        clean
    )
    # a flight shorter than the window: all of it (from step 0, which is saturated)
    short = divergence_verdict(log, 7, 0.1, _hold(), P, P, empty_world(7))[1]
    assert short == _message(log, 7, 0.1, _hold(), empty_world(7), False)
    assert "saturated in 43% of the last 0.7 s" in short  # steps 0, 3, 6 of 0-6
    # a step as long as the window: one step
    one = divergence_verdict(log, 4, 1.0, _hold(), P, P, empty_world(4))[1]
    assert one.endswith("saturated in 100% of the last 1.0 s") and "t = 4.000 s" in one  # step 3
    # one step flown: its row, not the next
    assert (
        "tracking error 0.0 m, mostly along x; roll 0 deg"
        in (divergence_verdict(log, 1, DT, _hold(), P, P, empty_world(n))[1])
    )
    log.x[1, 2] = 7.0
    assert (
        "tracking error 0.0 m" in divergence_verdict(log, 1, DT, _hold(), P, P, empty_world(n))[1]
    )
    # a NaN error: no axis
    log.x[n - 1, 1] = np.nan
    assert "mostly along ?" in divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))[1]


def test_a_beyond_authority_verdict_word_for_word_and_its_threshold():
    n = 1500
    log = _tilted_log(n)
    steps_needed = round(AUTHORITY_MIN_INFEASIBLE_S / DT)  # 100 steps of 1 ms: 0.1 s
    log.d_true[n - 400 : n - 400 + steps_needed, 0] = 40.0
    got = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert got == (SimStatus.BEYOND_AUTHORITY, _message(log, n, DT, _hold(), empty_world(n), True))
    assert "for 0.10 s of the last 1.0 s (at t = 1.199 s rotor " in got[1]
    assert "it could give 0.0-100.0%); tracking error 2.5 m, mostly along y" in got[1]
    log.d_true[n - 400, 0] = 0.0  # one step short of 0.1 s
    status, message = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert status is SimStatus.DIVERGED and "for only 0.099 s" in message
    # the largest excess names the rotor: the lateral force needs rotors 1 and 2 beyond their top
    log.d_true[n - 400, 0] = 40.0
    log.d_true[n - 400 : n - 400 + steps_needed, 3] = -300.0  # and a roll torque: one rotor more
    got = divergence_verdict(log, n, DT, _hold(), P, P, empty_world(n))
    assert got == (SimStatus.BEYOND_AUTHORITY, _message(log, n, DT, _hold(), empty_world(n), True))


def test_a_coarse_step_with_no_row_beyond_the_rotors_is_diverged():
    # a step longer than twice the 0.1 s threshold: no infeasible step must stay "diverged"
    log = _tilted_log(12)
    status, message = divergence_verdict(log, 12, 0.25, _hold(), P, P, empty_world(12))
    assert status is SimStatus.DIVERGED and "stayed within the rotors' range" in message
    log.d_true[11, 0] = 40.0  # one step of 0.25 s beyond them is enough
    assert divergence_verdict(log, 12, 0.25, _hold(), P, P, empty_world(12))[0] is (
        SimStatus.BEYOND_AUTHORITY
    )


@pytest.mark.parametrize("compiled", [None, False, True])
def test_the_verdict_takes_its_rows_compiled_or_not_as_asked(monkeypatch, compiled):
    import cadc.sim.setup as setup

    seen = []
    real = setup.required_rotor_thrusts

    def spy(log, steps, dt, plans, model, plant, world, compiled=False):
        seen.append((steps.copy(), compiled))
        return real(log, steps, dt, plans, model, plant, world, compiled)

    monkeypatch.setattr(setup, "required_rotor_thrusts", spy)
    log = _hover_log(1500)
    kw = {} if compiled is None else {"compiled": compiled}
    divergence_verdict(log, 1500, DT, _hold(), P, P, empty_world(1500), **kw)
    ((steps, used),) = seen
    assert used is bool(compiled) and type(used) is bool
    np.testing.assert_array_equal(steps, np.arange(500, 1500))


def test_with_motors_the_message_counts_in_the_motors_full_speed():
    # motors between 400 and 1000 rad/s, below the model's 1200: what a rotor could give is
    # 16.0-100.0 % of a full motor's thrust, and what it had to give is counted in it too
    raw = load_scenario("windy-square").model_dump()
    raw["plant"]["motors"] = {"time_constant": 0.03, "min_speed": 400.0, "max_speed": 1000.0}
    world = build_world(Scenario.model_validate(raw))
    assert world.motors and world.max_speed == 1000.0 != P.max_rotor_speed
    n = 1500
    log = _hover_log(n, d_true=np.array([40.0, 0, 0, 0, 0, 0]))
    status, message = divergence_verdict(log, n, DT, _hold(), P, P, world)
    req = required_rotor_thrusts(log, np.arange(500, n), DT, _hold(), P, P, world)
    r = req.required[-1]
    rotor = int(np.argmax(np.maximum(req.low[-1] - r, r - req.high[-1])))
    assert status is SimStatus.BEYOND_AUTHORITY
    assert (
        f"for 1.00 s of the last 1.0 s (at t = 1.499 s rotor {rotor + 1} had to give "
        f"{100 * r[rotor] / 1000.0**2:.1f}% of a full rotor's maximum thrust, it could give "
        "16.0-100.0%)"
    ) in message


def test_the_plan_history_holds_the_latest_64_plans_each_from_its_step():
    made = [Plan.hold(0.0, 6.0, np.array([0.0, 0.0, -float(k)]), 0.0) for k in range(65)]
    plans = PlanHistory()
    assert plans.at(0) is None
    for k, p in enumerate(made[:64]):
        plans.add(10 * k + 10, p)
    assert plans.at(9) is None  # before the first plan's step: none (not the latest)
    assert plans.at(10) is made[0] and plans.at(19) is made[0] and plans.at(20) is made[1]
    assert plans.at(10**6) is made[63]
    plans.add(660, made[64])  # the 65th: the first is dropped, the others stay with their steps
    assert plans.at(10) is None and plans.at(655) is made[63] and plans.at(660) is made[64]
    assert all(plans.at(10 * k + 15) is made[k] for k in range(1, 64))
    two = PlanHistory(keep=2)
    for k in range(3):
        two.add(k, made[k])
    assert two.at(0) is None and two.at(1) is made[1] and two.at(2) is made[2]


@pytest.mark.parametrize("compiled", [False, True])
def test_steps_before_the_first_plan_have_no_row_and_the_range_is_the_full_rotor_s(compiled):
    n = 10
    log = _hover_log(n)
    plans = PlanHistory()
    plans.add(5, Plan.hold(0.0, 6.0, np.array([0.0, 0.0, -5.0]), 0.0))
    req = required_rotor_thrusts(
        log, np.arange(n, dtype=float), DT, plans, P, P, empty_world(n), compiled
    )  # (whole steps as floats: the same steps)
    assert np.isnan(req.required[:5]).all() and not req.infeasible.any()
    hover = rotor_speeds_squared(np.array([P.hover_thrust, 0.0, 0.0, 0.0]), P)
    np.testing.assert_allclose(req.required[5:], np.tile(hover, (5, 1)), rtol=1e-12)
    np.testing.assert_array_equal(req.low, 0.0)  # no motors: from standstill to full speed
    np.testing.assert_array_equal(req.high, P.max_rotor_speed**2)


def test_the_rows_are_python_unless_compiled_is_asked_for(monkeypatch):
    import cadc.sim.setup as setup

    def compiled_rows(*args):
        raise AssertionError("the compiled rows were not asked for")

    monkeypatch.setattr(setup, "_required_compiled", compiled_rows)
    log = _hover_log(10)
    req = required_rotor_thrusts(log, np.arange(10), DT, _hold(), P, P, empty_world(10))
    assert np.isfinite(req.required).all()
    with pytest.raises(AssertionError, match="were not asked for"):
        required_rotor_thrusts(log, np.arange(10), DT, _hold(), P, P, empty_world(10), True)


def test_a_row_is_outside_the_range_only_beyond_a_slack_of_1e_9_of_the_top():
    from cadc.sim.setup import _BOUND_SLACK, _checked

    top = P.max_rotor_speed**2
    slack = _BOUND_SLACK * top
    assert _BOUND_SLACK == 1e-9 and slack == pytest.approx(1.44e-3)
    low, high = np.full((6, 4), 100.0), np.full((6, 4), top)
    required = np.full((6, 4), 5000.0)
    required[1, 0] = 100.0 - slack  # at the slack below the floor: inside
    required[2, 1] = 100.0 - 2 * slack  # beyond it: outside
    required[3, 2] = 100.0 + 0.5 * slack  # just above the floor: inside
    required[4, 3] = top + slack  # at the slack above the top: inside
    required[5, 0] = top + 2 * slack  # beyond it: outside
    required[0, 1] = np.nan  # a row with a NaN is never outside
    got = _checked(required, low, high, top)
    assert got.infeasible.tolist() == [False, False, True, False, False, True]
    assert got.required is required and got.low is low and got.high is high


def test_the_threshold_is_the_nearest_whole_number_of_steps_to_a_tenth_of_a_second():
    # steps of 0.04 s: 0.1 s is 2.5 steps; 2 steps (0.08 s, half a step short) are enough
    dt, n = 0.04, 30
    log = _hover_log(n)
    log.d_true[20:22, 0] = 40.0
    status, message = divergence_verdict(log, n, dt, _hold(), P, P, empty_world(n))
    assert status is SimStatus.BEYOND_AUTHORITY and "for 0.08 s of the last 1.0 s" in message
    log.d_true[21, 0] = 0.0
    status, message = divergence_verdict(log, n, dt, _hold(), P, P, empty_world(n))
    assert status is SimStatus.DIVERGED and "for only 0.040 s" in message
