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
    rng = np.random.default_rng(0)
    fine = np.linspace(0, 1, 200001)
    for r in (0, 2):
        G = PAPER.gram(r)
        P = rng.normal(size=PAPER.n)
        f = PAPER.evaluate(fine, r) @ P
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
