"""Flatness maps, eqs. (17)-(18): round trips through eq. (6)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import QuadrotorParams, SingularityError
from cadc.flat.flatness import flat_to_state_input, measured_flat_state
from cadc.models import nominal_dynamics

P = QuadrotorParams()


def _poly_sigma(coeffs, t):
    """sigma (4, 5) of polynomial flat outputs: coeffs (4, deg+1), lowest power first."""
    out = np.zeros((4, 5))
    for j in range(4):
        poly = np.polynomial.Polynomial(coeffs[j])
        for r in range(5):
            out[j, r] = poly.deriv(r)(t) if r else poly(t)
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_flat_map_satisfies_eq6(seed):
    """x_dot from eq. (6) with the flat input equals the time derivative of the flat state."""
    rng = np.random.default_rng(seed)
    coeffs = rng.normal(size=(4, 7)) * np.array([1, 1, 0.5, 0.2, 0.1, 0.05, 0.02])
    t, h = rng.uniform(0, 1), 1e-5
    x, u = flat_to_state_input(_poly_sigma(coeffs, t), P)
    xp, _ = flat_to_state_input(_poly_sigma(coeffs, t + h), P)
    xm, _ = flat_to_state_input(_poly_sigma(coeffs, t - h), P)
    xdot_fd = (xp - xm) / (2 * h)
    assert np.allclose(nominal_dynamics(x, u, np.zeros(6), P), xdot_fd, rtol=1e-5, atol=1e-5)


def test_paper_formulas_at_a_point():
    sigma = np.zeros((4, 5))
    sigma[0, 2], sigma[1, 2], sigma[2, 2] = 3.0, -2.0, 1.0
    x, u = flat_to_state_input(sigma, P)
    g = P.gravity
    assert x[7] == pytest.approx(np.arctan2(-3.0, g - 1.0))
    assert x[6] == pytest.approx(np.arctan2(-2.0, np.hypot(3.0, g - 1.0)))
    assert u[0] == pytest.approx(P.mass * np.sqrt(9 + 4 + (1.0 - g) ** 2))


def test_singularity_is_a_clear_error():
    sigma = np.zeros((4, 5))
    sigma[2, 2] = P.gravity  # free fall: no thrust direction
    with pytest.raises(SingularityError, match="free fall"):
        flat_to_state_input(sigma, P)


def test_measured_flat_state_reads_eq6_acceleration():
    x = np.zeros(12)
    x[6], x[7] = 0.2, -0.3
    sig = measured_flat_state(x, 6.0, P, 4)
    acc = nominal_dynamics(x, np.array([6.0, 0, 0, 0]), np.zeros(6), P)[3:6]
    assert np.allclose(sig[0:3, 2], acc)
    assert sig.shape == (4, 5)


def test_singularity_threshold_is_strict_at_one_millimetre_per_second_squared():
    g = P.gravity
    sigma = np.zeros((4, 5))
    sigma[2, 2] = g  # z'' = g: free fall ...
    sigma[0, 2] = 1e-3  # ... but |(x'', g - z'')| = 1e-3 exactly: still defined
    flat_to_state_input(sigma, P)
    sigma[0, 2] = 1e-2
    flat_to_state_input(sigma, P)
    sigma[0, 2] = 5e-4  # below the threshold
    with pytest.raises(
        SingularityError,
        match=r"^flat map undefined: .*\(free fall: no thrust direction\); "
        r"keep z'' <= g - epsilon in the plan$",
    ):
        flat_to_state_input(sigma, P)


def test_flat_map_accepts_integer_input_and_names_the_shape():
    sigma = np.zeros((4, 5), dtype=np.int64)
    sigma[0, 2], sigma[2, 3] = 3, 1
    x_int, u_int = flat_to_state_input(sigma, P)
    x_f, u_f = flat_to_state_input(sigma.astype(float), P)
    np.testing.assert_array_equal(x_int, x_f)
    np.testing.assert_array_equal(u_int, u_f)
    with pytest.raises(ValueError, match=r"sigma: expected \(4, 5\) .* got \(4, 4\)"):
        flat_to_state_input(np.zeros((4, 4)), P)


@pytest.mark.parametrize("order", [2, 4])
def test_measured_flat_state_reads_every_entry(order):
    rng = np.random.default_rng(order)
    x = rng.normal(size=12)
    thrust = 6.0
    out = measured_flat_state(x, thrust, P, order)
    assert out.shape == (4, order + 1)
    a = thrust / P.mass
    phi, theta = x[6], x[7]
    expected = np.zeros((4, order + 1))
    expected[0:3, 0] = x[0:3]
    expected[0:3, 1] = x[3:6]
    # eq. (6) without disturbance, the thrust along the body's -z axis
    expected[0:3, 2] = [
        -a * np.cos(phi) * np.sin(theta),
        a * np.sin(phi),
        P.gravity - a * np.cos(phi) * np.cos(theta),
    ]
    expected[3, 0], expected[3, 1] = x[8], x[11]
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=1e-15)
