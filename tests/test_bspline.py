"""B-spline identities against scipy and finite differences."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline

from cadc.flat.bspline import BSplineBasis

PAPER = BSplineBasis.clamped(7, [0.3, 0.6])
DEFAULT = BSplineBasis.clamped(7, [0.1, 0.2, 0.3, 0.45, 0.6, 0.8])


def test_paper_knots_give_ten_control_points():
    assert PAPER.n == 10
    assert np.allclose(PAPER.knots, [0] * 8 + [0.3, 0.6] + [1] * 8)


@given(st.floats(0.0, 1.0))
def test_partition_of_unity(eps):
    for basis in (PAPER, DEFAULT):
        values = basis.evaluate(eps)
        assert values.sum() == pytest.approx(1.0, abs=1e-12)
        assert np.all(values >= -1e-15)


@settings(max_examples=30)
@given(st.integers(0, 2**31 - 1))
def test_values_and_derivatives_match_scipy(seed):
    rng = np.random.default_rng(seed)
    eps = np.concatenate([[0.0, 0.3, 0.6, 1.0], rng.uniform(0, 1, 20)])
    for basis in (PAPER, DEFAULT):
        P = rng.normal(size=basis.n)
        ref = BSpline(basis.knots, P, basis.degree)
        for r in range(6):
            ours = basis.evaluate(eps, r) @ P
            theirs = ref.derivative(r)(eps) if r else ref(eps)
            assert np.allclose(ours, theirs, rtol=1e-9, atol=1e-7 * max(1.0, np.abs(theirs).max()))


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(4)
    P = rng.normal(size=DEFAULT.n)
    h = 1e-6
    for eps in (0.05, 0.33, 0.71):
        for r in range(4):
            fd = (DEFAULT.evaluate(eps + h, r) - DEFAULT.evaluate(eps - h, r)) @ P / (2 * h)
            assert DEFAULT.evaluate(eps, r + 1) @ P == pytest.approx(fd, rel=1e-5, abs=1e-4)


def test_gram_is_exact():
    # the curve evaluated by scipy (independent of cadc's basis), integrated on a fine grid
    from scipy.interpolate import BSpline

    rng = np.random.default_rng(0)
    fine = np.linspace(0, 1, 200001)
    for r in (0, 2):
        G = PAPER.gram(r)
        P = rng.normal(size=PAPER.n)
        spline = BSpline(PAPER.knots, P, PAPER.degree)
        f = spline.derivative(r)(fine) if r else spline(fine)
        assert P @ G @ P == pytest.approx(np.trapezoid(f * f, fine), rel=1e-7)


def test_knot_insertion_keeps_the_curve_and_tightens_the_hull():
    rng = np.random.default_rng(2)
    P = rng.normal(size=PAPER.n)
    new = PAPER.refined_knots(5)
    M = PAPER.insert_knots_matrix(new)
    refined = BSplineBasis(PAPER.degree, np.sort(np.concatenate([PAPER.knots, new])))
    eps = np.linspace(0, 1, 101)
    assert np.allclose(refined.evaluate(eps) @ (M @ P), PAPER.evaluate(eps) @ P, atol=1e-12)
    curve_max = (PAPER.evaluate(np.linspace(0, 1, 5001)) @ P).max()
    assert curve_max <= (M @ P).max() + 1e-12 <= P.max() + 1e-12


def test_taylor_matrix_reproduces_the_spline_in_seconds():
    T = 6.0
    rng = np.random.default_rng(5)
    P = rng.normal(size=PAPER.n)
    coef = PAPER.taylor_matrix(T) @ P  # (spans, p+1)
    for t in (0.0, 1.0, 2.5, 4.0, 5.9):
        k = np.searchsorted(PAPER.spans * T, t, side="right") - 1
        tau = t - PAPER.spans[k] * T
        assert np.polyval(coef[k][::-1], tau) == pytest.approx(PAPER.evaluate(t / T) @ P)


# ---------------------------------------------------------------- edges (mutation survivors)


def test_construction_refuses_bad_degree_and_knots():
    with pytest.raises(ValueError, match="degree must be >= 0, got -1"):
        BSplineBasis(-1, [0, 1])
    BSplineBasis(2, [0, 0, 0, 1, 1, 1])  # exactly 2 (p + 1) knots: one span, three functions
    with pytest.raises(ValueError, match="expected at least 6 knots for degree 2, got 5"):
        BSplineBasis(2, [0, 0, 0, 1, 1])
    with pytest.raises(ValueError, match="expected at least 6 knots for degree 2, got 6"):
        BSplineBasis(2, np.zeros((2, 3)))  # not a vector
    with pytest.raises(ValueError, match=r"^knots must be finite and non-decreasing$"):
        BSplineBasis(1, [0, 0, 0.6, 0.5, 1, 1])
    with pytest.raises(ValueError, match="knots must be finite and non-decreasing"):
        BSplineBasis(1, [0, 0, np.nan, 1, 1])
    b = BSplineBasis(1, [0, 0, 1, 1])  # integers become floats
    assert b.knots.dtype == np.float64 and b.n == 2


def test_clamped_is_the_open_uniform_knot_vector():
    b = BSplineBasis.clamped(3, [0.25, 0.5])
    np.testing.assert_array_equal(b.knots, [0, 0, 0, 0, 0.25, 0.5, 1, 1, 1, 1])
    assert b.degree == 3 and b.n == 6
    c = BSplineBasis.clamped(2, (0,))  # integer interior knots are taken as floats
    assert c.knots.dtype == np.float64


def test_right_end_and_repeated_interior_knots_match_scipy():
    # a double interior knot (a zero-length span) and the right end of the interval
    knots = np.array([0, 0, 0, 0, 0.4, 0.4, 1, 1, 1, 1], dtype=float)
    b = BSplineBasis(3, knots)
    P = np.random.default_rng(4).normal(size=b.n)
    s = BSpline(knots, P, 3)
    for eps in (0.0, 0.2, 0.4, 0.7, 1.0 - 1e-12):
        for r in range(3):  # the double knot leaves C1: scipy refuses the third derivative
            assert b.evaluate(eps, r) @ P == pytest.approx(s.derivative(r)(eps) if r else s(eps),
                                                           rel=1e-9, abs=1e-9)  # fmt: skip
    end = b.evaluate(1.0)
    np.testing.assert_allclose(end, np.eye(b.n)[-1], atol=1e-15)  # the last function only
    for r in range(1, 3):
        left = s.derivative(r)(1.0 - 1e-13)
        assert b.evaluate(1.0, r) @ P == pytest.approx(left, rel=1e-6)


def test_evaluate_keeps_the_shape_of_its_argument():
    assert PAPER.evaluate(0.5).shape == (PAPER.n,)
    assert PAPER.evaluate(np.array([0.5])).shape == (1, PAPER.n)
    np.testing.assert_array_equal(PAPER.evaluate(1), PAPER.evaluate(1.0))  # an integer eps


def test_derivative_matrix_orders():
    np.testing.assert_array_equal(PAPER.derivative_matrix(0), np.eye(PAPER.n))
    for bad in (-1, 8):
        with pytest.raises(ValueError, match=rf"derivative order must be in 0\.\.7, got {bad}"):
            PAPER.derivative_matrix(bad)


def test_knot_insertion_at_an_existing_knot_and_twice():
    P = np.random.default_rng(9).normal(size=PAPER.n)
    for new in ([0.3], [0.3, 0.3], [0.45, 0.45, 0.45], [1, 0]):
        M = PAPER.insert_knots_matrix(new)
        refined = BSplineBasis(7, np.sort(np.concatenate([PAPER.knots, np.asarray(new, float)])))
        eps = np.linspace(0, 1, 41)
        np.testing.assert_allclose(refined.evaluate(eps) @ (M @ P), PAPER.evaluate(eps) @ P,
                                   rtol=1e-10, atol=1e-10)  # fmt: skip


def test_refined_knots_by_hand():
    b = BSplineBasis.clamped(3, [0.5])
    np.testing.assert_allclose(b.refined_knots(1), [0.25, 0.75])
    np.testing.assert_allclose(b.refined_knots(3), [0.125, 0.25, 0.375, 0.625, 0.75, 0.875])
    np.testing.assert_allclose(b.refined_knots(1, tail=0, split=0.5), [0.25])
    np.testing.assert_allclose(b.refined_knots(1, tail=2, split=0.5), [0.25, 2 / 3, 5 / 6])
    np.testing.assert_allclose(b.refined_knots(2, tail=0), [1 / 6, 2 / 6, 4 / 6, 5 / 6])
    assert b.refined_knots(0).dtype == np.float64 and b.refined_knots(0).size == 0


def test_taylor_matrix_shape():
    assert PAPER.taylor_matrix(6.0).shape == (3, 8, PAPER.n)


def test_degree_zero_at_the_right_end():
    # piecewise constant: the right end belongs to the last span (the end search stays in range)
    b = BSplineBasis(0, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(b.evaluate(1.0), [0.0, 1.0])
    np.testing.assert_array_equal(b.evaluate(0.25), [1.0, 0.0])


def test_gram_defaults_to_the_values():
    np.testing.assert_array_equal(PAPER.gram(), PAPER.gram(0))


def test_refined_knots_on_a_longer_interval():
    # knots need not end at 1: spans from `split` on get `tail` knots, `per_span` by default
    b = BSplineBasis(1, [0.0, 0.0, 1.0, 2.0, 2.0])
    np.testing.assert_allclose(b.refined_knots(1), [0.5, 1.5])
    np.testing.assert_allclose(b.refined_knots(1, tail=0), [0.5])
    np.testing.assert_allclose(b.refined_knots(1, tail=0, split=2.0), [0.5, 1.5])


def test_derivative_matrix_with_a_full_multiplicity_interior_knot():
    # a knot of multiplicity p + 1 splits the curve in two; the empty span adds no term
    knots = np.array([0.0] * 4 + [0.5] * 4 + [1.0] * 4)
    b = BSplineBasis(3, knots)
    D = b.derivative_matrix(1)
    assert np.isfinite(D).all()
    P = np.random.default_rng(2).normal(size=b.n)
    db = b.derivative_basis(1)
    h = 1e-6
    for eps in (0.2, 0.3, 0.7, 0.9):
        fd = (b.evaluate(eps + h) @ P - b.evaluate(eps - h) @ P) / (2 * h)
        assert db.evaluate(eps) @ (D @ P) == pytest.approx(fd, rel=1e-6, abs=1e-6)
