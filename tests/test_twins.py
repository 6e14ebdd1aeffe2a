"""Each compiled twin against the Python function it mirrors (hypothesis, 1e-12 relative)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import QuadrotorParams
from cadc.flat.flatness import flat_to_state_input, flat_to_state_input_nb
from cadc.flat.plan import Plan, reference_at, reference_at_nb
from cadc.inner.control import (
    LAW_CHADC,
    LAW_INTEGRAL,
    CompositeController,
    IntegralHinfController,
    chadc_feedback_nb,
    error_state,
    error_state_nb,
    feedback_nb,
    integral_feedback_nb,
    integral_update_nb,
    law_update_nb,
)
from cadc.inner.observer import observer_estimate_nb, observer_step_nb
from cadc.inner.synthesis import PAPER_K, PAPER_L
from cadc.models.actuators import (
    actuate,
    actuate_nb,
    pseudo_to_wrench,
    pseudo_to_wrench_nb,
    rotor_speeds_squared,
    rotor_speeds_squared_nb,
    wrench_from_rotors,
    wrench_from_rotors_nb,
    wrench_to_pseudo,
    wrench_to_pseudo_nb,
)
from cadc.models.drag import DragModel, body_drag, body_drag_nb, rotor_positions
from cadc.models.nominal import nominal_dynamics, nominal_dynamics_nb
from cadc.models.plants import (
    NominalPlant,
    RigidBodyPlant,
    held_drag,
    held_drag_nb,
    nominal_step_nb,
    plant_derivative,
    plant_derivative_nb,
    plant_work,
    rigid_body_step_nb,
    true_lumped_disturbance,
    true_lumped_disturbance_nb,
)
from cadc.models.rigid_body import (
    from_flat_state,
    lumped_disturbance,
    lumped_disturbance_nb,
    rigid_body_dynamics,
    rigid_body_dynamics_nb,
    to_flat_state,
    to_flat_state_nb,
)
from cadc.models.rotation import (
    body_rates_nb,
    body_rates_to_euler_rates,
    body_rates_to_euler_rates_nb,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rate_matrix_dot_times_nb,
    rotate_nb,
    rotation_matrix,
    rotation_matrix_nb,
)
from cadc.models.sensors import sensor_reading, sensor_reading_nb

P = QuadrotorParams()
PLANT = QuadrotorParams(mass=0.6, inertia=(6e-3, 4e-3, 1e-2))
TOL = dict(rtol=1e-12, atol=1e-12)
DRAG = DragModel(
    np.array([5e-3, 5e-3, 1e-2]), np.array([1.19e-4, 1.19e-4, 2.32e-4]), rotor_positions(0.22)
)
NO_DRAG = DragModel(np.zeros(3), np.zeros(3), np.zeros((4, 3)))

angle = st.floats(-1.2, 1.2)
small = st.floats(-3.0, 3.0)


def vec(n, elements=small):
    return st.lists(elements, min_size=n, max_size=n).map(np.array)


@st.composite
def states(draw):
    x = draw(vec(12))
    x[6:9] = draw(vec(3, angle))
    return x


@settings(deadline=None, max_examples=50)
@given(states(), vec(3))
def test_rotation_twins(x, v):
    out = np.empty(3)
    rotate_nb(x[6], x[7], x[8], v[0], v[1], v[2], out)
    np.testing.assert_allclose(out, rotation_matrix(x[6:9]) @ v, **TOL)
    body_rates_to_euler_rates_nb(x[6], x[8], v[0], v[1], v[2], out)
    np.testing.assert_allclose(out, body_rates_to_euler_rates(x[6:9], v), **TOL)
    body_rates_nb(x, out)
    np.testing.assert_allclose(out, euler_rate_matrix(x[6:9]) @ x[9:12], **TOL)
    euler_rate_matrix_dot_times_nb(x, out)
    np.testing.assert_allclose(out, euler_rate_matrix_dot(x[6:9], x[9:12]) @ x[9:12], **TOL)


@settings(deadline=None, max_examples=50)
@given(states(), vec(4))
def test_actuator_twins(x, u):
    u[0] = 4.0 + u[0]
    pp, tmp, w, back = P.packed, np.empty(3), np.empty(4), np.empty(4)
    pseudo_to_wrench_nb(x, u, pp, w, tmp)
    np.testing.assert_allclose(w, pseudo_to_wrench(x, u, P), **TOL)
    wrench_to_pseudo_nb(x, w, pp, back, tmp)
    np.testing.assert_allclose(back, wrench_to_pseudo(x, w, P), rtol=1e-10, atol=1e-10)
    r = np.empty(4)
    rotor_speeds_squared_nb(w, pp, r)
    np.testing.assert_allclose(r, rotor_speeds_squared(w, P), rtol=1e-12, atol=1e-6)
    wrench_from_rotors_nb(r, pp, back)
    np.testing.assert_allclose(back, wrench_from_rotors(r, P), **TOL)


@settings(deadline=None, max_examples=50)
@given(states(), vec(4, st.floats(-60.0, 60.0)))
def test_actuate_twin_including_saturation(x, u):
    u[0] = abs(u[0]) / 2.0
    ref = actuate(x, u, P)
    u_app, r_cmd, r_app = np.empty(4), np.empty(4), np.empty(4)
    sat = actuate_nb(x, u, P.packed, u_app, r_cmd, r_app, np.empty(4), np.empty(4), np.empty(3))
    assert sat == ref.saturated
    np.testing.assert_allclose(r_cmd, ref.rotor_sq_commanded, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(r_app, ref.rotor_sq_applied, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(u_app, ref.u_applied, rtol=1e-9, atol=1e-9)


@settings(deadline=None, max_examples=50)
@given(states(), vec(4), vec(3), vec(3), vec(6))
def test_plant_twins(x, w, F, M, d):
    w[0] = 4.0 + w[0]
    M = 0.1 * M
    s = from_flat_state(x)
    pp, tmp, out = PLANT.packed, np.empty(3), np.empty(12)
    rigid_body_dynamics_nb(s, w, F, M, pp, out, tmp)
    np.testing.assert_allclose(out, rigid_body_dynamics(s, w, F, M, PLANT), **TOL)
    to_flat_state_nb(s, out, tmp)
    np.testing.assert_allclose(out, to_flat_state(s), **TOL)
    dl = np.empty(6)
    lumped_disturbance_nb(x, F, M, pp, dl, tmp)
    np.testing.assert_allclose(dl, lumped_disturbance(x, F, M, PLANT), **TOL)
    nominal_dynamics_nb(x, w, d, PLANT.mass, PLANT.gravity, out)
    np.testing.assert_allclose(out, nominal_dynamics(x, w, d, PLANT), **TOL)


@settings(deadline=None, max_examples=50)
@given(states(), vec(4, st.floats(2e5, 5e5)), vec(3), vec(3))
def test_plant_step_and_felt_disturbance_twins(x, rotor_sq, F, M):
    M = 0.05 * M
    dt, pp = 1e-3, PLANT.packed
    u_app = wrench_to_pseudo(x, wrench_from_rotors(rotor_sq, P), P)
    w = wrench_from_rotors(rotor_sq, PLANT)
    # rigid body
    plant = RigidBodyPlant(PLANT, x)
    s = from_flat_state(x)
    k1 = np.empty(12)
    rigid_body_dynamics_nb(s, w, F, M, pp, k1, np.empty(3))
    d = np.empty(6)
    true_lumped_disturbance_nb(
        x, k1, True, u_app, P.packed, d, np.empty(12), np.empty(3), np.empty(3)
    )
    ref = true_lumped_disturbance(x, rotor_sq, u_app, F, M, PLANT, P, True)
    np.testing.assert_allclose(d, ref, rtol=1e-10, atol=1e-10)
    rigid_body_step_nb(
        s, w, F, M, pp, dt, k1, False, NO_DRAG, np.zeros(3), np.zeros(4), plant_work()
    )
    np.testing.assert_allclose(to_flat_state(s), plant.step(rotor_sq, F, M, dt), **TOL)
    # eq. (6) as the plant
    nplant = NominalPlant(PLANT, x)
    u_pl, d_pl = np.empty(4), np.empty(6)
    wrench_to_pseudo_nb(x, w, pp, u_pl, np.empty(3))
    lumped_disturbance_nb(x, F, M, pp, d_pl, np.empty(3))
    xs = x.copy()
    nominal_dynamics_nb(xs, u_pl, d_pl, PLANT.mass, PLANT.gravity, k1)
    true_lumped_disturbance_nb(
        x, k1, False, u_app, P.packed, d, np.empty(12), np.empty(3), np.empty(3)
    )
    ref = true_lumped_disturbance(x, rotor_sq, u_app, F, M, PLANT, P, False)
    np.testing.assert_allclose(d, ref, rtol=1e-10, atol=1e-10)
    nominal_step_nb(xs, u_pl, d_pl, pp, dt, k1, *(np.empty(12) for _ in range(4)))
    np.testing.assert_allclose(xs, nplant.step(rotor_sq, F, M, dt), rtol=1e-10, atol=1e-10)


@settings(deadline=None, max_examples=50)
@given(vec(20, st.floats(-5.0, 5.0)))
def test_flat_map_twin(values):
    sigma = values.reshape(4, 5)
    x, u = np.empty(12), np.empty(4)
    assert flat_to_state_input_nb(sigma, P.mass, P.gravity, x, u)
    xr, ur = flat_to_state_input(sigma, P)
    np.testing.assert_allclose(x, xr, **TOL)
    np.testing.assert_allclose(u, ur, **TOL)


def test_flat_map_twin_reports_the_singularity():
    sigma = np.zeros((4, 5))
    sigma[2, 2] = P.gravity  # free fall
    assert not flat_to_state_input_nb(sigma, P.mass, P.gravity, np.empty(12), np.empty(4))


@settings(deadline=None, max_examples=50)
@given(st.floats(0.0, 8.0), st.integers(0, 3))
def test_reference_twin(t, seed):
    rng = np.random.default_rng(seed)
    coeffs = rng.normal(size=(3, 8, 4)) * 0.3
    plan = Plan(0.0, 6.0, np.array([0.0, 2.0, 4.0, 6.0]), coeffs)
    sig, xr, ur = np.empty((4, 5)), np.empty(12), np.empty(4)
    flag = reference_at_nb(plan.breaks, plan.coeffs, t, P.mass, P.gravity, sig, xr, ur)
    x_ref, u_ref, acc, ref_flag = reference_at(plan, t, P)
    assert flag == ref_flag
    np.testing.assert_allclose(xr, x_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ur, u_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(sig[0:3, 2], acc, rtol=1e-10, atol=1e-10)


def test_reference_twin_holds_hover_where_singular():
    coeffs = np.zeros((1, 8, 4))
    coeffs[0, 0, 0:3] = (1.0, 2.0, -3.0)
    coeffs[0, 2, 2] = P.gravity / 2.0  # z'' = g: free fall
    plan = Plan(0.0, 6.0, np.array([0.0, 6.0]), coeffs)
    sig, xr, ur = np.empty((4, 5)), np.empty(12), np.empty(4)
    flag = reference_at_nb(plan.breaks, plan.coeffs, 0.0, P.mass, P.gravity, sig, xr, ur)
    x_ref, u_ref, _, ref_flag = reference_at(plan, 0.0, P)
    assert flag == ref_flag != 0
    np.testing.assert_allclose(xr, x_ref, **TOL)
    np.testing.assert_allclose(ur, u_ref, **TOL)


@settings(deadline=None, max_examples=50)
@given(states(), states(), vec(6))
def test_chadc_law_and_observer_twins(x, x_ref, xi):
    ctl = CompositeController(PAPER_K, PAPER_L, P, 1e-3)
    x_e = np.empty(12)
    error_state_nb(x, x_ref, x_e)
    np.testing.assert_allclose(x_e, error_state(x, x_ref), **TOL)
    ctl.observer.xi = xi.copy()
    d_hat = np.empty(6)
    observer_estimate_nb(xi, ctl.observer.L, x_e, d_hat)
    np.testing.assert_allclose(d_hat, ctl.observer.estimate(x_e), **TOL)
    u_fb = np.empty(4)
    chadc_feedback_nb(x_e, d_hat, ctl.K, P.mass, P.gravity, u_fb, np.empty(12))
    np.testing.assert_allclose(u_fb, ctl.feedback(x_e, d_hat), **TOL)
    u2, d2 = np.empty(4), np.empty(6)
    feedback_nb(LAW_CHADC, x_e, xi, np.zeros(4), ctl.K, ctl.observer.L, P.mass, P.gravity, u2,
                d2, np.empty(12))  # fmt: skip
    np.testing.assert_allclose(u2, u_fb, **TOL)
    xi_nb = xi.copy()
    observer_step_nb(ctl.observer.Phi, ctl.observer.Gamma, xi_nb, x_e, u_fb, np.empty(6))
    ctl.observer.step(x_e, u_fb)
    np.testing.assert_allclose(xi_nb, ctl.observer.xi, **TOL)
    xi_law = xi.copy()
    law_update_nb(LAW_CHADC, x_e, u_fb, xi_law, np.zeros(4), ctl.observer.Phi,
                  ctl.observer.Gamma, 1e-3, np.empty(6))  # fmt: skip
    np.testing.assert_allclose(xi_law, xi_nb, **TOL)


@settings(deadline=None, max_examples=50)
@given(states(), vec(4))
def test_baseline_law_twins(x_e, integral):
    K = np.random.default_rng(0).normal(size=(4, 16))
    ctl = IntegralHinfController(K, P, 1e-3)
    ctl.integral = integral.copy()
    out = ctl.step(x_e, np.zeros(12), np.array([P.hover_thrust, 0, 0, 0]))
    assert np.isnan(out.d_hat).all()
    u_fb, d_hat = np.empty(4), np.empty(6)
    feedback_nb(LAW_INTEGRAL, x_e, np.zeros(6), integral, K, np.zeros((6, 12)), P.mass,
                P.gravity, u_fb, d_hat, np.empty(12))  # fmt: skip
    assert np.isnan(d_hat).all()
    u2 = np.empty(4)
    integral_feedback_nb(x_e, integral, K, u2)
    np.testing.assert_allclose(u2, u_fb, **TOL)
    xa = np.concatenate([error_state(x_e, np.zeros(12)), integral])
    np.testing.assert_allclose(u_fb, K @ xa, **TOL)
    integ = integral.copy()
    integral_update_nb(integ, error_state(x_e, np.zeros(12)), 1e-3)
    np.testing.assert_allclose(integ, ctl.integral, **TOL)


@pytest.mark.parametrize("law", [LAW_CHADC, LAW_INTEGRAL])
def test_law_update_of_the_other_kinds_leaves_their_state(law):
    xi, integ = np.ones(6), np.ones(4)
    other = LAW_INTEGRAL if law == LAW_CHADC else LAW_CHADC
    law_update_nb(other, np.ones(12), np.ones(4), xi if law == LAW_CHADC else np.ones(6),
                  integ if law == LAW_INTEGRAL else np.ones(4), np.eye(6), np.ones((6, 16)),
                  1e-3, np.empty(6))  # fmt: skip
    assert np.all(xi == 1.0) and np.all(integ == 1.0)


@settings(deadline=None, max_examples=50)
@given(states(), vec(3), vec(4, st.floats(0.0, 1200.0)), vec(4), vec(3), vec(3))
def test_drag_twins_and_the_plant_with_drag(x, wind, speeds, w, F, M):
    w[0] = 4.0 + w[0]
    M = 0.05 * M
    s = from_flat_state(x)
    R = np.empty((3, 3))
    rotation_matrix_nb(x[6], x[7], x[8], R)
    np.testing.assert_allclose(R, rotation_matrix(x[6:9]), **TOL)
    fd = np.empty(6)
    body_drag_nb(s, wind, speeds, DRAG.parasitic, DRAG.rotor, DRAG.positions, fd, R, np.empty(3))
    np.testing.assert_allclose(fd, body_drag(s, wind, speeds, DRAG), **TOL)
    pw, out = plant_work(), np.empty(12)
    plant_derivative_nb(s, w, F, M, PLANT.packed, True, DRAG, wind, speeds, out, pw)
    ref = plant_derivative(s, w, F, M, PLANT, DRAG, wind, speeds)
    np.testing.assert_allclose(out, ref, **TOL)
    held_drag_nb(x, F, M, True, DRAG, wind, speeds, pw)
    f_ref, m_ref = held_drag(x, F, M, DRAG, wind, speeds)
    np.testing.assert_allclose(pw.fm, np.concatenate([f_ref, m_ref]), **TOL)
    # one RK4 step of the rigid body with drag, against the numpy plant
    rotor_sq = np.full(4, 3.0e5)
    wrench = wrench_from_rotors(rotor_sq, PLANT)
    plant = RigidBodyPlant(PLANT, x, DRAG)
    k1 = np.empty(12)
    plant_derivative_nb(s, wrench, F, M, PLANT.packed, True, DRAG, wind, speeds, k1, pw)
    rigid_body_step_nb(s, wrench, F, M, PLANT.packed, 1e-3, k1, True, DRAG, wind, speeds, pw)
    np.testing.assert_allclose(
        to_flat_state(s), plant.step(rotor_sq, F, M, 1e-3, wind, speeds), **TOL
    )


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 9), st.integers(0, 4), states())
def test_sensor_reading_twin(k, delay, x):
    rng = np.random.default_rng(k)
    history = rng.normal(size=(10, 12)) * 0.1
    noise = rng.normal(size=(10, 12)) * 0.01
    dropped = rng.random(10) < 0.2
    faults = np.where(rng.random((10, 12)) < 0.1, np.nan, 0.0)
    bias = rng.normal(size=12) * 0.01
    out = np.empty(12)
    sensor_reading_nb(k, x, history, noise, bias, dropped, faults, delay, out)
    ref = sensor_reading(k, x, history, noise, bias, dropped, faults, delay)
    np.testing.assert_allclose(out, ref, rtol=1e-11, atol=1e-12)
