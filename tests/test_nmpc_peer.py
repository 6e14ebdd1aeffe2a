"""The NMPC peer (cadc.bench.nmpc): one solve from hover, and a short receding-horizon run."""

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from cadc.bench.nmpc import CasadiNmpc, NmpcSolution, run_receding_horizon
from cadc.errors import ConfigError, ShapeError
from cadc.scenario import load_scenario

SC = load_scenario("paper-step20")
P = SC.vehicle
TILT_TOL = 1e-6  # [rad] IPOPT relaxes bounds by bound_relax_factor = 1e-8 (relative)
THRUST_TOL = 1e-6  # [N]


@pytest.fixture(scope="module")
def first_solve() -> tuple[CasadiNmpc, NmpcSolution]:
    nmpc = CasadiNmpc(P, horizon=6.0, intervals=30, max_tilt_deg=45.0)
    return nmpc, nmpc.solve(0.0, np.zeros(12), SC.reference)


def test_solve_from_hover_succeeds_and_starts_at_x0(first_solve):
    _, sol = first_solve
    assert sol.success, sol.status
    assert sol.X.shape == (12, 31) and sol.U.shape == (4, 30)
    np.testing.assert_allclose(sol.X[:, 0], 0.0, atol=1e-9)
    assert sol.solve_time_s > 0.0 and sol.iterations > 0
    # the plan heads for the target: most of the 20 m covered by t + T
    assert sol.X[0, -1] > 15.0


def test_solve_respects_tilt_and_thrust_bounds(first_solve):
    _, sol = first_solve
    bound = math.radians(45.0) + TILT_TOL
    assert np.abs(sol.X[6:8]).max() <= bound
    assert sol.U[0].min() >= 0.5 * P.mass - THRUST_TOL
    assert sol.U[0].max() <= P.max_thrust + THRUST_TOL
    # the bound is active: the step asks for the largest pitch allowed
    assert np.abs(sol.X[7]).max() > math.radians(44.0)


def test_nodes_follow_eq6_with_the_plans_inputs(first_solve):
    # the shooting defects are closed: one RK4 step of eq. (6) per interval (the NMPC's own
    # discretisation) reproduces the next node; a fine integration agrees to the error of
    # that single step (h = 0.2 s), which the closed loop sees as model mismatch
    from cadc.models import nominal_dynamics, rk4_step

    nmpc, sol = first_solve
    d = np.zeros(6)
    for k in range(nmpc.intervals):
        u = sol.U[:, k]
        coarse = rk4_step(lambda s, u=u: nominal_dynamics(s, u, d, P), sol.X[:, k], nmpc.h)
        np.testing.assert_allclose(coarse, sol.X[:, k + 1], atol=1e-6)
    x, u = sol.X[:, 0].copy(), sol.U[:, 0]
    for _ in range(200):
        x = rk4_step(lambda s: nominal_dynamics(s, u, d, P), x, nmpc.h / 200)
    np.testing.assert_allclose(x, sol.X[:, 1], atol=0.05)  # [m, m/s, rad, rad/s]


def test_callable_reference_gives_the_same_solution(first_solve):
    _, sol = first_solve
    fresh = CasadiNmpc(P)
    other = fresh.solve(0.0, np.zeros(12), SC.reference.evaluate_many)
    np.testing.assert_allclose(other.X, sol.X, atol=1e-6)


def test_bad_arguments_are_rejected(first_solve):
    nmpc, _ = first_solve
    with pytest.raises(ShapeError, match="x0"):
        nmpc.solve(0.0, np.zeros(11), SC.reference)
    with pytest.raises(ConfigError, match="stage_cost"):
        CasadiNmpc(P, stage_cost="trapezoid")
    with pytest.raises(ConfigError, match="max_tilt_deg"):
        CasadiNmpc(P, max_tilt_deg=95.0)


def test_short_receding_horizon_run_moves_toward_target():
    run = run_receding_horizon(P, SC.reference, duration=3.0, replan_interval=1.0, dt=0.001)
    assert run.failures == 0, run.statuses
    assert len(run.solve_times_s) == 3
    assert run.t.shape == (3001,) and run.x.shape == (3001, 12) and run.u.shape == (3000, 4)
    assert np.all(np.isfinite(run.x))
    # 3 s into a 20 m step: well on the way, still near the start altitude
    assert run.x[-1, 0] > 10.0
    assert run.final_position_error_m < 10.0
    assert abs(run.x[-1, 2]) < 1.0
    assert run.position_rmse_m > 0.0
    assert P.mass * 0.5 - THRUST_TOL <= run.u[:, 0].min()
    assert run.u[:, 0].max() <= P.max_thrust + THRUST_TOL
