"""The MPC's QP as :func:`cadc.outer.build.build_qp` assembles it, checked against the problem it
stands for: cost (33) integrated by Gauss-Legendre on each knot span, set (20) on the control
points of the acceleration spline (fitted independently on the refined knots), and the plan's
Taylor coefficients against the spline itself."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cadc import QuadrotorParams
from cadc.flat.bspline import BSplineBasis
from cadc.flat.plan import Plan
from cadc.outer.build import BOUND_MARGIN, build_qp
from cadc.outer.qp import INFINITY, QpStatus, make_backend
from cadc.outer.recovery import (
    EASE_BACKOFF,
    GRID_PRIORITY,
    SLACK_MARGINS,
    RelaxedQp,
    eased_start,
    plan_violation,
    project_start,
    projected,
    sample_rows,
)
from cadc.outer.rows import constraint_rows
from cadc.settings import MpcSettings

P = QuadrotorParams()
SETTINGS = {
    "default": MpcSettings(),
    "uneven": MpcSettings(
        horizon=4.0,
        degree=6,
        interior_knots=(0.2, 0.5, 0.7),
        terminal_weight=3.0,
        tracking_weight=0.5,
        acceleration_weight=2.0,
        continuity=2,
        hull_refinement=2,
        hull_refinement_tail=1,
        replan_interval=0.5,
    ),
}


def _control_points(q, sigma0, v):
    """(4, n) control points of the four outputs from the start and the free points."""
    nv = q.n_free
    return np.array(
        [np.concatenate([q.E_inv @ sigma0[j], v[j * nv : (j + 1) * nv]]) for j in range(4)]
    )


def _gauss(basis, m=24):
    """Gauss-Legendre nodes and weights on each span of ``basis`` (exact to degree 2m - 1)."""
    x, w = np.polynomial.legendre.leggauss(m)
    s = basis.spans
    nodes = np.concatenate([(a + b) / 2 + (b - a) / 2 * x for a, b in itertools.pairwise(s)])
    weights = np.concatenate([(b - a) / 2 * w for a, b in itertools.pairwise(s)])
    return nodes, weights


def _reference(settings, r0, r1, t):
    """``r(t) = r0 + r1 t + r1 (t / T)^(p + 1)``: the highest degree that (p + 1) Gauss points
    per span integrate exactly against the basis."""
    T = settings.horizon
    return r0 + r1 * t + r1 * (t / T) ** (settings.degree + 1)


def _cost(settings, basis, Pj, r0, r1, T):
    """Cost (21)/(33) of one output, reference :func:`_reference`, integrated in time."""
    tau, w = _gauss(basis)
    y = basis.evaluate(tau) @ Pj
    acc = basis.evaluate(tau, 2) @ Pj / T**2
    r = _reference(settings, r0, r1, tau * T)
    end = basis.evaluate(1.0) @ Pj - _reference(settings, r0, r1, T)
    tracking = T * np.sum(w * (y - r) ** 2)  # dt = T dtau
    effort = T * np.sum(w * acc**2)
    return (
        settings.terminal_weight * end**2
        + settings.tracking_weight * tracking
        + settings.acceleration_weight * effort
    )


def _qp_and_a_point(name, seed):
    """SETTINGS[name], its QP, the generator, and a random point of the QP drawn from it: the
    fixed control points sigma0 (4, n_fixed), then the free ones v (4 n_free,)."""
    settings = SETTINGS[name]
    q = build_qp(settings, P)
    rng = np.random.default_rng(seed)
    return settings, q, rng, rng.normal(size=(4, q.n_fixed)), rng.normal(size=4 * q.n_free)


@pytest.mark.parametrize("name", list(SETTINGS))
def test_the_qp_cost_is_cost_33_integrated_in_time(name):
    settings, q, rng, sigma0, v = _qp_and_a_point(name, seed=1)
    T, nv = settings.horizon, q.n_free
    r0, r1 = rng.normal(size=4), rng.normal(size=4)
    # the reference sampled at the QP's nodes, [node, output]
    ref = _reference(settings, r0[None, :], r1[None, :], q.node_times[:, None])
    assert q.node_times[-1] == T and np.all(np.diff(q.node_times) > 0)
    assert q.node_times[0] > 0.0
    # the nodes: p + 1 Gauss-Legendre points on each knot span, then the horizon's end
    x, _ = np.polynomial.legendre.leggauss(settings.degree + 1)
    spans = q.basis.spans
    gauss = [(a + b) / 2 + (b - a) / 2 * x for a, b in itertools.pairwise(spans)]
    assert np.allclose(q.node_times[:-1], T * np.concatenate(gauss), rtol=1e-12, atol=1e-12)
    f = q.Mf_sigma @ sigma0.ravel() + q.Mf_ref @ ref.ravel()
    H_yaw = np.linalg.inv(q.H_free_inv)
    assert np.allclose(q.H[:nv, :nv], H_yaw, rtol=1e-9, atol=1e-9 * np.abs(H_yaw).max())
    H = np.zeros((4 * nv, 4 * nv))
    H[: 3 * nv, : 3 * nv] = q.H
    H[3 * nv :, 3 * nv :] = H_yaw
    basis = BSplineBasis.clamped(settings.degree, settings.interior_knots)
    for j in range(4):
        sl = slice(j * nv, (j + 1) * nv)
        vj = v[sl]
        with_v = _control_points(q, sigma0, v)[j]
        without = _control_points(q, sigma0, np.zeros_like(v))[j]
        want = _cost(settings, basis, with_v, r0[j], r1[j], T) - _cost(
            settings, basis, without, r0[j], r1[j], T
        )
        got = 0.5 * vj @ H[sl, sl] @ vj + f[sl] @ vj
        assert got == pytest.approx(want, rel=1e-8, abs=1e-8), j
    # the same cost through the per-output blocks the compiled kernel uses
    f_blocks = np.concatenate([q.F_sigma @ sigma0[j] + q.F_ref @ ref[:, j] for j in range(4)])
    assert np.allclose(f_blocks, f, rtol=1e-12, atol=1e-12)
    # off-diagonal blocks of H are zero: the outputs are independent
    assert np.all(q.H[:nv, nv:] == 0.0) and np.all(q.H[nv : 2 * nv, 2 * nv :] == 0.0)


@pytest.mark.parametrize("name", list(SETTINGS))
def test_the_start_is_matched_in_seconds(name):
    settings = SETTINGS[name]
    q = build_qp(settings, P)
    T, c = settings.horizon, q.n_fixed
    assert c == settings.continuity + 1 and q.n_free == q.basis.n - c
    rng = np.random.default_rng(2)
    sigma0 = rng.normal(size=(4, c))
    Pc = _control_points(q, sigma0, rng.normal(size=4 * q.n_free))
    for r in range(c):
        assert np.allclose(q.basis.evaluate(0.0, r) @ Pc.T / T**r, sigma0[:, r], atol=1e-9)


def _fitted_control_points(basis, samples_of, m=None):
    """Control points of the spline on ``basis`` that passes through the curve ``samples_of``
    (least squares on many points: exact for a curve in the spline space)."""
    tau = np.linspace(0.0, 1.0, m or 40 * basis.n)
    N = basis.evaluate(tau)
    return np.linalg.lstsq(N, samples_of(tau), rcond=None)[0]


@pytest.mark.parametrize("name", list(SETTINGS))
def test_the_rows_are_set_20_on_the_acceleration_splines_control_points(name):
    settings = SETTINGS[name]
    q = build_qp(settings, P)
    T, nv, c = settings.horizon, q.n_free, q.n_fixed
    basis = q.basis
    C, b = constraint_rows(settings, P)
    rng = np.random.default_rng(3)
    sigma0 = rng.normal(size=(4, c))
    v = rng.normal(size=4 * nv)
    Pc = _control_points(q, sigma0, v)

    def acc(tau):  # (k, 3) [m/s^2]
        return basis.evaluate(tau, 2) @ Pc[:3].T / T**2

    p2 = settings.degree - 2
    coarse = BSplineBasis(p2, basis.knots[2:-2])
    fine_knots = np.sort(
        np.concatenate(
            [
                coarse.knots,
                coarse.refined_knots(
                    settings.hull_refinement,
                    settings.hull_refinement_tail,
                    split=settings.replan_interval / T,
                ),
            ]
        )
    )
    fine = BSplineBasis(p2, fine_knots)
    pts_fine = _fitted_control_points(fine, acc)
    pts_coarse = _fitted_control_points(coarse, acc)
    # every row, QP or fixed, is C[type] . (control point) on its hull; the QP rows first
    value = np.concatenate([q.A @ v[: 3 * nv], np.zeros(q.R_sigma.shape[0] - q.n_qp_rows)])
    value = value + q.R_sigma @ sigma0.ravel()
    want = {}
    for r in range(6):
        pts = pts_fine if r < 4 else pts_coarse
        want[r] = np.sort(pts @ C[r, :3])
        got = np.sort(value[q.row_type == r])
        assert got.shape == want[r].shape, r
        assert np.allclose(got, want[r], rtol=1e-7, atol=1e-7), r
    # the QP's bounds: b of the row's type, less the margin; the fixed rows keep b
    assert np.array_equal(q.b_rows[: q.n_qp_rows], b[q.row_type[: q.n_qp_rows]] - BOUND_MARGIN)
    assert np.array_equal(q.b_rows[q.n_qp_rows :], b[q.row_type[q.n_qp_rows :]])
    assert q.A.shape == (q.n_qp_rows, 3 * nv) and q.lower.shape == (q.n_qp_rows,)
    assert np.all(q.lower <= -1e29)
    # a QP row reaches a free point; a fixed row reaches none, only the start
    assert np.all(np.linalg.norm(q.A, axis=1) > 1e-12)
    # the accelerations the start alone fixes (Ca_fixed) at each row's point
    zero_free = _control_points(q, sigma0, np.zeros_like(v))
    fixed_acc = q.Ca_fixed @ sigma0[:3].T  # (points, 3)
    assert fixed_acc.shape == (pts_fine.shape[0] + pts_coarse.shape[0], 3)

    def acc0(t):
        return basis.evaluate(t, 2) @ zero_free[:3].T / T**2

    assert np.allclose(
        fixed_acc[: pts_fine.shape[0]], _fitted_control_points(fine, acc0), atol=1e-7
    )
    assert np.allclose(
        fixed_acc[pts_fine.shape[0] :], _fitted_control_points(coarse, acc0), atol=1e-7
    )
    assert q.acc.shape == fixed_acc.shape


def test_the_sampled_rows_are_set_20_at_the_samples():
    settings = MpcSettings(constraint_form="samples", samples=9)
    q = build_qp(settings, P)
    T, nv, c = settings.horizon, q.n_free, q.n_fixed
    C, _ = constraint_rows(settings, P)
    rng = np.random.default_rng(4)
    sigma0 = rng.normal(size=(4, c))
    v = rng.normal(size=4 * nv)
    Pc = _control_points(q, sigma0, v)
    acc = q.basis.evaluate(np.linspace(0.0, 1.0, 9), 2) @ Pc[:3].T / T**2  # (9, 3)
    value = np.concatenate([q.A @ v[: 3 * nv], np.zeros(q.R_sigma.shape[0] - q.n_qp_rows)])
    value = value + q.R_sigma @ sigma0.ravel()
    assert value.size == 9 * 6
    assert np.allclose(value, np.einsum("qk,qk->q", C[q.row_type, :3], acc[q.row_point]))


@pytest.mark.parametrize("name", list(SETTINGS))
def test_the_plans_taylor_coefficients_are_the_spline(name):
    settings, q, _, sigma0, v = _qp_and_a_point(name, seed=5)
    T, nv = settings.horizon, q.n_free
    Pc = _control_points(q, sigma0, v)
    coeffs = (q.C_sigma @ sigma0.ravel() + q.C_free @ v).reshape(q.coef_shape)
    blocks = (q.T_sigma @ sigma0.T + q.T_free @ v.reshape(4, nv).T).reshape(q.coef_shape)
    assert np.allclose(coeffs, blocks, rtol=1e-12, atol=1e-12)
    spans = q.basis.spans
    assert q.coef_shape == (spans.size - 1, settings.degree + 1, 4)
    for k in range(spans.size - 1):
        tau = np.linspace(spans[k], spans[k + 1], 5)[:-1]
        dt = (tau - spans[k]) * T
        poly = np.array([[np.polyval(coeffs[k, ::-1, j], s) for j in range(4)] for s in dt])
        assert np.allclose(poly, q.basis.evaluate(tau) @ Pc.T, rtol=1e-9, atol=1e-9), k


# ---------------------------------------------------------------- recovery (cadc.outer.recovery)


def _rows():
    return constraint_rows(MpcSettings(), P)


@pytest.mark.parametrize("margin", [1e-6, 0.5])
def test_a_start_outside_is_pulled_onto_the_set_less_the_margin(margin):
    C, b = _rows()
    for acc in ([30.0, 0.0, 0.0], [-3.0, 25.0, 1.0], [0.0, 0.0, -40.0], [5.0, 5.0, 30.0]):
        a = np.array(acc)
        lhs = C[:, :3] @ a
        out, violation = project_start(a, C, b, margin)
        assert violation == pytest.approx(max((lhs - b).max(), 0.0), abs=1e-12)
        # on the ray to zero acceleration, and on the boundary of the tightened set
        scale = out @ a / (a @ a)
        assert 0.0 < scale < 1.0 and np.allclose(out, scale * a, atol=1e-12)
        assert (C[:, :3] @ out - (b - margin)).max() == pytest.approx(0.0, abs=1e-12)
        assert a.tolist() == acc  # the input is left as it was


def test_a_start_within_the_margin_of_the_bound_is_pulled_in_without_a_violation():
    C, b = _rows()
    a = np.array([b[0] - 0.1, 0.0, 0.0])  # row 0 bounds x'' (level tilt row)
    assert C[0, 0] == 1.0 and C[0, 1] == 0.0
    out, violation = project_start(a, C, b, 0.3)
    assert violation == 0.0
    assert out[0] == pytest.approx(b[0] - 0.3) and out[1] == out[2] == 0.0
    inside, v = project_start(a, C, b, 0.05)  # deeper inside than the margin: untouched
    assert v == 0.0 and np.array_equal(inside, a) and inside is not a


def test_projected_zeroes_the_jerk_and_snap_of_a_start_it_moves():
    C, b = _rows()
    rng = np.random.default_rng(6)
    sigma0 = rng.normal(size=(4, 5))
    sigma0[0:3, 2] = [0.3, -0.2, 0.1]  # inside
    same, v = projected(sigma0, C, b, 1e-3)
    assert v == 0.0 and same is sigma0
    out_start = sigma0.copy()
    out_start[0, 2] = 40.0
    moved, v = projected(out_start, C, b, 1e-3)
    assert v == pytest.approx((C[:, :3] @ out_start[0:3, 2] - b).max(), abs=1e-12)
    want, _ = project_start(out_start[0:3, 2], C, b, 1e-3)
    assert np.array_equal(moved[0:3, 2], want)
    assert np.all(moved[0:3, 3:] == 0.0)
    assert np.array_equal(moved[0:3, :2], out_start[0:3, :2])  # position and velocity kept
    assert np.array_equal(moved[3], out_start[3])  # yaw is not bounded
    assert out_start[0, 2] == 40.0 and out_start[0, 3] == sigma0[0, 3]  # a copy
    near = sigma0.copy()  # outside by a little
    near[0, 2] = b[0] + 0.05 - C[0, 2] * sigma0[2, 2]
    moved, v = projected(near, C, b, 1e-3)
    assert v == pytest.approx(0.05, abs=1e-12) and np.all(moved[0:3, 3:] == 0.0)
    assert moved[0, 2] == pytest.approx(near[0, 2] * (b[0] - 1e-3) / (b[0] + 0.05), rel=1e-9)
    bad = out_start.copy()
    bad[1, 2] = np.nan
    kept, v = projected(bad, C, b, 1e-3)
    assert kept is bad and v == 0.0


def _poly_plan():
    """Two spans of a degree-4 polynomial plan, t0 = 2 s: x'' = 2 a2 + 6 a3 tau + 12 a4 tau^2."""
    coeffs = np.zeros((2, 5, 4))
    coeffs[0, 2, 0], coeffs[0, 3, 0], coeffs[0, 4, 0] = 1.0, 2.0, -0.5  # x
    coeffs[1, 2, 1], coeffs[1, 4, 1] = -7.5, 1.0  # y: beyond the tilt bound at t = 3 s
    coeffs[1, 3, 2] = 4.0  # z
    coeffs[:, 2, 3] = 100.0  # yaw: not bounded
    return Plan(2.0, 3.0, np.array([2.0, 3.0, 5.0]), coeffs)


def _acc_by_hand(t):
    if t < 3.0:
        tau = max(t - 2.0, 0.0)
        return np.array([2.0 + 12.0 * tau - 6.0 * tau**2, 0.0, 0.0])
    tau = t - 3.0
    return np.array([0.0, -15.0 + 12.0 * tau**2, 24.0 * tau])


def test_plan_violation_is_the_largest_excess_of_the_plans_acceleration():
    C, b = _rows()
    plan = _poly_plan()
    times = np.array([1.0, 2.0, 2.5, 2.999, 3.0, 3.4, 4.0, 4.9, 5.0])  # to the plan's end
    want = max(max((C[:, :3] @ _acc_by_hand(t) - b).max(), 0.0) for t in times)
    assert want > 0.0
    # the break belongs to the span it starts, a time before t0 to the first span's start
    assert (C[:, :3] @ _acc_by_hand(3.0) - b).max() > 0.0 > (C[:, :3] @ [8.0, 0, 0] - b).max()
    assert (C[:, :3] @ _acc_by_hand(1.0) - b).max() < 0.0
    assert plan_violation(plan, times, C, b) == pytest.approx(want, rel=1e-12)
    for t in times:  # one time at a time: the excess at that time
        one = max((C[:, :3] @ _acc_by_hand(t) - b).max(), 0.0)
        assert plan_violation(plan, np.array([t]), C, b) == pytest.approx(one, abs=1e-12), t
    loose = b + 100.0
    assert plan_violation(plan, times, C, loose) == 0.0
    assert plan_violation(plan, np.array([]), C, b) == 0.0


def test_sampled_recovery_rows_are_set_20_on_the_plans_acceleration():
    settings = MpcSettings()
    q = build_qp(settings, P)
    T, nv, c = settings.horizon, q.n_free, q.n_fixed
    C, b = _rows()
    times = np.array([0.0, 0.1, 0.25, 0.5, 1.0])
    A, R, bb = sample_rows(q.basis, T, q.E_inv, C, b, times)
    rng = np.random.default_rng(7)
    sigma0 = rng.normal(size=(4, c))
    v = rng.normal(size=4 * nv)
    Pc = _control_points(q, sigma0, v)
    acc = q.basis.evaluate(times / T, 2) @ Pc[:3].T / T**2
    all_rows = (acc @ C[:, :3].T).ravel()  # [time, type]
    all_b = np.tile(b, times.size) - BOUND_MARGIN
    # at t = 0 the acceleration is the start's alone: those six rows are dropped
    keep = np.ones(all_rows.size, dtype=bool)
    keep[:6] = False
    assert A.shape == (keep.sum(), 3 * nv) and R.shape == (keep.sum(), 4 * c)
    assert np.allclose(A @ v[: 3 * nv] + R @ sigma0.ravel(), all_rows[keep], atol=1e-9)
    assert np.array_equal(bb, all_b[keep])


def _qp_feasible(q, sigma0):
    """Whether some free control points meet every row of the plain QP from ``sigma0`` (an
    LP with zero cost), the rows no free point reaches included."""
    from scipy.optimize import linprog

    slack = q.b_rows - q.R_sigma @ sigma0.ravel()
    m = q.n_qp_rows
    if (slack[m:] < 0.0).any():
        return False
    lp = linprog(
        np.zeros(q.A.shape[1]), A_ub=q.A, b_ub=slack[:m], bounds=(None, None), method="highs"
    )
    return lp.status == 0


@pytest.mark.parametrize(("jerk", "eased"), [(10.0, False), (50.0, True), (100.0, True)])
def test_the_eased_start_takes_the_largest_feasible_share_of_the_jerk_and_snap(jerk, eased):
    settings = MpcSettings()
    q = build_qp(settings, P)
    C, b = _rows()
    sigma0 = np.zeros((4, 5))
    sigma0[0, 1], sigma0[0, 2], sigma0[0, 3], sigma0[0, 4] = 2.0, 5.0, jerk, 3.0 * jerk
    sigma0[1, 3], sigma0[2, 4] = -0.2 * jerk, 0.1 * jerk
    sigma0[3, 1:] = [0.1, 0.2, 0.3, 0.4]  # yaw: kept as it is, never eased
    rest, step, share = eased_start(sigma0, q.A, q.R_sigma, q.b_rows, C, b, 1e-3)
    assert np.array_equal(rest[:, :3], sigma0[:, :3]) and np.array_equal(rest[3], sigma0[3])
    assert np.all(rest[0:3, 3:] == 0.0)
    assert np.array_equal(step[0:3, 3:], sigma0[0:3, 3:]) and np.all(step[:, :3] == 0.0)
    assert np.all(step[3] == 0.0)
    assert sigma0[0, 3] == jerk  # the input is left as it was
    lam = share / EASE_BACKOFF
    if not eased:
        assert share == EASE_BACKOFF
        assert _qp_feasible(q, rest + step)
    else:
        assert 0.0 < share < EASE_BACKOFF
        assert _qp_feasible(q, rest + share * step)
        assert _qp_feasible(q, rest + lam * (1.0 - 1e-6) * step)
        assert not _qp_feasible(q, rest + lam * (1.0 + 1e-4) * step)
    assert _qp_feasible(q, rest)


def test_an_eased_start_first_pulls_its_acceleration_inside():
    q = build_qp(MpcSettings(), P)
    C, b = _rows()
    sigma0 = np.zeros((4, 5))
    sigma0[0, 2], sigma0[0, 3] = 40.0, 5.0
    rest, step, share = eased_start(sigma0, q.A, q.R_sigma, q.b_rows, C, b, 0.2)
    want, _ = project_start(sigma0[0:3, 2], C, b, 0.2)
    assert np.array_equal(rest[0:3, 2], want)
    assert 0.0 <= share <= EASE_BACKOFF and _qp_feasible(q, rest + share * step)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_a_non_finite_start_is_not_eased():
    q = build_qp(MpcSettings(), P)
    C, b = _rows()
    sigma0 = np.zeros((4, 5))
    sigma0[1, 3] = np.inf
    _, _, share = eased_start(sigma0, q.A, q.R_sigma, q.b_rows, C, b, 1e-3)
    assert share == 0.0


def _relaxed_case(jerk, solver="daqp"):
    settings = MpcSettings()
    q = build_qp(settings, P)
    C, b = _rows()
    m, nv = q.n_qp_rows, q.n_free
    grid = sample_rows(q.basis, settings.horizon, q.E_inv, C, b, np.linspace(0.0, 1.0, 51))
    relaxer = RelaxedQp(q.A, q.R_sigma[:m], *grid, solver, q.H)
    sigma0 = np.zeros((4, 5))
    sigma0[0, 2], sigma0[0, 3], sigma0[0, 4] = b[0] - 0.01, jerk, jerk  # at the tilt bound
    ref = np.zeros((q.node_times.size, 4))
    ref[:, 0] = 5.0
    f = (q.Mf_sigma @ sigma0.ravel() + q.Mf_ref @ ref.ravel())[: 3 * nv]
    upper_hull = (q.b_rows - q.R_sigma @ sigma0.ravel())[:m]
    upper_grid = grid[2] - grid[1] @ sigma0.ravel()
    return q, grid, relaxer, sigma0, f, upper_hull, upper_grid


@pytest.mark.parametrize(("jerk", "solver"), [(0.0, "daqp"), (20.0, "daqp"), (100.0, "quadprog")])
def test_the_relaxed_qp_softens_only_the_rows_on_the_start_by_the_least_slack(jerk, solver):
    from scipy.optimize import linprog

    q, grid, relaxer, sigma0, f, upper_hull, upper_grid = _relaxed_case(jerk, solver)
    A_grid = grid[0]
    m = q.n_qp_rows
    soft = np.linalg.norm(q.R_sigma[:m], axis=1) > 1e-12
    assert np.array_equal(relaxer.soft, soft) and 0 < soft.sum() < m
    sol = relaxer.solve(f, upper_hull, sigma0)
    assert sol.x is not None and sol.detail == ""
    # stage 1 written out: min W s + s_hull over (v, s, s_hull), s, s_hull >= 0
    n = q.A.shape[1]
    A_lp = np.block(
        [
            [q.A, np.zeros((m, 1)), -soft[:, None].astype(float)],
            [A_grid, -np.ones((A_grid.shape[0], 1)), np.zeros((A_grid.shape[0], 1))],
        ]
    )
    cost = np.zeros(n + 2)
    cost[n], cost[n + 1] = GRID_PRIORITY, 1.0
    lp = linprog(
        cost,
        A_ub=A_lp,
        b_ub=np.concatenate([upper_hull, upper_grid]),
        bounds=[(None, None)] * n + [(0.0, None)] * 2,
        method="highs",
    )
    assert lp.status == 0
    assert GRID_PRIORITY * sol.slack + sol.slack_hull == pytest.approx(lp.fun, rel=1e-6, abs=1e-6)
    if jerk == 0.0:
        assert sol.slack == 0.0 and sol.slack_hull == 0.0
    else:
        assert sol.slack > 0.0 and sol.slack_hull > 0.0
    # the plan meets the hard rows, and the softened ones by their slack (and a margin)
    x = sol.x
    tol = SLACK_MARGINS[-1]
    assert (q.A[~soft] @ x - upper_hull[~soft]).max() <= 1e-7
    assert (q.A[soft] @ x - upper_hull[soft]).max() <= sol.slack_hull + tol
    assert (A_grid @ x - upper_grid).max() <= sol.slack + tol
    # and is the MPC's optimum under those rows: the same cost as a second solver's
    relaxed = np.concatenate(
        [upper_hull + soft * (sol.slack_hull + 1e-7), upper_grid + sol.slack + 1e-7]
    )
    ref = make_backend("quadprog", q.H, np.vstack([q.A, A_grid])).solve(
        f, relaxed, np.full(relaxed.size, -INFINITY)
    )
    assert ref.status is QpStatus.OPTIMAL

    def cost_of(v):
        return 0.5 * v @ q.H @ v + f @ v

    assert cost_of(x) == pytest.approx(cost_of(ref.x), rel=1e-6, abs=1e-6)


def test_the_relaxed_qp_says_so_for_a_non_finite_start():
    _, _, relaxer, sigma0, f, upper_hull, _ = _relaxed_case(0.0)
    sigma0[1, 4] = np.nan
    sol = relaxer.solve(f, upper_hull, sigma0)
    assert sol.x is None and sol.slack == 0.0 and sol.slack_hull == 0.0
    assert sol.detail == "non-finite rows"


class _Lp:
    def __init__(self, status, x, message="fake"):
        self.status, self.x, self.message = status, x, message


def _true_lp_point(relaxer, f, upper_hull, sigma0):
    """The stage-1 point (v, s, s_hull) of the real LP, spied on."""
    import scipy.optimize

    seen = []
    real = scipy.optimize.linprog

    def spy(*a, **k):
        seen.append(real(*a, **k))
        return seen[-1]

    scipy.optimize.linprog = spy
    try:
        relaxer.solve(f, upper_hull, sigma0)
    finally:
        scipy.optimize.linprog = real
    return seen[0].x


def test_stage_2_takes_the_larger_of_the_lps_slack_and_the_excess_of_its_point(monkeypatch):
    import scipy.optimize

    q, grid, relaxer, sigma0, f, upper_hull, upper_grid = _relaxed_case(20.0)
    x = _true_lp_point(relaxer, f, upper_hull, sigma0)
    v = x[:-2]
    soft = relaxer.soft
    grid_excess = max((grid[0] @ v - upper_grid).max(), 0.0)
    hull_excess = max((q.A[soft] @ v - upper_hull[soft]).max(), 0.0)
    for reported, want in (
        ((x[-2] + 1.0, x[-1] + 2.0), (x[-2] + 1.0, x[-1] + 2.0)),  # the LP's, when larger
        ((0.0, 0.0), (grid_excess, hull_excess)),  # its point's excess, when the LP understates
    ):
        fake = np.concatenate([v, reported])
        monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, _x=fake, **k: _Lp(0, _x))
        sol = relaxer.solve(f, upper_hull, sigma0)
        assert sol.x is not None
        assert sol.slack == pytest.approx(want[0], rel=1e-12, abs=1e-12)
        assert sol.slack_hull == pytest.approx(want[1], rel=1e-12, abs=1e-12)
    assert grid_excess > 0.0 and hull_excess > 0.0


def test_a_failed_or_non_finite_lp_is_no_relaxation(monkeypatch):
    import scipy.optimize

    _, _, relaxer, sigma0, f, upper_hull, _ = _relaxed_case(20.0)
    n = relaxer.A_all.shape[1] + 2
    for lp in (_Lp(0, np.full(n, np.nan)), _Lp(2, np.zeros(n), "infeasible"), _Lp(2, None)):
        monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, _lp=lp, **k: _lp)
        sol = relaxer.solve(f, upper_hull, sigma0)
        assert sol.x is None and sol.slack == 0.0 and sol.slack_hull == 0.0
        assert sol.detail == f"no relaxation found: {lp.message}"

    def boom(*a, **k):
        raise ValueError("bad bounds")

    monkeypatch.setattr(scipy.optimize, "linprog", boom)
    sol = relaxer.solve(f, upper_hull, sigma0)
    assert sol.x is None and sol.slack == 0.0 and sol.slack_hull == 0.0
    assert sol.detail == "relaxation failed: bad bounds"


def test_stage_2_sees_unit_rows_relaxed_by_the_slacks_and_a_margin():
    _, _, relaxer, sigma0, f, upper_hull, upper_grid = _relaxed_case(20.0)
    calls = []
    real = relaxer.backend.solve

    def spy(f_, upper, lower):
        calls.append((upper.copy(), lower))
        return real(f_, upper, lower)

    relaxer.backend.solve = spy
    sol = relaxer.solve(f, upper_hull, sigma0)
    assert sol.x is not None and len(calls) == 1
    norms = np.linalg.norm(relaxer.A_all, axis=1)
    soft = relaxer.soft
    want = np.concatenate(
        [
            upper_hull + soft * (sol.slack_hull + SLACK_MARGINS[0]),
            upper_grid + sol.slack + SLACK_MARGINS[0],
        ]
    )
    upper, lower = calls[0]
    assert np.allclose(upper * norms, want, rtol=1e-12, atol=1e-12)
    assert lower.shape == upper.shape and np.all(lower <= -1e29)


def test_stage_2_tries_each_margin_and_reports_the_last_failure():
    from cadc.outer.qp import QpSolution

    _, _, relaxer, sigma0, f, upper_hull, _ = _relaxed_case(20.0)
    calls = []

    def failing(f_, upper, lower):
        calls.append(upper.copy())
        return QpSolution(None, QpStatus.INFEASIBLE, 3, f"try {len(calls)}")

    relaxer.backend.solve = failing
    sol = relaxer.solve(f, upper_hull, sigma0)
    assert len(calls) == len(SLACK_MARGINS)
    assert sol.x is None and sol.slack > 0.0 and sol.slack_hull > 0.0
    assert sol.detail == f"relaxed QP failed: try {len(SLACK_MARGINS)}"
    # each try relaxes every softened row by the next margin
    norms = np.linalg.norm(relaxer.A_all, axis=1)
    steps = np.diff(np.array(calls) * norms, axis=0)
    gaps = np.diff(SLACK_MARGINS)
    m = upper_hull.size
    soft = relaxer.soft
    for k in range(len(gaps)):
        assert np.allclose(steps[k][m:], gaps[k], rtol=1e-6, atol=1e-12)
        assert np.allclose(steps[k][:m][soft], gaps[k], rtol=1e-6, atol=1e-12)
        assert np.all(steps[k][:m][~soft] == 0.0)


def test_without_soft_or_grid_rows_the_slacks_are_zero():
    settings = MpcSettings()
    q = build_qp(settings, P)
    C, b = _rows()
    m = q.n_qp_rows
    hard = np.linalg.norm(q.R_sigma[:m], axis=1) <= 1e-12
    A_grid, R_grid, b_grid = sample_rows(q.basis, settings.horizon, q.E_inv, C, b, [0.0])
    assert A_grid.shape[0] == 0  # at t = 0 only the start: no grid rows
    relaxer = RelaxedQp(q.A[hard], q.R_sigma[:m][hard], A_grid, R_grid, b_grid, "daqp", q.H)
    assert not relaxer.soft.any()
    sigma0 = np.zeros((4, 5))
    f = np.zeros(3 * q.n_free)
    f[0] = 1.0
    sol = relaxer.solve(f, q.b_rows[:m][hard], sigma0)
    assert sol.x is not None and sol.slack == 0.0 and sol.slack_hull == 0.0


def test_an_integer_start_is_eased_as_its_floats():
    q = build_qp(MpcSettings(), P)
    C, b = _rows()
    start = np.zeros((4, 5), dtype=np.int64)
    start[0, 2], start[0, 3], start[0, 4] = 40, 50, 150  # outside, with jerk and snap
    got = eased_start(start, q.A, q.R_sigma, q.b_rows, C, b, 1e-3)
    want = eased_start(start.astype(float), q.A, q.R_sigma, q.b_rows, C, b, 1e-3)
    assert got[0].dtype == np.float64
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert got[2] == want[2] and 0.0 < got[2] < EASE_BACKOFF


def test_a_failed_or_non_finite_ease_lp_eases_nothing(monkeypatch):
    import scipy.optimize

    q = build_qp(MpcSettings(), P)
    C, b = _rows()
    sigma0 = np.zeros((4, 5))
    sigma0[0, 2], sigma0[0, 3] = 5.0, 50.0
    n = q.A.shape[1] + 1
    half = np.full(n, 0.5)
    for lp in (_Lp(2, half), _Lp(4, None), _Lp(0, np.full(n, np.nan)), _Lp(0, None)):
        monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, _lp=lp, **k: _lp)
        rest, step, share = eased_start(sigma0, q.A, q.R_sigma, q.b_rows, C, b, 1e-3)
        assert share == 0.0 and np.all(rest[0:3, 3:] == 0.0) and step[0, 3] == 50.0
    monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, **k: _Lp(0, half))
    assert eased_start(sigma0, q.A, q.R_sigma, q.b_rows, C, b, 1e-3)[2] == 0.5 * EASE_BACKOFF

    def boom(*a, **k):
        raise ValueError("bad bounds")

    monkeypatch.setattr(scipy.optimize, "linprog", boom)
    assert eased_start(sigma0, q.A, q.R_sigma, q.b_rows, C, b, 1e-3)[2] == 0.0


def test_the_kernels_work_buffers_have_the_sizes_they_index():
    # the compiled re-plan writes acc[i] for every point i of Ca_fixed without bounds checks,
    # and upper[q] for each QP row: a buffer of the wrong size corrupts memory (a small QP, so
    # that mutmut, fastest test first, runs this before any test that runs the kernel)
    q = build_qp(MpcSettings(degree=5, interior_knots=(0.5,), continuity=2, hull_refinement=1), P)
    assert q.acc.shape == (q.Ca_fixed.shape[0], 3)
    assert q.row_point.max() < q.Ca_fixed.shape[0] and q.row_type.max() < q.C_rows.shape[0]
    assert q.b_rows.shape == q.row_point.shape == q.row_type.shape == (q.R_sigma.shape[0],)
    assert q.row_point.dtype == q.row_type.dtype == np.int64


def test_a_relaxed_qp_by_hand():
    # v in R^2, v >= 0 and v1 <= 1 (hard), v2 <= -5 (soft: the row touches the start),
    # v1 + v2 <= -1 on the grid: the least slacks are s_hull = 5, s = 1 at v = 0
    A = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    R = np.zeros((4, 4))
    R[3, 0] = 1.0
    relaxer = RelaxedQp(
        A, R, np.array([[1.0, 1.0]]), np.zeros((1, 4)), np.array([-1.0]), "daqp", np.eye(2)
    )
    assert relaxer.soft.tolist() == [False, False, False, True]
    calls = []
    real = relaxer.backend.solve

    def spy(f_, upper, lower):
        calls.append((upper.copy(), lower.copy()))  # arrays, before DAQP reads them
        return real(f_, upper, lower)

    relaxer.backend.solve = spy
    upper_hull = np.array([0.0, 0.0, 1.0, -5.0])
    sol = relaxer.solve(np.array([-10.0, -10.0]), upper_hull, np.zeros((4, 1)))
    assert sol.slack == pytest.approx(1.0, abs=1e-9)
    assert sol.slack_hull == pytest.approx(5.0, abs=1e-9)
    np.testing.assert_allclose(sol.x, [0.0, 0.0], atol=1e-6)
    upper, lower = calls[0]  # unit rows, relaxed by the slacks and the first margin
    norms = np.array([1.0, 1.0, 1.0, 1.0, np.sqrt(2.0)])
    want = np.array([0.0, 0.0, 1.0, 0.0 + SLACK_MARGINS[0], SLACK_MARGINS[0]])
    np.testing.assert_allclose(upper * norms, want, atol=1e-9)
    assert np.all(np.asarray(lower) <= -1e29)
