"""Issue 14: the MPC never loses the plan (recursive feasibility, noisy starts, faults)."""

import numpy as np
import pytest

from cadc.flags import StepFlag
from cadc.flat.plan import reference_at
from cadc.outer.build import BOUND_MARGIN, build_qp
from cadc.outer.mpc import PROJECTION_MARGIN, SOLVED_STATUSES, FlatnessMPC, MpcStatus
from cadc.outer.recovery import EASE_BACKOFF, eased_start, plan_violation, project_start
from cadc.outer.rows import constraint_rows, constraint_violation
from cadc.scenario import Scenario, load_scenario
from cadc.settings import MpcSettings
from cadc.sim.result import SimStatus
from cadc.sim.simulator import simulate


def _scenario(**raw):
    return Scenario.model_validate({"name": "t", **raw})


STEP300 = {"duration": 40.0, "reference": {"kind": "step", "position": [300.0, 0.0, -5.0]}}


def _violation_on_grid(plan, t0, t1, settings, params, dt=1e-3):
    acc = np.array([plan.evaluate(t)[:3, 2] for t in np.arange(t0, t1, dt)])
    return float(constraint_violation(acc, settings, params).max())


@pytest.mark.parametrize("paper", [False, True])
def test_every_qp_row_carries_the_bound_of_its_own_type(paper):
    # regression: the bounds were permuted twice, so some thrust-floor rows carried the tilt
    # bound (z'' <= g instead of g - eps) and optimal plans flew at zero thrust
    sc = load_scenario("paper-step20")
    settings = sc.mpc if paper else MpcSettings()
    q = build_qp(settings, sc.vehicle)
    _, b = constraint_rows(settings, sc.vehicle)
    expected = b[q.row_type].copy()
    expected[: q.n_qp_rows] -= BOUND_MARGIN
    assert np.array_equal(q.b_rows, expected)


def test_a_plan_that_met_the_constraints_leaves_the_next_replan_solvable():
    sc = _scenario(**STEP300)
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    plain = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    x0, thrust = sc.initial_state(), sc.vehicle.hover_thrust
    relaxed = 0
    for k in range(8):
        t = float(k)
        if mpc.plan is not None:
            # the previous plan kept the bounds at every instant of the coming interval ...
            assert _violation_on_grid(mpc.plan, t, t + 1.0, sc.mpc, sc.vehicle) == 0.0
            # ... yet the plain QP can fail on the hull rows of the fixed control points
            plain_status = plain.solve(t, mpc.initial_condition(t, x0, thrust)).status
        res = mpc.step(t, x0, thrust)
        assert res.status in SOLVED_STATUSES and not res.fallback, res.detail
        assert _violation_on_grid(res.plan, t, t + 1.0, sc.mpc, sc.vehicle) == 0.0
        if res.status is MpcStatus.RELAXED:
            relaxed += 1
            assert plain_status is MpcStatus.INFEASIBLE_START
            assert res.slack <= 1e-6  # the bounds were met on the flown grid (LP tolerance)
    assert relaxed >= 1 and mpc.stats.failures == 0 and mpc.stats.relaxed == relaxed


# Flight 4 of docs/scripts/feasible_flights.py (seed 14, "measured", windy-square's sensors,
# inner.gains = "paper"): the scenario and what the simulator passed to its first two re-plans.
# Before the eased start, the second re-plan was relaxed with slack 0.151 m/s^2 and the plan
# flown left the tilt bound by 0.151 m/s^2 in [1.0, 1.1] s.
FLIGHT4 = {
    "duration": 25.841,
    "reference": {
        "kind": "step",
        "position": [163.72430869410383, 27.978993108037187, -2.1289582812840706],
        "yaw_deg": -73.4852510810356,
    },
    # the paper's rows (no feedback margin, no force estimate): the flight as it was recorded
    "mpc": {"initial_condition": "measured", "feedback_margin_deg": 0.0, "disturbance_rows": False},
}
FLIGHT4_X0 = [
    0.022029667211211485, -0.03150910012777235, -0.0007818362367628126, -0.07799265517462894,
    -0.0152485121342942, 0.0889254235312385, -0.004337171952763621, -0.001382285890569201,
    0.0035168845766739417, -0.011852293840427078, -0.010011532423833363, -0.0075897967007525335,
]  # fmt: skip
FLIGHT4_X1 = [
    2.440987271966644, 2.87173801467145, -1.0116838304775273, 8.981666315604667,
    9.299297584526636, -4.003486523172725, 0.4605739462072157, -0.7733422131727824,
    -0.19337156415218554, -0.9030754074873879, 0.1234279982282141, -0.5740154228748375,
]  # fmt: skip
FLIGHT4_THRUST = (4.905, 15.298007893791448)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_noisy_start_whose_relaxed_plan_leaves_the_bounds_is_eased(compiled):
    sc = _scenario(**FLIGHT4)
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, compiled=compiled, grid_dt=sc.dt)
    assert mpc.step(0.0, np.array(FLIGHT4_X0), FLIGHT4_THRUST[0]).status is MpcStatus.OPTIMAL
    x1 = np.array(FLIGHT4_X1)
    sigma0 = mpc.initial_condition(1.0, x1, FLIGHT4_THRUST[1])
    res = mpc.step(1.0, x1, FLIGHT4_THRUST[1])
    # the measured acceleration is inside set (20): nothing to project, nothing to report ...
    assert res.start_violation == 0.0
    # ... but the jerk and snap it takes from the previous plan drive the fixed part of the new
    # plan out of it: the relaxed plan would leave the tilt bound by 0.151 m/s^2 where it is
    # flown (and by more later in its horizon, where the hull rows on them were softened)
    assert res.status is MpcStatus.RELAXED and res.eased and not res.fallback
    assert "(slack 0.151 m/s^2" in res.detail, res.detail
    rest, step, share = eased_start(
        sigma0, mpc.A, mpc._R_sigma, mpc._b_rows, mpc._C6, mpc._b6, PROJECTION_MARGIN
    )
    assert np.all(rest[:3, 3:] == 0.0) and np.array_equal(step[:3, 3:], sigma0[:3, 3:])
    assert 0.0 < share < EASE_BACKOFF  # a share of them is kept, not all
    start = res.plan.evaluate(1.0)[:, :5]
    assert np.allclose(start[:3, :2], sigma0[:3, :2]) and np.allclose(start[:3, 2], sigma0[:3, 2])
    assert np.allclose(start[:3, 3:], share * sigma0[:3, 3:])
    # the plan keeps the bounds on the dt grid over its whole horizon (flown, or by a fallback)
    grid = 1.0 + np.arange(0.0, mpc.horizon, sc.dt)
    assert plan_violation(res.plan, grid, mpc._C6, mpc._b6) == 0.0
    assert mpc.stats.eased == 1 and mpc.stats.slack_max == 0.0


def test_noisy_measured_starts_at_the_tilt_bound_fly_plans_that_keep_it():
    # the property: the 300 m step rides the tilt bound; every re-plan starts from the plan's
    # own state with a noisy attitude (up to a few degrees) and thrust, as a noisy sensor reads
    # them; every plan keeps set (20) on the dt grid over its whole horizon
    sc = _scenario(**STEP300, mpc={"initial_condition": "measured"})
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, grid_dt=sc.dt)
    rng = np.random.default_rng(1)  # before the eased start: a flown plan 6.18 m/s^2 outside
    x, thrust = sc.initial_state(), sc.vehicle.hover_thrust
    for k in range(12):
        t = float(k)
        if mpc.plan is not None:
            x, u, _, _ = reference_at(mpc.plan, t, sc.vehicle)
            x = x.copy()
            x[6:8] += np.radians(rng.normal(0.0, 2.0, 2))
            thrust = float(u[0] * (1.0 + rng.normal(0.0, 0.02)))
        res = mpc.step(t, x, thrust)
        assert res.status in SOLVED_STATUSES and not res.fallback, res.detail
        grid = t + np.arange(0.0, mpc.horizon, sc.dt)
        assert plan_violation(res.plan, grid, mpc._C6, mpc._b6) == 0.0, (t, res.detail)
    st = mpc.stats
    assert st.failures == 0 and st.slack_max <= 1e-6 and st.start_violation_max > 0.0
    assert st.eased >= 1


@pytest.mark.parametrize("compiled", [True, False])
def test_a_measured_start_outside_the_bounds_is_projected_and_reported(compiled):
    sc = load_scenario("smooth-step20")
    settings = sc.mpc.model_copy(update={"initial_condition": "measured"})
    mpc = FlatnessMPC(settings, sc.vehicle, sc.reference, compiled=compiled)
    x0, thrust = sc.initial_state(), sc.vehicle.hover_thrust
    assert mpc.step(0.0, x0, thrust).status is MpcStatus.OPTIMAL
    rng = np.random.default_rng(3)
    for k in range(1, 6):
        x = mpc.plan.evaluate(float(k))  # noisy measurement near the plan, then far outside
        noisy = x0.copy()
        noisy[0:3] = x[0:3, 0] + rng.normal(0.0, 0.05, 3)
        noisy[3:6] = x[0:3, 1] + rng.normal(0.0, 0.2, 3)
        noisy[7] = np.radians(70.0 if k % 2 else -75.0)  # pitch far beyond the 45 deg bound
        res = mpc.step(float(k), noisy, 1.8 * thrust)
        assert res.status in SOLVED_STATUSES and not res.fallback, res.detail
        assert res.start_violation > 0.5
        # the plan starts on the bounds and keeps them over the flown interval
        assert _violation_on_grid(res.plan, k, k + 1.0, settings, sc.vehicle) == 0.0
    assert mpc.stats.failures == 0 and mpc.stats.start_violation_max > 0.5


def test_projection_moves_the_start_along_the_ray_to_hover():
    C, b = constraint_rows(MpcSettings(), load_scenario("smooth-step20").vehicle)
    inside = np.array([1.0, -2.0, 0.5])
    same, v0 = project_start(inside, C, b, 1e-6)
    assert v0 == 0.0 and np.array_equal(same, inside)
    out, v = project_start(np.array([30.0, 0.0, 0.0]), C, b, 1e-6)
    assert v == pytest.approx(30.0 - b[0]) and out[1] == out[2] == 0.0
    assert (C[:, :3] @ out - b).max() <= 0.0


def test_fallback_chain_previous_plan_then_its_horizon_then_hold():
    sc = load_scenario("smooth-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    n = 9
    mpc.forced_failures = np.array([False] + [True] * (n - 1))
    x, thrust = sc.initial_state(), sc.vehicle.hover_thrust
    first = mpc.step(0.0, x, thrust)
    kinds, held = [], None
    for k in range(1, n):
        x = x.copy()
        x[0] = 0.5 * k  # where the vehicle is measured
        res = mpc.step(float(k), x, thrust)
        assert res.status is MpcStatus.FORCED_FAILURE and res.fallback
        kinds.append("hold" if res.hold else "previous")
        if not res.hold:
            assert res.plan is first.plan and res.step_flags == StepFlag.MPC_FALLBACK
        else:
            assert res.step_flags == StepFlag.MPC_FALLBACK | StepFlag.HOLD_PLAN
            held = held if held is not None else 0.5 * k  # the position at the first hold
            assert res.plan.evaluate(float(k))[0, 0] == pytest.approx(held)
            assert res.plan.t_end >= k + sc.mpc.replan_interval  # the plan never runs out
    horizon_steps = round(sc.mpc.horizon / sc.mpc.replan_interval)  # 6
    assert kinds == ["previous"] * (horizon_steps - 1) + ["hold"] * (n - horizon_steps)
    st = mpc.stats
    assert (st.fallbacks_previous, st.fallbacks_hold, st.failures) == (5, 3, 8)
    assert {e[1] for e in st.events} == {"forced_failure"}


def test_injected_qp_failures_are_survived_and_counted():
    base = load_scenario("smooth-step20").model_dump()
    base["duration"] = 10.0
    clean = simulate(Scenario.model_validate(base))
    faulty = simulate(
        Scenario.model_validate({**base, "seed": 5, "faults": {"qp_failure_probability": 0.3}})
    )
    assert clean.status is faulty.status is SimStatus.COMPLETED
    m, m0 = faulty.metrics, clean.metrics
    fb = m.mpc.fallbacks
    assert m.mpc.failures == fb.previous + fb.hold > 0
    assert {e.status for e in m.mpc.events} == {"forced_failure"}
    assert m.tracking_rmse_m <= 2.0 * m0.tracking_rmse_m
    assert np.any(faulty.flags & StepFlag.MPC_FALLBACK)
    assert m.reference_constraint_violation == 0.0


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_a_disturbance_beyond_the_rotors_authority_is_said_plainly(engine):
    sc = _scenario(
        duration=3.0,
        reference={"kind": "step", "position": [0.0, 0.0, 0.0]},
        # 20 N along the body's z axis (down): hovering against it needs 24.9 N of thrust, the
        # rotors give 17.3 N at most, whatever the attitude near level
        disturbances=[{"kind": "step", "force": [0.0, 0.0, 20.0], "start": 1.0}],
    )
    r = simulate(sc, engine=engine)
    assert r.status is SimStatus.BEYOND_AUTHORITY, r.message
    assert r.metrics.status == "beyond_authority"
    assert "mostly along z" in r.message and "beyond authority" in r.message


@pytest.mark.slow
def test_the_300_m_step_flies_with_no_mpc_failure():
    # The MPC's test: the inner loop pinned to the paper's gains. With the tuned default
    # (inner.gains = "cadc") this flight diverges at about 10 s (issue 13: recorded).
    # On the paper's rows the plans keep set (20) (reference_constraint_violation); the
    # disturbance-aware rows (the default) bound the plan minus the estimate instead, so there
    # the plan itself may leave set (20) where the estimated force helps: no re-plan fails.
    r = simulate(_scenario(**STEP300, inner={"gains": "paper"}, mpc={"disturbance_rows": False}))
    m = r.metrics
    assert r.status is SimStatus.COMPLETED
    assert m.mpc.failures == 0 and m.mpc.relaxed >= 1
    assert m.reference_constraint_violation == 0.0
    r = simulate(_scenario(**STEP300, inner={"gains": "paper"}))
    assert r.status is SimStatus.COMPLETED and r.metrics.mpc.failures == 0


def _flights_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "docs" / "scripts" / "feasible_flights.py"
    spec = importlib.util.spec_from_file_location("feasible_flights", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["plan", "measured"])
def test_random_feasible_flights_never_fail_a_replan(mode):
    # six of the 500 flights of docs/scripts/feasible_flights.py (steps and fast waypoints),
    # "measured" with windy-square's sensor noise; every plan returned keeps set (20) on the dt
    # grid over its whole horizon, not only where it is flown
    script = _flights_script()
    for i in (0, 1, 3, 5, 7, 9):
        row = script.fly((i, 14, mode, mode == "measured"))
        assert row["failures"] == 0, row["events"]
        assert row["violation"] == 0.0 and row["fallbacks"] == 0
        assert row["horizon_violation"] == 0.0


def test_an_infinite_measurement_before_the_first_plan_holds_a_finite_plan():
    # regression: the hold plan took nan_to_num(-inf) = -1.8e308 as its yaw, and every later
    # re-plan (initial condition "plan") started from it and failed
    sc = load_scenario("smooth-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    x = sc.initial_state()
    x[8] = -np.inf  # yaw
    first = mpc.step(0.0, x, sc.vehicle.hover_thrust)
    assert first.status is MpcStatus.INVALID_INPUT and first.hold
    assert np.all(np.isfinite(first.plan.coeffs)) and first.plan.evaluate(0.0)[3, 0] == 0.0
    assert mpc.step(1.0, sc.initial_state(), sc.vehicle.hover_thrust).status in SOLVED_STATUSES


def _failing_eased_solves(mpc, monkeypatch, t_fail):
    """The plain QP fails from ``t_fail`` on (every call at a re-plan time >= t_fail: the plain
    solve and the eased re-solves), and the relaxed plan is said to leave set (20)."""
    real = type(mpc).solve

    def solve(self, t, sigma0):
        res = real(self, t, sigma0)
        if t >= t_fail - 1e-9:
            return res._replace(status=MpcStatus.INFEASIBLE, detail="forced by the test")
        return res

    monkeypatch.setattr(type(mpc), "solve", solve)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_failed_eased_re_solve_is_a_named_failure_and_flies_the_previous_plan(
    compiled, monkeypatch
):
    # FLIGHT4's second re-plan is relaxed, its plan leaves the tilt bound, and the eased start
    # is tried; here the eased plain QP fails as well. The MPC must not fly the relaxed plan
    # (it leaves the bounds): a failure named ease_failed, and the fallback chain.
    sc = _scenario(**FLIGHT4)
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, compiled=compiled, grid_dt=sc.dt)
    assert mpc.step(0.0, np.array(FLIGHT4_X0), FLIGHT4_THRUST[0]).status is MpcStatus.OPTIMAL
    previous = mpc.plan
    calls = []
    real = FlatnessMPC.solve

    def solve(self, t, sigma0):
        calls.append(t)
        res = real(self, t, sigma0)
        if len(calls) > 1:  # the first is the plain QP (infeasible_start); then the eased ones
            return res._replace(status=MpcStatus.SOLVER_ERROR, detail="forced by the test")
        return res

    monkeypatch.setattr(FlatnessMPC, "solve", solve)
    res = mpc.step(1.0, np.array(FLIGHT4_X1), FLIGHT4_THRUST[1])
    assert calls == [1.0, 1.0, 1.0]  # plain, eased at the share, eased at rest
    assert res.status is MpcStatus.EASE_FAILED and res.fallback and not res.hold
    assert res.plan is previous and mpc.plan is previous  # not the relaxed plan
    assert "(slack 0.151 m/s^2" in res.detail and "leaves the bounds by 9.35 m/s^2" in res.detail
    assert "the eased re-solve failed too (solver_error: forced by the test)" in res.detail
    assert res.step_flags == StepFlag.MPC_FALLBACK | StepFlag.EASE_FAILED
    st = mpc.stats
    assert (st.failures, st.ease_failed, st.relaxed, st.eased) == (1, 1, 0, 0)
    assert (st.fallbacks_previous, st.fallbacks_hold) == (1, 0)
    assert st.events == [(1.0, "ease_failed", res.detail)]


def test_a_failed_eased_re_solve_without_a_previous_plan_flies_a_hold_plan(monkeypatch):
    sc = _scenario(**FLIGHT4)
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, grid_dt=sc.dt)
    _failing_eased_solves(mpc, monkeypatch, 0.0)
    import cadc.outer.mpc as mpc_module

    monkeypatch.setattr(mpc_module, "plan_violation", lambda *a: 0.5)
    res = mpc.step(0.0, np.array(FLIGHT4_X0), FLIGHT4_THRUST[0])
    assert res.status is MpcStatus.EASE_FAILED and res.fallback and res.hold
    assert "leaves the bounds by 0.5 m/s^2" in res.detail
    assert res.step_flags == StepFlag.MPC_FALLBACK | StepFlag.HOLD_PLAN | StepFlag.EASE_FAILED
    assert np.all(res.plan.evaluate(0.5)[:3, 1:] == 0.0)  # a hold plan: at rest
    assert (mpc.stats.fallbacks_previous, mpc.stats.fallbacks_hold) == (0, 1)
    assert mpc.stats.ease_failed == 1 == mpc.stats.failures


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_failed_eased_re_solves_reach_the_log_and_the_metrics(engine, monkeypatch, tmp_path):
    # a 2 s horizon re-planned every 1 s: from t = 1 every re-plan fails its eased re-solve;
    # t = 1 flies the previous plan (it covers [1, 2]), t = 2 and 3 a hold plan
    sc = _scenario(
        duration=3.5,
        reference={"kind": "step", "position": [2.0, 0.0, -5.0]},
        mpc={"horizon": 2.0},
    )
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    _failing_eased_solves(mpc, monkeypatch, 1.0)
    import cadc.outer.mpc as mpc_module

    monkeypatch.setattr(mpc_module, "plan_violation", lambda *a: 0.25)
    res = simulate(sc, engine=engine)
    m = res.metrics.to_dict()["mpc"]
    assert (m["solves"], m["failures"], m["ease_failed"], m["eased"]) == (4, 3, 3, 0)
    assert m["fallbacks"] == {"previous": 1, "hold": 2}
    assert [e["status"] for e in m["events"]] == ["ease_failed"] * 3
    assert all("eased re-solve failed too" in e["detail"] for e in m["events"])
    flags = res.flags
    t = res.t
    eased = (flags & StepFlag.EASE_FAILED) != 0
    assert not eased[t < 1.0 - 1e-9].any() and eased[t >= 1.0 - 1e-9].all()
    hold = (flags & StepFlag.HOLD_PLAN) != 0
    assert not hold[t < 2.0 - 1e-9].any() and hold[t >= 2.0 - 1e-9].all()
    # and in the written log's flags column
    from cadc.sim.result import log_columns

    col = log_columns().index("flags")
    assert np.array_equal(res.log_array()[:, col].astype(int), flags)
