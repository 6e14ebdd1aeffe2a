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
