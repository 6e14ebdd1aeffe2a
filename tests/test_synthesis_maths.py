"""The synthesis maths without an LMI solve: model pieces (eqs. 43-48), LMI (50)-(51) assembled
by hand, the pole-region and effort LMIs, the a-posteriori checks, the argument checks of both
syntheses (the solves replaced by spies) and the gain objects.

Every test here runs in well under a second: ``tools/mutation.py synthesis`` runs this file for
each mutant of the synthesis maths (docs/mutation.md).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg

from cadc import ConfigError, QuadrotorParams, SynthesisError
from cadc.errors import ShapeError
from cadc.inner.synthesis import baseline, gains, lmi, model
from cadc.inner.synthesis.gains import PAPER_K, PAPER_L, evaluate_chadc, evaluate_integral
from cadc.inner.synthesis.norms import hinf_norm
from cadc.models import hover_linearisation, output_matrix

G = 9.81


def rand(rng, *shape):
    return rng.standard_normal(shape)


def sym(rng, n):
    a = rng.standard_normal((n, n))
    return a + a.T


# ---------------------------------------------------------------- model.py


@pytest.mark.parametrize("gravity", [9.81, 3.71])
def test_corrected_B3_entries_from_the_shifted_angles(gravity):
    # docs/guide/paper.md, erratum 3: theta_n'' = ... - (1/g) d_x'', phi_n'' = ... + (1/g) d_y'';
    # dphi is row 9,
    # dtheta row 10 of x_n = [p, v, (phi, theta, psi), (dphi, dtheta, dpsi)].
    B3 = model.corrected_B3(QuadrotorParams(gravity=gravity))
    expected = np.zeros((12, 2))
    expected[10, 0] = -1.0 / gravity
    expected[9, 1] = 1.0 / gravity
    np.testing.assert_array_equal(B3, expected)


def test_closed_loop_chadc_every_block():
    rng = np.random.default_rng(1)
    p = QuadrotorParams(mass=0.8)
    K, L = rand(rng, 4, 12), rand(rng, 6, 12)
    A, B, Bd = hover_linearisation(p)
    Abar, Bbar, Cm = model.closed_loop_chadc(K, L, p)
    expected_A = np.zeros((18, 18))
    expected_A[:12, :12] = A + B @ K
    expected_A[:12, 12:] = Bd
    expected_A[12:, 12:] = -L @ Bd
    np.testing.assert_allclose(Abar, expected_A, rtol=1e-15, atol=0)
    expected_B = np.zeros((18, 8))
    expected_B[10, 0], expected_B[9, 1] = -1 / G, 1 / G
    expected_B[12:, 2:] = np.eye(6)
    np.testing.assert_array_equal(Bbar, expected_B)
    expected_C = np.zeros((4, 18))
    expected_C[:, :12] = output_matrix()
    np.testing.assert_array_equal(Cm, expected_C)
    # the output reads x, y, z, psi
    assert [tuple(np.flatnonzero(r)) for r in Cm] == [(0,), (1,), (2,), (8,)]


def test_closed_loop_chadc_checks_both_gains():
    p = QuadrotorParams()
    with pytest.raises(ShapeError, match=r"^K: expected shape \(4, 12\), got \(4, 11\)"):
        model.closed_loop_chadc(np.zeros((4, 11)), PAPER_L, p)
    with pytest.raises(ShapeError, match=r"^L: expected shape \(6, 12\), got \(12, 6\)"):
        model.closed_loop_chadc(PAPER_K, np.zeros((12, 6)), p)
    bad = np.array(PAPER_L)
    bad[0, 3] = np.nan
    with pytest.raises(ConfigError, match=r"^L: entries must be finite"):
        model.closed_loop_chadc(PAPER_K, bad, p)


@pytest.mark.parametrize("w", [0.3, 2])
def test_integral_augmentation_every_block(w):
    p = QuadrotorParams(mass=1.2)
    A, B, Bd = hover_linearisation(p)
    C = output_matrix()
    Aa, Ba, Bda, Ca = model.integral_augmentation(p, w)
    eA = np.zeros((16, 16))
    eA[:12, :12] = A
    eA[12:, :12] = C  # d/dt int e = C x_e
    np.testing.assert_array_equal(Aa, eA)
    np.testing.assert_array_equal(Ba, np.vstack([B, np.zeros((4, 4))]))
    np.testing.assert_array_equal(Bda, np.vstack([Bd, np.zeros((4, 6))]))
    eC = np.zeros((8, 16))
    eC[:4, :12] = C
    eC[4:, 12:] = w * np.eye(4)
    np.testing.assert_array_equal(Ca, eC)


def test_integral_augmentation_names_its_weight_in_the_error():
    with pytest.raises(ConfigError) as err:
        model.integral_augmentation(QuadrotorParams(), 0.0)
    assert str(err.value) == "integral_weight must be > 0, got 0.0"


def test_integral_augmentation_default_weight():
    Ca = model.integral_augmentation(QuadrotorParams())[3]
    np.testing.assert_array_equal(Ca[4:, 12:], 0.3 * np.eye(4))


@pytest.mark.parametrize("value", [2, 0.5, np.float32(1.5), np.int64(3), 1e-300])
def test_positive_accepts_positive_numbers_as_float(value):
    v = model.positive("x", value)
    assert type(v) is float and v == float(value)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (True, "x must be a number, got True"),
        ("1.0", "x must be a number, got '1.0'"),
        (None, "x must be a number, got None"),
        (math.inf, "x must be finite, got inf"),
        (math.nan, "x must be finite, got nan"),
        (0.0, "x must be > 0, got 0.0"),
        (-0.0, "x must be > 0, got -0.0"),
        (-2, "x must be > 0, got -2"),
    ],
)
def test_positive_refuses_with_the_value(value, message):
    with pytest.raises(ConfigError) as err:
        model.positive("x", value)
    assert str(err.value) == message


def test_check_shape_is_a_float_copy_of_the_right_shape():
    M = model.check_shape("M", [[1, 2], [3, 4]], (2, 2))
    assert M.dtype == float and M.shape == (2, 2)
    with pytest.raises(ShapeError, match=r"M: expected shape \(2, 3\)"):
        model.check_shape("M", np.zeros((2, 2)), (2, 3))
    # non-finite entries are a configuration error, not a shape error
    with pytest.raises(ConfigError, match="M: entries must be finite") as err:
        model.check_shape("M", [[1.0, np.inf]], (1, 2))
    assert type(err.value) is ConfigError


def test_sorted_poles_by_real_then_imaginary_part():
    # eigenvalues -1 +- 2j, -3, -1 +- 1j: sorted by real part, ties by imaginary part
    blocks = [np.array([[-1.0, 2.0], [-2.0, -1.0]]), np.array([[-3.0]])]
    blocks.append(np.array([[-1.0, 1.0], [-1.0, -1.0]]))
    M = np.zeros((5, 5))
    M[:2, :2], M[2:3, 2:3], M[3:, 3:] = blocks
    ev = model.sorted_poles(M)
    np.testing.assert_allclose(ev, [-3, -1 - 2j, -1 - 1j, -1 + 1j, -1 + 2j], atol=1e-12)


def test_readonly_is_a_float_copy():
    a = np.array([[1, 2]])
    r = model.readonly(a)
    assert r.dtype == float and not r.flags.writeable
    a[0, 0] = 7
    assert r[0, 0] == 1.0  # not a view of the input
    with pytest.raises(ValueError):
        r[0, 1] = 0.0


# ---------------------------------------------------------------- gains.py


def test_evaluate_chadc_fields_from_independent_computations():
    p = QuadrotorParams(mass=0.7)
    A, B, Bd = hover_linearisation(p)
    V1, W2 = np.eye(12) * 2.0, np.eye(6) * 3.0
    g = evaluate_chadc(
        PAPER_K,
        PAPER_L,
        p,
        gamma=1,
        lam=2,
        source="here",
        certified_gamma=0.9,
        certificate=(V1, W2),
        design={"decay": 1.0},
    )
    assert type(g.gamma) is float and g.gamma == 1.0
    assert type(g.lam) is float and g.lam == 2.0
    assert g.source == "here" and g.mass == 0.7 and g.certified_gamma == 0.9
    np.testing.assert_array_equal(g.K, PAPER_K)
    np.testing.assert_array_equal(g.L, PAPER_L)
    assert not g.K.flags.writeable and not g.L.flags.writeable
    np.testing.assert_array_equal(g.V1, V1)
    np.testing.assert_array_equal(g.W2, W2)
    assert not g.V1.flags.writeable and not g.W2.flags.writeable
    assert g.design == {"decay": 1.0}
    np.testing.assert_allclose(
        np.sort_complex(g.controller_poles), np.sort_complex(np.linalg.eigvals(A + B @ PAPER_K))
    )
    np.testing.assert_allclose(
        np.sort_complex(g.observer_poles), np.sort_complex(np.linalg.eigvals(-PAPER_L @ Bd))
    )
    Abar, Bbar, Cm = model.closed_loop_chadc(PAPER_K, PAPER_L, p)
    assert g.hinf_norm == hinf_norm(Abar, Bbar, Cm)


def test_evaluate_chadc_without_certificate_or_design():
    design = {"decay": 2.0}
    g = evaluate_chadc(PAPER_K, PAPER_L, QuadrotorParams(), gamma=0.8, lam=2.0, source="s")
    assert g.V1 is None and g.W2 is None and g.certified_gamma is None and g.design == {}
    g2 = evaluate_chadc(
        PAPER_K, PAPER_L, QuadrotorParams(), gamma=0.8, lam=2.0, source="s", design=design
    )
    design["decay"] = 5.0
    assert g2.design == {"decay": 2.0}  # a copy


def test_paper_gains_default_vehicle_and_labels():
    g = gains.paper_gains()
    ref = evaluate_chadc(PAPER_K, PAPER_L, QuadrotorParams(), gamma=0.8, lam=2.0, source="paper")
    assert (g.gamma, g.lam, g.source, g.mass) == (0.8, 2.0, "paper", 0.5)
    assert g.hinf_norm == ref.hinf_norm
    g2 = gains.paper_gains(QuadrotorParams(mass=1.5))
    assert g2.mass == 1.5
    A, B, _ = hover_linearisation(QuadrotorParams(mass=1.5))
    np.testing.assert_allclose(
        np.sort_complex(g2.controller_poles), np.sort_complex(np.linalg.eigvals(A + B @ PAPER_K))
    )


def test_evaluate_integral_fields_from_independent_computations():
    p = QuadrotorParams(mass=0.9)
    # a stabilising gain (LQR on the augmented model), so that the norm is finite and depends
    # on the weight of the integrals in z
    Aa, Ba, _, _ = model.integral_augmentation(p, 1.0)
    P = scipy.linalg.solve_continuous_are(Aa, Ba, np.eye(16), np.eye(4))
    K = -Ba.T @ P
    g = evaluate_integral(
        K.tolist(), p, gamma=2, integral_weight=1, source="f", design={"decay": 0.5}
    )
    Aa, Ba, Bda, Ca = model.integral_augmentation(p, 1.0)
    np.testing.assert_array_equal(g.K, K)
    assert not g.K.flags.writeable
    assert type(g.gamma) is float and g.gamma == 2.0
    assert type(g.integral_weight) is float and g.integral_weight == 1.0
    assert g.source == "f" and g.mass == 0.9 and g.design == {"decay": 0.5}
    np.testing.assert_allclose(
        np.sort_complex(g.poles), np.sort_complex(np.linalg.eigvals(Aa + Ba @ K))
    )
    assert np.max(g.poles.real) < 0
    assert g.hinf_norm == hinf_norm(Aa + Ba @ K, Bda, Ca)
    assert math.isfinite(g.hinf_norm)
    other = evaluate_integral(K, p, gamma=2, integral_weight=0.3, source="f")
    assert abs(other.hinf_norm - g.hinf_norm) > 1e-3 * g.hinf_norm  # the weight enters z
    assert evaluate_integral(K, p, gamma=1.0, integral_weight=0.3, source="f").design == {}
    with pytest.raises(ShapeError, match=r"K: expected shape \(4, 16\)"):
        evaluate_integral(K[:, :12], p, gamma=1.0, integral_weight=0.3, source="f")


# ---------------------------------------------------------------- lmi.py: LMI (50)-(51)


def lmi50_by_hand(V1, W2, Y1, Y2, p, g2, lam, U):
    """LMI (50)-(51) written out entry block by entry block (lower triangle by symmetry)."""
    A, B, Bd = hover_linearisation(p)
    C = output_matrix()
    B3 = model.corrected_B3(p)
    sizes = [12, 6, 12, 2, 6, 12, 4]
    off = np.concatenate([[0], np.cumsum(sizes)])
    M = np.zeros((54, 54))

    def put(i, j, blk):
        M[off[i] : off[i + 1], off[j] : off[j + 1]] = blk
        M[off[j] : off[j + 1], off[i] : off[i + 1]] = np.transpose(blk)

    put(0, 0, A @ V1 + V1 @ A.T + B @ Y1 + Y1.T @ B.T)
    put(0, 1, Bd)
    put(0, 2, np.eye(12))
    put(0, 3, B3)
    put(0, 5, V1 @ U.T)
    put(0, 6, V1 @ C.T)
    put(1, 1, -Y2 @ Bd - Bd.T @ Y2.T)
    put(1, 2, -Y2)
    put(1, 4, W2)
    put(2, 2, -np.eye(12) / lam**2)
    put(3, 3, -g2 * np.eye(2))
    put(4, 4, -g2 * np.eye(6))
    put(5, 5, -(lam**2) * np.eye(12))
    put(6, 6, -np.eye(4))
    return M


def lmi_args(seed):
    rng = np.random.default_rng(seed)
    return (sym(rng, 12), sym(rng, 6), rand(rng, 4, 12), rand(rng, 6, 12), rand(rng, 12, 12))


def test_chadc_lmi_numeric_is_eq_50_by_hand():
    V1, W2, Y1, Y2, U = lmi_args(5)
    p = QuadrotorParams(mass=1.3)
    M = lmi.chadc_lmi(V1, W2, Y1, Y2, p, 0.7, 1.7, U)
    assert isinstance(M, np.ndarray) and M.shape == (54, 54)
    np.testing.assert_allclose(M, lmi50_by_hand(V1, W2, Y1, Y2, p, 0.7, 1.7, U), atol=1e-12)
    np.testing.assert_array_equal(M, M.T)


def test_chadc_lmi_without_U_is_the_paper_choice_U_0():
    V1, W2, Y1, Y2, _ = lmi_args(6)
    p = QuadrotorParams()
    M = lmi.chadc_lmi(V1, W2, Y1, Y2, p, 0.64, 2.0)
    Z = np.zeros((12, 12))
    np.testing.assert_allclose(M, lmi50_by_hand(V1, W2, Y1, Y2, p, 0.64, 2.0, Z), atol=1e-12)


def test_chadc_lmi_as_cvxpy_expression_has_the_numeric_value():
    V1, W2, Y1, Y2, U = lmi_args(7)
    p = QuadrotorParams(mass=0.6)
    variables = [cp.Variable(v.shape) for v in (V1, W2, Y1, Y2)]
    for var, val in zip(variables, (V1, W2, Y1, Y2), strict=True):
        var.value = val
    g2 = cp.Variable(nonneg=True)
    g2.value = 0.5
    M = lmi.chadc_lmi(*variables, p, g2, 1.5, U)
    assert isinstance(M, cp.Expression) and M.shape == (54, 54)
    np.testing.assert_allclose(M.value, lmi50_by_hand(V1, W2, Y1, Y2, p, 0.5, 1.5, U), atol=1e-12)
    np.testing.assert_array_equal(M.value, M.value.T)


def test_chadc_lmi_mixed_numpy_and_cvxpy_takes_the_cvxpy_path():
    V1, W2, Y1, Y2, U = lmi_args(8)
    y2 = cp.Variable((6, 12))
    y2.value = Y2
    M = lmi.chadc_lmi(V1, W2, Y1, y2, QuadrotorParams(), 0.5, 1.5, U)
    assert isinstance(M, cp.Expression)
    expected = lmi50_by_hand(V1, W2, Y1, Y2, QuadrotorParams(), 0.5, 1.5, U)
    np.testing.assert_allclose(M.value, expected, atol=1e-12)


# ---------------------------------------------------------------- lmi.py: regions and effort


def psd_violation_expected(M):
    """What ``M << 0`` violates by: the largest eigenvalue of (the symmetric) M, if positive."""
    return max(0.0, float(np.max(np.linalg.eigvalsh(M))))


@pytest.mark.parametrize(
    ("decay", "radius"), [(1.0, 5.0), (2.5, 5.0), (1.0, 2.5), (4.0, 1.0), (0.0, 3.0)]
)
def test_region_lmis_are_the_chilali_gahinet_matrices(decay, radius):
    # M with eigenvalues -2, -3 and a non-normal coupling; a non-identity Lyapunov matrix X.
    M = np.array([[-2.0, 1.5], [0.0, -3.0]])
    X = np.array([[2.0, 0.3], [0.3, 1.0]])
    MX = M @ X
    cons = lmi.region_lmis(cp.Constant(MX), cp.Constant(X), decay, radius)
    assert len(cons) == 2
    half = MX + MX.T + 2 * decay * X
    disc = np.block([[-radius * X, MX], [MX.T, -radius * X]])
    assert cons[0].violation() == pytest.approx(psd_violation_expected(half), abs=1e-9)
    assert cons[1].violation() == pytest.approx(psd_violation_expected(disc), abs=1e-9)


def test_region_lmis_hold_exactly_for_poles_in_the_region():
    # X = I, M diagonal: {Re <= -decay} iff max eig <= -decay; the disc iff max |eig| <= radius.
    M = np.diag([-2.0, -3.0])
    X = np.eye(2)

    def ok(decay, radius):
        cons = lmi.region_lmis(cp.Constant(M), cp.Constant(X), decay, radius)
        return [c.violation() <= 1e-12 for c in cons]

    assert ok(1.9, 3.1) == [True, True]
    assert ok(2.1, 3.1) == [False, True]
    assert ok(1.9, 2.9) == [True, False]
    assert ok(2.0, 3.0) == [True, True]  # on the boundary


def test_region_lmis_without_states():
    assert lmi.region_lmis(np.zeros((0, 0)), np.zeros((0, 0)), 1.0, 2.0) == []


def test_effort_lmi_bounds_trace_Y_Xinv_Yt():
    # min trace T subject to [[T, Y], [Y^T, X]] >= 0 is trace(Y X^-1 Y^T) (Schur complement)
    rng = np.random.default_rng(9)
    Y = rand(rng, 2, 3)
    a = rand(rng, 3, 3)
    X = a @ a.T + np.eye(3)
    effort, cons = lmi.effort_lmi(cp.Constant(Y), cp.Constant(X))
    assert len(cons) == 1
    cp.Problem(cp.Minimize(effort), cons).solve(solver="CLARABEL")
    expected = float(np.trace(Y @ np.linalg.solve(X, Y.T)))
    assert effort.value == pytest.approx(expected, rel=1e-6)
    T = cons[0].args[0].value  # the variable T is the top-left block
    np.testing.assert_allclose(T[:2, :2], Y @ np.linalg.solve(X, Y.T), atol=1e-6)


# ---------------------------------------------------------------- lmi.py: solve_sdp


class FakeProblem:
    """Records the solver calls; raises for the solvers in ``fail``; ends with ``status``."""

    def __init__(self, fail=(), status="optimal"):
        self.calls = []
        self.fail = set(fail)
        self.final = status
        self.status = None

    def solve(self, solver, **options):
        self.calls.append((solver, options))
        if solver in self.fail:
            raise cp.error.SolverError(solver)
        self.status = self.final


def test_solve_sdp_first_solver():
    prob = FakeProblem()
    assert lmi.solve_sdp(prob, "clarabel") == ("optimal", "CLARABEL")
    assert prob.calls == [("CLARABEL", {})]


def test_solve_sdp_falls_back_to_scs_with_a_time_limit():
    prob = FakeProblem(fail={"CLARABEL"}, status="optimal_inaccurate")
    assert lmi.solve_sdp(prob, "Clarabel") == ("optimal_inaccurate", "SCS")
    assert prob.calls == [("CLARABEL", {}), ("SCS", {"max_iters": 5_000})]


def test_solve_sdp_scs_is_tried_once():
    prob = FakeProblem(fail={"SCS"})
    assert lmi.solve_sdp(prob, "scs") == ("solver error", "SCS")
    assert prob.calls == [("SCS", {"max_iters": 5_000})]


def test_solve_sdp_both_failing_names_both():
    prob = FakeProblem(fail={"CLARABEL", "SCS"})
    assert lmi.solve_sdp(prob, "CLARABEL") == ("solver error", "CLARABEL/SCS")


def test_solve_sdp_a_solver_without_status_is_passed_over():
    prob = FakeProblem(status=None)
    assert lmi.solve_sdp(prob, "CLARABEL") == ("solver error", "CLARABEL/SCS")
    assert [c[0] for c in prob.calls] == ["CLARABEL", "SCS"]


def test_solve_sdp_reports_infeasible_and_hides_the_inaccuracy_warning():
    prob = FakeProblem(status="infeasible")

    def solve(solver, **options):
        FakeProblem.solve(prob, solver, **options)
        warnings.warn("Solution may be inaccurate.", UserWarning, stacklevel=1)

    prob.solve = solve
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert lmi.solve_sdp(prob, "CLARABEL") == ("infeasible", "CLARABEL")


def test_solve_sdp_hides_only_user_warnings():
    prob = FakeProblem()

    def solve(solver, **options):
        FakeProblem.solve(prob, solver, **options)
        warnings.warn("overflow", RuntimeWarning, stacklevel=1)

    prob.solve = solve
    with pytest.warns(RuntimeWarning, match="overflow"):
        assert lmi.solve_sdp(prob, "CLARABEL") == ("optimal", "CLARABEL")


def test_solve_sdp_real_problem():
    x = cp.Variable()
    prob = cp.Problem(cp.Minimize(x), [x >= 2.0])
    assert lmi.solve_sdp(prob, "CLARABEL") == ("optimal", "CLARABEL")
    assert x.value == pytest.approx(2.0, abs=1e-7)


# ---------------------------------------------------------------- lmi.py: the checks


@pytest.mark.parametrize(
    ("used", "hint"),
    [
        ("SCS", "try solver='CLARABEL'"),
        ("scs", "try solver='CLARABEL'"),
        ("CLARABEL/SCS", "try solver='CLARABEL'"),
        ("CLARABEL", "try solver='SCS'"),
        ("MOSEK", "try solver='SCS'"),
    ],
)
def test_other_solver(used, hint):
    assert lmi.other_solver(used) == hint


def test_observer_text():
    assert lmi._observer_text(0.5, 6.0, None) == "Re <= -0.5, |s| <= 6"
    assert lmi._observer_text(0.5, 6.0, (0.25, 2.0, 3.0, 9.5)) == (
        "translational Re <= -0.25, |s| <= 2; rotational Re <= -3, |s| <= 9.5"
    )


def paper(**changes):
    return dataclasses.replace(gains.paper_gains(), **changes)


def test_check_chadc_passes_stable_gains_within_gamma():
    g = paper()
    lmi._check_chadc(g, 0.8, "CLARABEL", "optimal")
    lmi._check_chadc(paper(hinf_norm=0.8 * (1 + 1e-6)), 0.8, "CLARABEL", "optimal")


@pytest.mark.parametrize("re", [0.0, 0.25])
def test_check_chadc_refuses_an_unstable_controller(re):
    poles = np.array([-1.0 + 0j, re - 2j, re + 2j])
    with pytest.raises(SynthesisError) as err:
        lmi._check_chadc(paper(controller_poles=poles), 0.8, "SCS", "optimal_inaccurate")
    assert str(err.value) == (
        f"solver SCS (optimal_inaccurate) returned K with A + BK not Hurwitz (max Re = {re:.3g}); "
        "try solver='CLARABEL' or a larger gamma"
    )


@pytest.mark.parametrize("re", [0.0, 0.5])
def test_check_chadc_refuses_an_unstable_observer(re):
    with pytest.raises(SynthesisError) as err:
        lmi._check_chadc(paper(observer_poles=np.array([-1.0, re])), 0.8, "CLARABEL", "optimal")
    assert str(err.value) == (
        "solver CLARABEL (optimal) returned L with -L Bd not Hurwitz; try solver='SCS' or a "
        "larger gamma"
    )


@pytest.mark.parametrize("norm", [0.8 * (1 + 2e-6), math.nan, math.inf])
def test_check_chadc_refuses_a_norm_above_gamma(norm):
    with pytest.raises(SynthesisError) as err:
        lmi._check_chadc(paper(hinf_norm=norm), 0.8, "CLARABEL", "optimal")
    assert str(err.value) == (
        f"solver CLARABEL (optimal) returned gains whose H-infinity norm {norm:.4g} exceeds "
        "gamma = 0.8; the LMI solution is inaccurate. Increase gamma or try another solver"
    )


# ---------------------------------------------------------------- synthesize_chadc's checks


@pytest.fixture
def chadc_spy(monkeypatch):
    calls = []

    def spy(*args):
        calls.append(args)
        return "gains"

    monkeypatch.setattr(lmi, "_synthesize_chadc_cached", spy)
    return calls


def test_synthesize_chadc_passes_the_checked_defaults(chadc_spy):
    assert lmi.synthesize_chadc() == "gains"
    (args,) = chadc_spy
    assert args == (QuadrotorParams(), 0.8, 2.0, None, "CLARABEL", 1.0, 12.0, 0.5, 6.0, 1e-6, None)
    assert all(type(a) is float for a in args[1:3] + args[5:10])


def test_synthesize_chadc_passes_every_argument(chadc_spy):
    p = QuadrotorParams(mass=1.1)
    U = np.arange(144).reshape(12, 12)
    lmi.synthesize_chadc(
        p,
        1,
        3,
        U=U,
        solver="scs",
        decay=2,
        radius=9,
        observer_decay=1,
        observer_radius=4,
        margin=1e-5,
    )
    (args,) = chadc_spy
    U_key = tuple(tuple(float(12 * i + j) for j in range(12)) for i in range(12))
    assert args == (p, 1.0, 3.0, U_key, "SCS", 2.0, 9.0, 1.0, 4.0, 1e-5, None)
    assert type(args[3][0][0]) is float


def test_synthesize_chadc_observer_split(chadc_spy):
    lmi.synthesize_chadc(observer_translational=(0.2, 1.0), observer_decay=0.4, observer_radius=3)
    lmi.synthesize_chadc(observer_rotational=(2, 7))
    lmi.synthesize_chadc(observer_translational=(0.2, 1.0), observer_rotational=(2.0, 7.0))
    assert [c[10] for c in chadc_spy] == [
        (0.2, 1.0, 0.4, 3.0),
        (0.5, 6.0, 2.0, 7.0),
        (0.2, 1.0, 2.0, 7.0),
    ]
    assert all(type(v) is float for v in chadc_spy[1][10])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"radius": 1.0},
            "the pole region is empty: radius (1, observer 6) must exceed decay (1, observer 0.5)",
        ),
        (
            {"observer_radius": 0.5},
            "the pole region is empty: radius (12, observer 0.5) must "
            "exceed decay (1, observer 0.5)",
        ),
        ({"decay": 13.0}, "radius (12, observer 6) must exceed decay (13, observer 0.5)"),
        (
            {"observer_translational": (1.0, 1.0)},
            "observer_translational: the pole region is empty: radius 1 must exceed decay 1",
        ),
        (
            {"observer_rotational": (3.0, 2.0)},
            "observer_rotational: the pole region is empty: radius 2 must exceed decay 3",
        ),
        ({"observer_rotational": (-3.0, 2.0)}, "observer_rotational decay must be > 0"),
        (
            {"observer_translational": (3.0, math.nan)},
            "observer_translational radius must be finite",
        ),
        ({"decay": 0.0}, "decay must be > 0"),
        ({"radius": "5"}, "radius must be a number"),
        ({"observer_decay": -1.0}, "observer_decay must be > 0"),
        ({"observer_radius": math.inf}, "observer_radius must be finite"),
        ({"margin": 0.0}, "margin must be > 0"),
        ({"gamma": 0.0}, "gamma must be > 0"),
        ({"lam": -2.0}, "lam must be > 0"),
    ],
)
def test_synthesize_chadc_refuses_bad_regions(chadc_spy, kwargs, message):
    with pytest.raises(ConfigError) as err:
        lmi.synthesize_chadc(**kwargs)
    assert message in str(err.value)
    assert chadc_spy == []


def test_synthesize_chadc_checks_U(chadc_spy):
    with pytest.raises(ShapeError, match=r"U: expected shape \(12, 12\)"):
        lmi.synthesize_chadc(U=np.zeros((12, 11)))
    with pytest.raises(ConfigError, match="U: entries must be finite"):
        lmi.synthesize_chadc(U=np.full((12, 12), np.nan))
    assert chadc_spy == []


def test_synthesize_chadc_margin_against_gamma_and_lam(chadc_spy):
    # -gamma^2 I <= -margin I needs gamma^2 > margin; -(1/lam^2) I <= -margin I, 1/lam^2 > margin
    with pytest.raises(SynthesisError) as err:
        lmi.synthesize_chadc(gamma=0.5, lam=1.0, margin=0.25)  # gamma^2 == margin < 1/lam^2
    assert str(err.value) == (
        "LMI (50) cannot hold with gamma = 0.5, lam = 1 and margin 0.25: it needs gamma^2 > "
        "margin and 1/lam^2 > margin. Increase gamma (or decrease lam)."
    )
    with pytest.raises(SynthesisError, match=r"lam = 4 and margin 0\.0625"):
        lmi.synthesize_chadc(gamma=1.0, lam=4.0, margin=0.0625)  # 1/lam^2 == margin
    assert chadc_spy == []
    lmi.synthesize_chadc(gamma=0.5, lam=3.9, margin=0.0625)  # both just above
    lmi.synthesize_chadc(gamma=0.5, lam=1.0, margin=0.2)  # gamma^2 = 0.25 > 0.2 > gamma^3
    assert len(chadc_spy) == 2


# ---------------------------------------------------------------- synthesize_integral_hinf's checks


@pytest.fixture
def integral_spy(monkeypatch):
    calls = {"cached": [], "bound": []}

    def cached(*args):
        calls["cached"].append(args)
        return "cached"

    def bound(*args):
        calls["bound"].append(args)
        return "bound"

    monkeypatch.setattr(baseline, "_synthesize_integral_cached", cached)
    monkeypatch.setattr(baseline, "_integral_with_gain_bound", bound)
    return calls


def test_synthesize_integral_hinf_defaults(integral_spy):
    assert baseline.synthesize_integral_hinf() == "cached"
    assert integral_spy["cached"] == [(QuadrotorParams(), 0.3, "CLARABEL", 0.5, 5.0, 1e-6, 0.1)]
    assert integral_spy["bound"] == []


def test_synthesize_integral_hinf_every_argument(integral_spy):
    p = QuadrotorParams(mass=2.0)
    baseline.synthesize_integral_hinf(
        p, 1, solver="scs", decay=1, radius=4, margin=1e-4, gamma_slack=0.2
    )
    args = integral_spy["cached"][0]
    assert args == (p, 1.0, "SCS", 1.0, 4.0, 1e-4, 0.2)
    assert all(type(a) is float for a in (args[1], *args[3:]))
    assert baseline.synthesize_integral_hinf(p, solver="scs", max_gain=50) == "bound"
    args = integral_spy["bound"][0]
    assert args == (p, 0.3, "SCS", 0.5, 5.0, 1e-6, 0.1, 50.0)
    assert type(args[7]) is float


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"integral_weight": 0.0}, "integral_weight must be > 0"),
        ({"decay": -1.0}, "decay must be > 0"),
        ({"radius": math.nan}, "radius must be finite"),
        ({"margin": 0}, "margin must be > 0"),
        ({"gamma_slack": 0.0}, "gamma_slack must be > 0"),
        ({"max_gain": 0.0}, "max_gain must be > 0"),
        ({"radius": 0.5}, "the pole region is empty: radius 0.5 <= decay 0.5"),
        ({"decay": 6.0}, "the pole region is empty: radius 5 <= decay 6"),
    ],
)
def test_synthesize_integral_hinf_refuses(integral_spy, kwargs, message):
    with pytest.raises(ConfigError) as err:
        baseline.synthesize_integral_hinf(**kwargs)
    assert str(err.value) == message or str(err.value).startswith(message)
    assert integral_spy == {"cached": [], "bound": []}


def test_with_source_names_the_radius_and_bound():
    g = evaluate_integral(
        np.zeros((4, 16)),
        QuadrotorParams(),
        gamma=1.0,
        integral_weight=0.3,
        source="synthesized",
        design={"decay": 0.5},
    )
    h = baseline._with_source(g, 3.14159, 62.0)
    assert h.source == "synthesized (pole radius 3.14 1/s, max |K| <= 62)"
    assert h.design == {"decay": 0.5, "max_gain": 62.0}
    assert g.design == {"decay": 0.5} and h.K is g.K
