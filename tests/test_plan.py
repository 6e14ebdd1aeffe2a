"""The plan: per-span Taylor polynomials against numpy's own polynomial derivatives."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from numpy.polynomial import polynomial as npoly

Plan = None
for _name in ("cadc.plan", "cadc.flat.plan"):
    try:
        Plan = importlib.import_module(_name).Plan
        break
    except ImportError:
        continue
assert Plan is not None

RNG = np.random.default_rng(5)
BREAKS = np.array([1.0, 1.4, 2.1, 3.0])  # three spans of different lengths, t0 = 1
COEFFS = RNG.normal(size=(3, 8, 4))  # degree 7


def _plan():
    return Plan(t0=1.0, horizon=2.0, breaks=BREAKS.copy(), coeffs=COEFFS.copy())


def _expected(t):
    """d^r/dt^r of the span's polynomial in tau = t - break, r = 0..4, by numpy."""
    if t >= BREAKS[-1]:
        span, tau = 2, BREAKS[-1] - BREAKS[-2]
        out = np.zeros((4, 5))
        for j in range(4):
            out[j, 0] = npoly.polyval(tau, COEFFS[span, :, j])
        return out
    span = int(np.clip(np.searchsorted(BREAKS, t, side="right") - 1, 0, 2))
    tau = max(t - BREAKS[span], 0.0)
    out = np.empty((4, 5))
    for j in range(4):
        c = COEFFS[span, :, j]
        for r in range(5):
            out[j, r] = npoly.polyval(tau, npoly.polyder(c, r)) if r else npoly.polyval(tau, c)
    return out


TIMES = [0.5, 1.0, 1.2, 1.4, 1.99, 2.1, 2.5, 2.999, 3.0, 7.0]


@pytest.mark.parametrize("t", TIMES)
def test_evaluate_matches_numpy_polynomials(t):
    plan = _plan()
    expected = _expected(t)
    np.testing.assert_allclose(plan.evaluate(t), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plan.evaluate_numpy(t), expected, rtol=1e-12, atol=1e-12)


def test_sample_is_evaluate_at_each_time():
    plan = _plan()
    s = plan.sample(np.array(TIMES))
    assert s.shape == (len(TIMES), 4, 5)
    for k, t in enumerate(TIMES):
        np.testing.assert_array_equal(s[k], plan.evaluate(t))


def test_properties_and_hold():
    plan = _plan()
    assert plan.degree == 7 and plan.t_end == 3.0
    h = Plan.hold(2.0, 6.0, np.array([1.0, -2.0, -3.0]), 0.5)
    assert h.t0 == 2.0 and h.horizon == 6.0 and h.t_end == 8.0
    for t in (0.0, 2.0, 5.0, 8.0, 100.0):
        sig = h.evaluate(t)
        np.testing.assert_array_equal(sig[:, 0], [1.0, -2.0, -3.0, 0.5])
        np.testing.assert_array_equal(sig[:, 1:], 0.0)
        np.testing.assert_array_equal(h.evaluate_numpy(t), sig)


def test_low_degree_plan_has_zero_higher_derivatives():
    coeffs = np.zeros((1, 3, 4))  # degree 2: x = 1 + 2 tau + 3 tau^2
    coeffs[0, :, 0] = [1.0, 2.0, 3.0]
    p = Plan(0.0, 1.0, np.array([0.0, 1.0]), coeffs)
    for f in (p.evaluate, p.evaluate_numpy):
        np.testing.assert_allclose(f(0.5)[0], [1 + 1 + 0.75, 2 + 3, 6, 0, 0], rtol=1e-14)
        np.testing.assert_allclose(f(2.0)[0], [6.0, 0, 0, 0, 0], rtol=1e-14)  # held at the end


def test_more_spans_than_coefficients():
    # 5 spans of a degree-1 plan: x = 10 k + tau in span k (a jump at each break)
    breaks = np.arange(6.0)
    coeffs = np.zeros((5, 2, 4))
    coeffs[:, 0, 0] = 10.0 * np.arange(5.0)
    coeffs[:, 1, 0] = 1.0
    p = Plan(0.0, 5.0, breaks, coeffs)
    for f in (p.evaluate, p.evaluate_numpy):
        assert f(4.5)[0, 0] == pytest.approx(40.5, rel=1e-15)
        assert f(3.25)[0, 0] == pytest.approx(30.25, rel=1e-15)


def test_hold_hands_float_arrays_to_the_kernels():
    h = Plan.hold(2, 6, np.array([1, 2, 3]), 0)  # integers in
    assert h.breaks.dtype == np.float64 and h.coeffs.dtype == np.float64
    assert isinstance(h.t0, float) and isinstance(h.horizon, float)


# ------------------------------------------------------------- reference_at: the inner loop's pair


def _reference_nb(plan, t, params):
    from cadc.flat.plan import reference_at_nb

    sig, xr, ur = np.empty((4, 5)), np.empty(12), np.empty(4)
    flags = reference_at_nb(
        plan.breaks, plan.coeffs, float(t), params.mass, params.gravity, sig, xr, ur
    )
    return xr, ur, sig[0:3, 2], flags


@pytest.mark.parametrize("t", [1.0, 1.2, 2.5, 7.0])
def test_reference_at_is_the_flat_map_of_the_plan(t):
    from cadc import QuadrotorParams
    from cadc.flat.flatness import flat_to_state_input
    from cadc.flat.plan import reference_at

    params = QuadrotorParams()
    sigma = _expected(t)
    x_exp, u_exp = flat_to_state_input(sigma, params)
    x_ref, u_ref, acc, flags = reference_at(_plan(), t, params)
    assert flags == 0 and x_ref.shape == (12,) and u_ref.shape == (4,) and acc.shape == (3,)
    np.testing.assert_allclose(x_ref, x_exp, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(u_ref, u_exp, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(acc, sigma[0:3, 2], rtol=1e-12, atol=1e-12)
    for a, b in zip((x_ref, u_ref, acc, flags), _reference_nb(_plan(), t, params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


def test_reference_at_holds_position_and_yaw_where_the_plan_falls_freely():
    from cadc import QuadrotorParams
    from cadc.flags import FLAG_REFERENCE_SINGULAR
    from cadc.flat.plan import reference_at

    params = QuadrotorParams()
    g = params.gravity
    coeffs = np.zeros((1, 8, 4))  # at tau = 0: x'' = 0 and z'' = g (free fall), other terms not 0
    coeffs[0, :4, 0] = [0.3, 0.7, 0.0, 0.2]  # x' = 0.7, x''' = 1.2
    coeffs[0, :4, 1] = [-0.4, 0.5, 1.5, -0.3]  # y'' = 3
    coeffs[0, :4, 2] = [-2.0, -0.6, g / 2, 0.1]  # z'' = g, z''' = 0.6
    coeffs[0, :2, 3] = [0.25, 0.9]  # psi' = 0.9
    plan = Plan(0.0, 1.0, np.array([0.0, 1.0]), coeffs)
    x_ref, u_ref, acc, flags = reference_at(plan, 0.0, params)
    expected = np.zeros(12)
    expected[[0, 1, 2, 8]] = [0.3, -0.4, -2.0, 0.25]  # x, y, z, psi; level, at rest
    np.testing.assert_array_equal(x_ref, expected)
    np.testing.assert_array_equal(u_ref, [params.mass * g, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(acc, [0.0, 3.0, g], rtol=1e-15, atol=1e-15)
    assert flags == FLAG_REFERENCE_SINGULAR != 0
    for a, b in zip((x_ref, u_ref, acc, flags), _reference_nb(plan, 0.0, params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_a_nan_time_gives_nan_outputs_in_both_engines():
    plan = _plan()  # NaN sorts past every break: the span index must still be clipped
    for f in (plan.evaluate, plan.evaluate_numpy):
        out = f(float("nan"))
        assert out.shape == (4, 5) and np.isnan(out).all()
