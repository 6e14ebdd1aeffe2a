"""Inner loop on the linear error model (12): observer convergence, zero steady-state error."""

import numpy as np
import pytest
from scipy.linalg import expm

from cadc import QuadrotorParams
from cadc.flags import StepFlag
from cadc.inner.control import CompositeController, IntegralHinfController
from cadc.inner.synthesis import paper_gains, synthesize_integral_hinf
from cadc.models import hover_linearisation

P = QuadrotorParams()
A, B, Bd = hover_linearisation(P)
DT = 1e-3
D_CONST = np.array([0.8, -0.6, 0.5, 2.0, -1.5, 1.0])  # matched and mismatched


def _rk4_linear(x, u, d):
    f = lambda z: A @ z + B @ u + Bd @ d  # noqa: E731
    k1 = f(x)
    k2 = f(x + DT / 2 * k1)
    k3 = f(x + DT / 2 * k2)
    k4 = f(x + DT * k3)
    return x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _run_chadc(seconds, observer=True, d=D_CONST):
    g = paper_gains(P)
    ctrl = CompositeController(g.K, g.L, P, DT, observer=observer)
    x = np.zeros(12)
    ctrl.observer.reset(x)
    err, est = [], []
    for _ in range(round(seconds / DT)):
        d_hat = ctrl.observer.estimate(x) if observer else np.zeros(6)
        u = ctrl.feedback(x, d_hat)
        ctrl.observer.step(x, u)
        est.append(d_hat)
        err.append(x.copy())
        x = _rk4_linear(x, u, d)
    return np.array(err), np.array(est)


def test_observer_converges_with_the_eigenvalues_of_L_Bd():
    g = paper_gains(P)
    _, est = _run_chadc(3.0)
    t = np.arange(est.shape[0]) * DT
    M = g.L @ Bd
    expected = np.array([D_CONST - expm(-M * tk) @ D_CONST for tk in t[::100]])
    assert np.allclose(est[::100], expected, atol=2e-2 * np.abs(D_CONST).max())
    # time constants: 1 / eig(L Bd): about 1.15 s translational, 0.2 s rotational
    tau = 1.0 / np.sort(np.linalg.eigvals(M).real)
    assert tau[0] == pytest.approx(1 / 0.8585, rel=1e-3)
    assert tau[-1] == pytest.approx(1 / 5.0085, rel=1e-2)


def test_chadc_zero_steady_state_error_for_matched_and_mismatched_disturbances():
    err, est = _run_chadc(25.0)
    outputs = err[-1][[0, 1, 2, 8]]
    assert np.abs(outputs).max() < 1e-4
    assert np.allclose(est[-1], D_CONST, atol=1e-4)


def test_without_the_observer_the_error_stays():
    err, _ = _run_chadc(25.0, observer=False)
    outputs = err[-1][[0, 1, 2, 8]]
    assert np.abs(outputs).max() > 1e-2


def _run_baseline(seconds, gains, d=D_CONST):
    ctrl = IntegralHinfController(gains.K, P, DT)
    x = np.zeros(12)
    out = []
    for _ in range(round(seconds / DT)):
        xa = np.concatenate([x, ctrl.integral])
        u = gains.K @ xa
        ctrl.integral += DT * x[[0, 1, 2, 8]]
        out.append(x[[0, 1, 2, 8]].copy())
        x = _rk4_linear(x, u, d)
    return np.array(out)


def _settling_time(outputs, tol):
    norm = np.abs(outputs).max(axis=1)
    above = np.nonzero(norm > tol)[0]
    return 0.0 if above.size == 0 else (above[-1] + 1) * DT


@pytest.mark.slow
def test_integral_baseline_also_reaches_zero_steady_state_error():
    """Both reach zero error. How fast depends on the baseline's gain budget (measured here:
    1 cm settling CHADC 3.98 s; the baseline with CHADC's largest gain 154, as the simulator
    flies it, 3.28 s; with a region of radius 5 (max |K| 62) 4.32 s) — see the closing note."""
    equal_budget = synthesize_integral_hinf(P, max_gain=154.0, radius=12.0)
    small_region = synthesize_integral_hinf(P)
    chadc, _ = _run_chadc(40.0)
    chadc = chadc[:, [0, 1, 2, 8]]
    for gains in (equal_budget, small_region):
        base = _run_baseline(40.0, gains)
        assert np.abs(base[-1]).max() < 1e-3
        assert np.abs(base[round(2.0 / DT)]).max() > 1e-3  # it does take time
    assert _settling_time(chadc, 1e-2) < _settling_time(_run_baseline(40.0, small_region), 1e-2)
    assert np.abs(equal_budget.K).max() <= 154.0


def test_bad_measurement_is_rejected_not_raised():
    g = paper_gains(P)
    ctrl = CompositeController(g.K, g.L, P, DT)
    x_ref = np.zeros(12)
    u_ref = np.array([P.hover_thrust, 0, 0, 0])
    ctrl.reset(np.zeros(12), x_ref)
    bad = np.zeros(12)
    bad[3] = np.nan
    x_ok = np.zeros(12)
    x_ok[0] = 0.1
    d_hat = ctrl.step(x_ok, x_ref, u_ref).d_hat  # one good step: the observer moves
    xi = ctrl.observer.xi.copy()
    for _ in range(3):
        out = ctrl.step(bad, x_ref, u_ref)
        assert out.flags & StepFlag.MEASUREMENT_REJECTED
        assert np.allclose(out.u_commanded, u_ref)
        np.testing.assert_array_equal(ctrl.observer.xi, xi)  # the observer is held
        np.testing.assert_array_equal(out.d_hat, d_hat)  # and reports its last estimate
    base = IntegralHinfController(synthesize_integral_hinf(P).K, P, DT)
    base.step(x_ok, x_ref, u_ref)
    integral = base.integral.copy()
    assert integral[0] != 0.0
    for _ in range(3):
        out = base.step(bad, x_ref, u_ref)
        assert out.flags & StepFlag.MEASUREMENT_REJECTED
        assert np.allclose(out.u_commanded, u_ref)
        np.testing.assert_array_equal(base.integral, integral)  # the integral is held


def test_saturated_input_is_what_the_observer_sees():
    g = paper_gains(P)
    ctrl = CompositeController(g.K, g.L, P, DT)
    x = np.zeros(12)
    ctrl.reset(x, x)
    u_ref = np.array([40.0, 0, 0, 0])  # beyond the rotors
    out = ctrl.step(x, x, u_ref)
    assert out.flags & StepFlag.SATURATED
    assert out.u_applied[0] == pytest.approx(P.max_thrust)
