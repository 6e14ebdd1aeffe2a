"""The flatness MPC: initial conditions, constraints at every instant, KKT, backends."""

import numpy as np
import pytest

from cadc import QuadrotorParams
from cadc.flat.flatness import flat_to_state_input
from cadc.models import nominal_dynamics
from cadc.outer.mpc import FlatnessMPC, MpcStatus
from cadc.outer.qp import INFINITY, available_backends
from cadc.outer.rows import constraint_violation
from cadc.references import StepReference
from cadc.scenario import load_scenario
from cadc.settings import MpcSettings

P = QuadrotorParams()
GRID = 1e-3


def _step(dx):
    return StepReference(position=(dx, 0.0, 0.0), start_position=(0.0, 0.0, 0.0))


def _pitch_deg(plan, t0, t1):
    ts = np.arange(t0, t1, GRID)
    sig = plan.sample(ts)
    pitch = np.array([np.degrees(flat_to_state_input(s, P)[0][7]) for s in sig])
    return sig, pitch


def test_initial_condition_reproduces_position_velocity_acceleration():
    for cont in (2, 4):
        s = MpcSettings(continuity=cont)
        mpc = FlatnessMPC(s, P, _step(5.0))
        sigma0 = np.zeros((4, cont + 1))
        sigma0[:, 0] = [1.0, -2.0, -3.0, 0.3]
        sigma0[:, 1] = [0.5, 0.2, -0.1, 0.05]
        sigma0[:3, 2] = [1.0, -0.5, 0.4]
        if cont == 4:
            sigma0[:, 3] = [0.3, -0.2, 0.1, 0.0]
            sigma0[:, 4] = [-1.0, 0.5, 0.2, 0.0]
        res = mpc.solve(2.0, sigma0)
        assert res.status is MpcStatus.OPTIMAL
        assert np.allclose(res.plan.evaluate(2.0)[:, : cont + 1], sigma0, atol=1e-9)


def test_paper_eq34_formula_agrees_with_the_solved_initial_points():
    s = MpcSettings(interior_knots=(0.3, 0.6), continuity=2)
    mpc = FlatnessMPC(s, P, _step(20.0))
    T, mu, e2, e3 = 6.0, 7, 0.3, 0.3  # eps_{mu+2} = eps_{mu+3} = first interior knot... see below
    # With the paper's knots the knots after the clamped zeros are 0.3 and 0.6: eq. (34) uses
    # the (mu+2)-th and (mu+3)-th knots of the 1-based vector, i.e. 0.3 and 0.3? No: the vector
    # is [0 x 8, 0.3, 0.6, 1 x 8], so knot 9 (mu+2) = 0.3 and knot 10 (mu+3) = 0.6.
    e2, e3 = 0.3, 0.6
    z0, v0, a0 = 1.5, -0.7, 2.0
    P1 = z0
    P2 = v0 * e2 / mu * T + P1
    P3 = a0 * e2 * e3 / ((mu - 1) * mu) * T**2 + (e2 + e3) / e2 * P2 - e3 / e2 * P1
    sigma0 = np.zeros((4, 3))
    sigma0[0] = [z0, v0, a0]
    fixed = mpc._E_inv @ sigma0.T
    assert np.allclose(fixed[:, 0], [P1, P2, P3], atol=1e-12)


def test_paper_configuration_reaches_but_never_passes_the_pitch_bound():
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, P, sc.reference)
    x = np.zeros(12)
    pitch_min, viol = 0.0, 0.0
    for k in range(8):
        res = mpc.step(float(k), x, P.hover_thrust)
        assert res.status is MpcStatus.OPTIMAL
        sig, pitch = _pitch_deg(res.plan, k, k + 1.0)
        pitch_min = min(pitch_min, pitch.min())
        viol = max(viol, constraint_violation(sig[:, :3, 2], sc.mpc, P).max())
        roll_thrust = [flat_to_state_input(s_, P) for s_ in sig[::50]]
        assert all(abs(np.degrees(xr[6])) <= 45.0 for xr, _ in roll_thrust)
        assert all(0.0 < ur[0] <= P.max_thrust for _, ur in roll_thrust)
    assert viol == 0.0
    assert -45.0 <= pitch_min <= -44.5


def _kkt_residuals(mpc, t, sigma0, x):
    f, upper, _ = mpc.qp_vectors(t, sigma0)
    slack = upper - mpc.A @ x
    active = slack < 1e-7
    grad = mpc.H @ x + f
    Aa = mpc.A[active]
    lam, *_ = np.linalg.lstsq(Aa.T, -grad, rcond=None)
    return slack, lam, np.abs(grad + Aa.T @ lam).max()


def test_qp_answer_satisfies_kkt():
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, P, sc.reference)
    sigma0 = np.zeros((4, 3))
    f, upper, _ = mpc.qp_vectors(0.0, sigma0)
    sol = mpc.backend.solve(f, upper, np.full(upper.size, -INFINITY))
    slack, lam, stationarity = _kkt_residuals(mpc, 0.0, sigma0, sol.x)
    assert slack.min() >= -1e-9  # primal feasible
    assert lam.size > 0 and lam.min() >= -1e-8  # dual feasible, the bound is active
    assert stationarity < 1e-7 * max(1.0, np.abs(f).max())


def test_aggressive_plan_round_trips_through_eq6():
    """Replaying u_ref open loop from x_ref(0) reproduces the plan (40 deg tilt bound)."""
    s = MpcSettings(max_tilt_deg=40.0, feedback_margin_deg=0.0)
    ref = StepReference(position=(30.0, -20.0, -5.0), start_position=(0.0, 0.0, 0.0))
    mpc = FlatnessMPC(s, P, ref)
    res = mpc.step(0.0, np.zeros(12), P.hover_thrust)
    plan = res.plan
    _, pitch = _pitch_deg(plan, 0.0, 6.0)
    assert pitch.min() < -39.0  # it is aggressive

    def f(t, x):
        return nominal_dynamics(x, flat_to_state_input(plan.evaluate(t), P)[1], np.zeros(6), P)

    x = flat_to_state_input(plan.evaluate(0.0), P)[0]
    dt, err = 1e-3, 0.0
    for k in range(6000):
        t = k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        err = max(err, np.abs(x[0:3] - plan.evaluate(t + dt)[0:3, 0]).max())
    assert err <= 1e-6


def test_infeasible_start_is_a_status_not_an_exception():
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, P, sc.reference)
    sigma0 = np.zeros((4, 3))
    sigma0[0, 2] = 2.0 * P.gravity  # beyond the 45 deg tilt for any z''
    res = mpc.solve(0.0, sigma0)
    assert res.status is MpcStatus.INFEASIBLE_START
    assert res.fallback and res.plan.evaluate(0.0)[0, 0] == 0.0  # a hold plan
    # the receding horizon keeps flying the previous plan and counts the failure
    ok = mpc.step(0.0, np.zeros(12), P.hover_thrust)
    x_bad = np.zeros(12)
    x_bad[7] = np.radians(80.0)  # measured pitch far beyond the bound
    mpc2 = FlatnessMPC(sc.mpc.model_copy(update={"initial_condition": "measured"}), P, sc.reference)
    mpc2.plan = ok.plan
    bad = mpc2.step(1.0, x_bad, P.hover_thrust)
    # the receding horizon projects the start onto the bounds and says how far out it was
    assert bad.status is MpcStatus.OPTIMAL and not bad.fallback
    assert bad.start_violation > 1.0 and mpc2.stats.start_violation_max == bad.start_violation
    assert mpc2.stats.failures == 0


def test_samples_form_is_available():
    s = MpcSettings(
        interior_knots=(0.3, 0.6),
        continuity=2,
        constraint_form="samples",
        samples=40,
        feedback_margin_deg=0.0,
    )
    mpc = FlatnessMPC(s, P, _step(20.0))
    res = mpc.step(0.0, np.zeros(12), P.hover_thrust)
    assert res.status is MpcStatus.OPTIMAL
    _, pitch = _pitch_deg(res.plan, 0.0, 6.0)
    assert pitch.min() == pytest.approx(-45.0, abs=0.5)  # may pass slightly between samples


@pytest.mark.parametrize("solver", [s for s in available_backends() if s != "daqp"])
def test_backends_return_the_same_plan(solver):
    sc = load_scenario("paper-step20")
    ref_mpc = FlatnessMPC(sc.mpc, P, sc.reference)
    other = FlatnessMPC(sc.mpc, P, sc.reference, solver=solver)
    first = ref_mpc.step(0.0, np.zeros(12), P.hover_thrust)
    for t, sigma0 in ((0.0, np.zeros((4, 3))), (1.0, first.plan.evaluate(1.0)[:, :3])):
        a = ref_mpc.solve(t, sigma0)
        b = other.solve(t, sigma0)
        assert a.status is MpcStatus.OPTIMAL and b.status is MpcStatus.OPTIMAL, b.detail
        ts = np.linspace(t, t + 6.0, 301)
        pa = np.array([a.plan.evaluate(x)[:3, 0] for x in ts])
        pb = np.array([b.plan.evaluate(x)[:3, 0] for x in ts])
        assert np.abs(pa - pb).max() <= 1e-6, solver


def test_replan_updates_only_vectors():
    sc = load_scenario("smooth-step20")
    mpc = FlatnessMPC(sc.mpc, P, sc.reference)
    H, A = mpc.H.copy(), mpc.A.copy()
    for k in range(3):
        mpc.step(float(k), np.zeros(12), P.hover_thrust)
    assert np.array_equal(H, mpc.H) and np.array_equal(A, mpc.A)
    assert mpc.stats.solves == 3 and mpc.stats.failures == 0


def test_compiled_replan_equals_the_numpy_reference():
    for name in ("paper-step20", "paper-square", "smooth-step20"):
        sc = load_scenario(name)
        a = FlatnessMPC(sc.mpc, P, sc.reference, compiled=True)
        b = FlatnessMPC(sc.mpc, P, sc.reference, compiled=False)
        rng = np.random.default_rng(3)
        for t in (0.0, 3.5, 13.2):
            sigma0 = rng.normal(size=(4, sc.mpc.continuity + 1)) * 0.1
            sigma0[3, 0] += 2 * np.pi  # exercises the yaw unwrap
            for va, vb in zip(a.qp_vectors(t, sigma0), b.qp_vectors(t, sigma0), strict=True):
                assert np.allclose(va, vb, rtol=1e-12, atol=1e-12)
            pa, pb = a.solve(t, sigma0).plan, b.solve(t, sigma0).plan
            assert np.allclose(pa.coeffs, pb.coeffs, rtol=1e-11, atol=1e-11)
            for tt in (t, t + 0.7, t + 5.9, t + 7.0):
                assert np.allclose(pa.evaluate(tt), pb.evaluate_numpy(tt), atol=1e-10)


def test_reference_tables_match_evaluate_many():
    from cadc.references import interpolate_table

    for name in ("paper-step20", "paper-square"):
        ref = load_scenario(name).reference
        ts = np.linspace(-1.0, 50.0, 997)
        assert np.allclose(interpolate_table(*ref.table(), ts), ref.evaluate_many(ts))


def test_non_finite_initial_condition_is_a_status_and_keeps_the_plan():
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, P, sc.reference)
    good = mpc.step(0.0, np.zeros(12), P.hover_thrust)
    bad_state = np.zeros(12)
    bad_state[0] = np.nan
    mpc_m = FlatnessMPC(
        sc.mpc.model_copy(update={"initial_condition": "measured"}), P, sc.reference
    )
    mpc_m.plan = good.plan
    res = mpc_m.step(1.0, bad_state, P.hover_thrust)
    assert res.status is MpcStatus.INVALID_INPUT and res.plan is good.plan
    sigma0 = np.full((4, 3), np.inf)
    fresh = FlatnessMPC(sc.mpc, P, sc.reference).solve(0.0, sigma0)
    assert fresh.status is MpcStatus.INVALID_INPUT
    assert np.all(np.isfinite(fresh.plan.coeffs))  # the hold plan is finite


# ------------------------------------------------------------- set (20): its rows, by hand
