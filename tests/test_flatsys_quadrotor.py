"""The quadrotor as a FlatSystem (cadc.flatsys.quadrotor): the generic layers reproduce the
quadrotor's own numbers — its flat maps and plant exactly, its MPC's QP bit for bit (up to the
order of the rows), its plans to solver precision, its CHADC gains to the SDP solver's tolerance —
and fly it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc.errors import ConfigError
from cadc.flat.flatness import flat_to_state_input
from cadc.flatsys import (
    CompositeController,
    FlatMpc,
    FlatQuadrotor,
    FlatSystem,
    PlanStatus,
    check_system,
    disturbance_split,
    flat_mpc_settings,
)
from cadc.indices import DIST_NAMES, INPUT_NAMES, STATE_NAMES
from cadc.inner.synthesis.gains import PAPER_K, PAPER_L
from cadc.models import hover_linearisation, nominal_dynamics, output_matrix
from cadc.models.nominal import nominal_dynamics_nb
from cadc.outer.build import build_qp
from cadc.outer.mpc import FlatnessMPC
from cadc.outer.rows import ROW_NAMES, TILT_ROWS, constraint_rows
from cadc.params import QuadrotorParams
from cadc.references import StepReference
from cadc.settings import MpcSettings
from cadc.sim.flatsys import simulate_flat

P = QuadrotorParams()
S = MpcSettings()
QUAD = FlatQuadrotor(P, S)


def _sigma(seed: int) -> np.ndarray:
    """A random (4, 5) flat-output jet away from free fall."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(4, 5)) * np.array([5.0, 2.0, 3.0, 5.0, 20.0])


# ------------------------------------------------------------------ the interface
def test_flat_quadrotor_is_a_flat_system_with_the_quadrotors_names():
    assert isinstance(QUAD, FlatSystem)
    check_system(QUAD)
    assert QUAD.output_names == ("x", "y", "z", "psi") and QUAD.flat_order == 4
    assert (QUAD.state_names, QUAD.input_names) == (STATE_NAMES, INPUT_NAMES)
    assert QUAD.disturbance_names == DIST_NAMES


@pytest.mark.parametrize(
    "mpc", [S, MpcSettings(max_tilt_deg=30.0, feedback_margin_deg=0.0, vertical_accel_margin=2.0)]
)
def test_its_rows_are_set_20_as_the_quadrotors_mpc_builds_them(mpc):
    rows = FlatQuadrotor(P, mpc).constraint_rows()
    C, b = constraint_rows(mpc, P)
    assert [r.order for r in rows] == [2] * 6
    assert np.array_equal([r.coeffs for r in rows], C)
    assert np.array_equal([r.bound for r in rows], b)
    assert [r.name for r in rows] == list(ROW_NAMES)
    # tilt rows on the refined hull, thrust floor and ceiling on the coarse one (build_qp)
    refined = [r.refined for r in rows]
    assert refined == [i in TILT_ROWS for i in range(6)] == [True] * 4 + [False] * 2


def test_its_linearisation_is_the_hover_model_with_the_papers_split():
    lin = QUAD.linearisation()
    A, B, Bd = hover_linearisation(P)
    for got, want in ((lin.A, A), (lin.B, B), (lin.Bd, Bd), (lin.C, output_matrix())):
        assert np.array_equal(got, want)
    # the paper's d_1 = (d_z, d_phi, d_theta, d_psi) matched, d_2 = (d_x, d_y) mismatched, which
    # is also what the range test of B finds
    assert lin.matched == (2, 3, 4, 5) and lin.mismatched == (0, 1)
    assert disturbance_split(B, Bd) == (lin.matched, lin.mismatched)
    # and it is the Jacobian of the plant at hover (central differences, independent of A, B)
    x0, u0, d0, h = np.zeros(12), np.array([P.hover_thrust, 0, 0, 0]), np.zeros(6), 1e-6
    for M, base, arg in ((lin.A, x0, 0), (lin.B, u0, 1), (lin.Bd, d0, 2)):
        cols = []
        for i in range(base.size):
            e = np.zeros(base.size)
            e[i] = h
            args_p, args_m = [x0, u0, d0], [x0, u0, d0]
            args_p[arg], args_m[arg] = base + e, base - e
            cols.append((QUAD.dynamics(0.0, *args_p) - QUAD.dynamics(0.0, *args_m)) / (2 * h))
        np.testing.assert_allclose(np.column_stack(cols), M, atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_its_flat_maps_are_the_quadrotors_and_round_trip(seed):
    sigma = _sigma(seed)
    x, u = QUAD.flat_to_state_input(sigma)
    x_q, u_q = flat_to_state_input(sigma, P)
    assert np.array_equal(x, x_q) and np.array_equal(u, u_q)  # bit for bit
    # what a state fixes comes back exactly: position, yaw and their rates
    assert QUAD.state_to_flat(x).shape == (4, 2)
    assert np.array_equal(QUAD.state_to_flat(x), sigma[:, :2])
    assert np.array_equal(QUAD.outputs(x), sigma[:, 0])
    # the flat input drives the plant at the planned acceleration (eq. 6 against eqs. 17-18)
    xdot = QUAD.dynamics(0.0, x, u, np.zeros(6))
    np.testing.assert_allclose(xdot[3:6], sigma[:3, 2], rtol=1e-12, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_its_dynamics_are_eq6(seed):
    rng = np.random.default_rng(seed)
    x, u, d = rng.normal(size=12), rng.normal(size=4), rng.normal(size=6)
    u[0] += P.hover_thrust
    xdot = QUAD.dynamics(rng.uniform(0, 10), x, u, d)
    assert np.array_equal(xdot, nominal_dynamics(x, u, d, P))
    out = np.empty(12)  # the compiled twin: an implementation of its own
    nominal_dynamics_nb(x, u, d, P.mass, P.gravity, out)
    np.testing.assert_allclose(xdot, out, rtol=1e-15, atol=1e-15)


# ------------------------------------------------------------------ the MPC
def test_flat_mpc_settings_are_the_quadrotors():
    fs = flat_mpc_settings(S)
    for name in ("horizon", "replan_interval", "degree", "interior_knots", "continuity",
                 "terminal_weight", "tracking_weight", "acceleration_weight",
                 "hull_refinement", "solver"):  # fmt: skip
        assert getattr(fs, name) == getattr(S, name), name
    assert fs.hull_refinement_tail == S.hull_refinement  # None: the same as hull_refinement
    assert flat_mpc_settings(MpcSettings(hull_refinement_tail=1)).hull_refinement_tail == 1
    with pytest.raises(ConfigError, match="samples"):
        flat_mpc_settings(MpcSettings(constraint_form="samples"))


def test_flat_mpc_builds_the_quadrotors_qp_bit_for_bit():
    """Same rows (in another order, with a zero yaw block: yaw enters no row), same bounds, same
    Hessian, cost maps and plan maps, bit for bit; the rows' parts fixed by the start to 2e-14
    (``(a M) E^-1`` against ``a (M E^-1)``)."""
    fm, qp = FlatMpc(QUAD, flat_mpc_settings(S)), build_qp(S, P)
    nv, nq = qp.n_free, qp.n_qp_rows
    m_c = qp.basis.n - 2  # control points of the acceleration: the coarse hull
    m_t = qp.Ca_fixed.shape[0] - m_c  # the refined hull
    # FlatMpc stacks row by row (each over its hull), build_qp point by point: the permutation
    sizes = [m_t if r in TILT_ROWS else m_c for r in range(6)]
    offset = np.concatenate([[0], np.cumsum(sizes)])
    local = np.where(np.isin(qp.row_type, TILT_ROWS), qp.row_point, qp.row_point - m_t)
    full = offset[qp.row_type] + local
    assert sorted(full) == list(range(offset[-1]))
    assert fm.reaches[full[:nq]].all() and not fm.reaches[full[nq:]].any()
    in_qp = (np.cumsum(fm.reaches) - 1)[full[:nq]]
    assert np.array_equal(fm.A[in_qp][:, : 3 * nv], qp.A)
    assert not fm.A[:, 3 * nv :].any()
    assert np.array_equal(fm.b[full[:nq]], qp.b_rows[:nq])
    # the rows fixed by the start alone: FlatMpc tightens them by its margin too, build_qp not
    np.testing.assert_allclose(fm.b[full[nq:]], qp.b_rows[nq:] - 1e-6, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fm.R_sigma[full], qp.R_sigma, rtol=0, atol=2e-14)
    assert np.array_equal(fm.H[: 3 * nv, : 3 * nv], qp.H)
    assert np.array_equal(fm.H[3 * nv :, 3 * nv :], qp.H[:nv, :nv])  # yaw: the same block
    for got, want in ((fm.E_inv, qp.E_inv), (fm.F_sigma, qp.F_sigma), (fm.F_ref, qp.F_ref),
                      (fm.node_times, qp.node_times)):  # fmt: skip
        assert np.array_equal(got, want)
    assert np.array_equal(fm.T_free.reshape(-1, nv), qp.T_free)
    assert np.array_equal(fm.T_fixed.reshape(-1, qp.n_fixed), qp.T_sigma)


def _without_rows(names: tuple[str, ...] = ROW_NAMES, refine_all: bool = False) -> FlatQuadrotor:
    class Variant(FlatQuadrotor):
        def constraint_rows(self):
            rows = [r for r in super().constraint_rows() if r.name not in names]
            return tuple(dataclasses.replace(r, refined=r.refined or refine_all) for r in rows)

    return Variant(P, S)


#: steps of the reference and the rows of set (20) their first plan binds
STEPS = {
    (20.0, 0.0, -10.0): ("x+z tilt", "thrust ceiling"),
    (0.0, 0.0, 20.0): ("thrust floor",),
    (3.0, -2.0, 1.0): (),
}


@pytest.mark.parametrize("target", list(STEPS))
def test_flat_mpc_plans_what_flatness_mpc_plans(target):
    """From rest and in a second, warm-started re-plan from the first plan at t = 1 s: the plans'
    Taylor coefficients agree to 1e-9 (measured: 7e-15), the flat outputs and derivatives up to
    snap on a 10 ms grid to 1e-9 (measured: 1e-12)."""
    ref = StepReference(position=target)
    quad = FlatnessMPC(S, P, ref, compiled=False)
    flat = FlatMpc(QUAD, flat_mpc_settings(S))
    sigma0 = np.zeros((4, 5))
    for t0 in (0.0, 1.0):
        if t0 > 0.0:
            sigma0 = quad.plan.evaluate(t0)  # the same start for both
        mine, theirs = flat.solve(t0, sigma0, ref.evaluate_many), quad.solve(t0, sigma0)
        quad.plan = theirs.plan
        assert mine.status is PlanStatus.SOLVED
        assert np.array_equal(mine.plan.breaks, theirs.plan.breaks)
        np.testing.assert_allclose(mine.plan.coeffs, theirs.plan.coeffs, rtol=0, atol=1e-9)
        for t in np.arange(t0, t0 + S.horizon, 0.01):
            np.testing.assert_allclose(
                mine.plan.evaluate(t, 4), theirs.plan.evaluate(t), rtol=0, atol=1e-9
            )
    # the rows said to bind do: without them the first plan is another
    ref0 = ref.evaluate_many
    first = FlatMpc(QUAD, flat_mpc_settings(S)).solve(0.0, np.zeros((4, 5)), ref0).plan
    for name in STEPS[target]:
        other = FlatMpc(_without_rows((name,)), flat_mpc_settings(S))
        plan = other.solve(0.0, np.zeros((4, 5)), ref0).plan
        assert np.abs(plan.coeffs - first.coeffs).max() > 1e-2
    if not STEPS[target]:
        free = FlatMpc(_without_rows(), flat_mpc_settings(S)).solve(0.0, np.zeros((4, 5)), ref0)
        np.testing.assert_allclose(free.plan.coeffs, first.coeffs, rtol=0, atol=1e-9)


def test_thrust_rows_on_the_refined_hull_would_plan_another_climb():
    """Why FlatRow has ``refined``: with the thrust rows refined (as the tilt rows) the generic
    MPC plans a faster climb than FlatnessMPC where the thrust ceiling binds (a 20 m climb)."""
    ref = StepReference(position=(0.0, 0.0, -20.0))
    theirs = FlatnessMPC(S, P, ref, compiled=False).solve(0.0, np.zeros((4, 5)))
    refined = FlatMpc(_without_rows((), refine_all=True), flat_mpc_settings(S))
    mine = refined.solve(0.0, np.zeros((4, 5)), ref.evaluate_many)
    assert np.abs(mine.plan.coeffs - theirs.plan.coeffs).max() > 1.0
    assert mine.plan.evaluate(1.0, 0)[2, 0] < theirs.plan.evaluate(1.0)[2, 0]  # NED: higher


# ------------------------------------------------------------------ the inner loop
@pytest.fixture(scope="module")
def chadc():
    from cadc.inner.synthesis import synthesize_chadc

    return synthesize_chadc(P)  # gamma 0.8, lam 2, the default pole regions


def test_generic_lmi_is_the_quadrotors_without_the_shift_block(chadc):
    """LMI (50) of a LinearModel is the quadrotor's with the d_hat_2'' rows and columns (30, 31,
    the coordinate shift's B3) left out, bit for bit; so the quadrotor's certificate solves it."""
    from cadc.inner.synthesis import chadc_lmi
    from cadc.inner.synthesis.sdp import linear_chadc_lmi

    lin = QUAD.linearisation()
    keep = np.r_[0:30, 32:54]
    rng = np.random.default_rng(7)
    V, W = rng.normal(size=(12, 12)), rng.normal(size=(6, 6))
    Y1, Y2 = rng.normal(size=(4, 12)), rng.normal(size=(6, 12))
    certificate = (chadc.V1, chadc.W2, chadc.K @ chadc.V1, chadc.W2 @ chadc.L)
    for args, g2, lam in (((V + V.T, W + W.T, Y1, Y2), 0.7, 1.3), (certificate, 0.64, 2.0)):
        M = chadc_lmi(*args, P, g2, lam)
        M_lin = linear_chadc_lmi(*args, lin.A, lin.B, lin.Bd, lin.C, None, g2, lam)
        assert np.array_equal(M[np.ix_(keep, keep)], M_lin)
    # the quadrotor's solution is feasible for the generic LMI (within the SDP's tolerance;
    # the margin asked is 1e-6, and (50) is active: measured -9.2e-7 with B3, -9.3e-7 without)
    assert np.linalg.eigvalsh(M_lin).max() < -5e-7


def test_synthesize_linear_chadc_on_it_gives_the_quadrotors_gains(chadc):
    """Same gamma, lambda and pole regions: the gains agree to the SDP solver's tolerance (the
    generic LMI lacks only the B3 block, nearly inactive here). Measured (Clarabel): max |dK|
    2.5e-4 (of max |K| 112), max |dL| 5.2e-4 (of 0.63), H-infinity norms 0.17397 / 0.17402."""
    from cadc.inner.synthesis import synthesize_linear_chadc

    d = chadc.design
    gains = synthesize_linear_chadc(
        QUAD.linearisation(), chadc.gamma, chadc.lam, decay=d["decay"], radius=d["radius"],
        observer_decay=d["observer_decay"], observer_radius=d["observer_radius"],
    )  # fmt: skip
    np.testing.assert_allclose(gains.K, chadc.K, rtol=0, atol=1e-5 * np.abs(chadc.K).max() + 1e-3)
    np.testing.assert_allclose(gains.L, chadc.L, rtol=0, atol=5e-3 * np.abs(chadc.L).max())
    assert gains.hinf_norm == pytest.approx(chadc.hinf_norm, rel=1e-3)


def test_the_generic_loop_flies_the_quadrotor_near_its_plan():
    """simulate_flat with the generic CHADC (the paper's K, L; mismatched d_x, d_y compensated by
    compensation_gain, not by the coordinate shift) on eq. (6): a 1 m step, a constant lumped
    disturbance from 1.5 s. Measured: 6e-5 m from the plan before it, at most 7 cm after, 2.5 cm
    at 4 s (the translational observer, eigenvalue 0.87/s, has not converged)."""
    dt, d = 2e-3, np.array([0.5, -0.3, 0.4, 0.2, -0.1, 0.05])
    ctl = CompositeController(QUAD.linearisation(), PAPER_K, PAPER_L, dt)
    ref = StepReference(position=(1.0, -0.5, -1.0))
    run = simulate_flat(
        QUAD, FlatMpc(QUAD, flat_mpc_settings(S)), ctl, ref.evaluate_many, 4.0, np.zeros(12),
        lambda t: d if t >= 1.5 else np.zeros(6), dt=dt,
    )  # fmt: skip
    assert all(s is PlanStatus.SOLVED for s in run.statuses) and len(run.statuses) == 4
    off = np.abs(run.outputs - run.sigma[:, :, 0])
    before = run.t < 1.5
    assert off[before].max() < 1e-3 and off[~before].max() < 0.1
    assert np.abs(run.d_hat[-1, 3:] - d[3:]).max() < 1e-3  # rotational: fast observer
    assert np.abs(run.d_hat[-1, :3] - d[:3]).max() < 0.25 * np.abs(d[:3]).max()
    assert off[-1].max() < 0.5 * off[~before].max()  # the observer takes the offset away


def test_the_generic_compiled_engine_flies_the_quadrotor_as_the_numpy_engine():
    dt, d = 2e-3, np.array([0.5, -0.3, 0.4, 0.2, -0.1, 0.05])
    ref = StepReference(position=(1.0, -0.5, -1.0))
    runs = {}
    for engine in ("numpy", "compiled"):
        ctl = CompositeController(QUAD.linearisation(), PAPER_K, PAPER_L, dt)
        runs[engine] = simulate_flat(
            QUAD, FlatMpc(QUAD, flat_mpc_settings(S)), ctl, ref.evaluate_many, 1.2, np.zeros(12),
            lambda t: d if t >= 0.5 else np.zeros(6), dt=dt, engine=engine,
        )  # fmt: skip
    a, b = runs["numpy"], runs["compiled"]
    assert a.statuses == b.statuses and len(a.statuses) == 2
    for name in ("x", "u", "x_ref", "sigma", "d_hat", "outputs"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-9)
    assert np.abs(a.d_hat[-1]).max() > 0.05  # the observer was at work


def test_the_quadrotor_plant_twin_is_eq6():
    rng = np.random.default_rng(3)
    out = np.empty(12)
    for _ in range(20):
        x, d = rng.normal(size=12), rng.normal(size=6)
        u = rng.normal(size=4) + np.array([5.0, 0, 0, 0])
        QUAD.compiled_dynamics(0.7, x, u, d, QUAD.plant_parameters, out)
        np.testing.assert_allclose(out, QUAD.dynamics(0.7, x, u, d), rtol=1e-13, atol=1e-13)
