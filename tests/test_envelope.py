"""The envelope scheme's mechanisms, each on its own: the exact maps and their twins, law (44)
to first order at hover, the tilt limit, the attitude-first allocation, anti-windup, the
recovery mode and the local-stability certificate over the envelope."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import fsolve

from cadc import QuadrotorParams
from cadc.flags import FLAG_RECOVERY, FLAG_SATURATED
from cadc.flat.flatness import (
    attitude_for_acceleration,
    attitude_for_acceleration_nb,
    flat_to_state_input,
    thrust_acceleration,
    thrust_acceleration_nb,
)
from cadc.indices import DPHI, DTHETA, PHI, THETA
from cadc.inner.control import CompositeController, IntegralHinfController, error_state
from cadc.inner.envelope import (
    envelope_feedback,
    envelope_feedback_nb,
    envelope_gains,
    observer_mismatch,
    observer_mismatch_nb,
)
from cadc.inner.synthesis.files import shipped_gains
from cadc.models.actuators import (
    prioritised_rotors,
    prioritised_rotors_nb,
    rotor_speeds_squared,
    wrench_from_rotors,
)
from cadc.models.linearisation import hover_linearisation
from cadc.models.nominal import nominal_dynamics

P = QuadrotorParams()
M, G = P.mass, P.gravity
CHADC = shipped_gains("chadc", P)
HINF = shipped_gains("hinf-integral", P)
EG = envelope_gains(CHADC.K, 60.0, 75.0, 2.0)
EG_HINF = envelope_gains(HINF.K, 60.0, 75.0, 2.0)

angles = st.floats(-0.7, 0.7)
small = st.floats(-1.0, 1.0)


def _pair(phi: float, theta: float, thrust: float) -> tuple[np.ndarray, np.ndarray]:
    """A steady reference pair at attitude (phi, theta) and thrust [N]."""
    x_ref = np.zeros(12)
    x_ref[PHI], x_ref[THETA] = phi, theta
    return x_ref, np.array([thrust, 0.0, 0.0, 0.0])


# -- the exact maps --------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-8.0, 8.0), min_size=3, max_size=3))
def test_attitude_for_acceleration_is_the_flat_map_and_inverts_thrust_acceleration(a):
    a = np.array(a)
    phi, theta, f = attitude_for_acceleration(a, G, math.tan(math.radians(89.0)), 1e-6)
    if a[2] - G > -1e-6 or np.hypot(a[0], a[1]) > math.tan(math.radians(89.0)) * (G - a[2]):
        return  # limited: checked below
    sigma = np.zeros((4, 5))
    sigma[0:3, 2] = a
    x, u = flat_to_state_input(sigma, P)
    assert phi == pytest.approx(x[PHI], abs=1e-12)
    assert theta == pytest.approx(x[THETA], abs=1e-12)
    assert M * np.linalg.norm(f) == pytest.approx(u[0], rel=1e-12)
    # round trip: the thrust along that attitude flies a
    np.testing.assert_allclose(thrust_acceleration(phi, theta, u[0], M, G), a, atol=1e-12)


def test_attitude_for_acceleration_limits_tilt_and_keeps_the_force_upward():
    tan60 = math.tan(math.radians(60.0))
    phi, theta, f = attitude_for_acceleration(np.array([30.0, -20.0, 0.0]), G, tan60, 2.0)
    tilt = math.acos(math.cos(phi) * math.cos(theta))
    assert tilt == pytest.approx(math.radians(60.0), abs=1e-12)
    assert np.hypot(f[0], f[1]) == pytest.approx(tan60 * G, rel=1e-12)
    # the horizontal direction is kept
    assert f[1] / f[0] == pytest.approx(-20.0 / 30.0, rel=1e-12)
    # free fall asked for: the vertical force stays at the floor, never inverted
    _, _, f = attitude_for_acceleration(np.array([0.0, 0.0, 25.0]), G, tan60, 2.0)
    assert f[2] == pytest.approx(-2.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-30.0, 30.0), min_size=3, max_size=3), angles, angles, st.floats(0, 20))
def test_flat_twins(a, phi, theta, thrust):
    a = np.array(a)
    out = np.empty(3)
    thrust_acceleration_nb(phi, theta, thrust, M, G, out)
    np.testing.assert_allclose(out, thrust_acceleration(phi, theta, thrust, M, G), atol=1e-12)
    f_nb = np.empty(3)
    ph, th = attitude_for_acceleration_nb(a, G, 1.7, 2.0, f_nb)
    ph0, th0, f0 = attitude_for_acceleration(a, G, 1.7, 2.0)
    assert (ph, th) == pytest.approx((ph0, th0), abs=1e-12)
    np.testing.assert_allclose(f_nb, f0, atol=1e-12)


# -- the law ---------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.lists(small, min_size=12, max_size=12),
    st.lists(small, min_size=6, max_size=6),
    angles,
    angles,
    st.floats(2.0, 9.0),
    st.lists(st.floats(-3, 3), min_size=4, max_size=4),
    st.floats(-1.6, 1.6),
)
def test_envelope_twin(e, d, phi_r, theta_r, thrust, integral, tilt):
    x_ref, u_ref = _pair(phi_r, theta_r, thrust)
    x = x_ref + np.array(e)
    x[THETA] = tilt  # sometimes beyond the recovery bound
    x_e = error_state(x, x_ref)
    d_hat = np.array(d) * 5.0
    for K, eg, xa in (
        (CHADC.K, EG, x_e),
        (HINF.K, EG_HINF, np.concatenate([x_e, integral])),
    ):
        u0, flags0 = envelope_feedback(x, x_ref, u_ref, xa, d_hat, K, eg, M, G)
        u1 = np.empty(4)
        pv = np.zeros(16)
        pv[: eg.pv.size] = eg.pv
        flags1 = envelope_feedback_nb(x, x_ref, u_ref, xa, xa.size, d_hat, K, eg.S, pv, eg.e,
                                      M, G, u1, np.empty(16), np.empty(12))  # fmt: skip
        assert flags1 == flags0
        np.testing.assert_allclose(u1, u0, rtol=1e-12, atol=1e-9)
    mis, tmp = np.empty(3), np.empty(3)
    observer_mismatch_nb(x, x_ref, u_ref, thrust * 1.1, M, G, mis, tmp)
    np.testing.assert_allclose(
        mis, observer_mismatch(x, x_ref, u_ref, thrust * 1.1, M, G), atol=1e-12
    )


def _linear_law(x_e: np.ndarray, d_hat: np.ndarray) -> np.ndarray:
    """Law (44) of the paper, on the same gains."""
    ctl = CompositeController(CHADC.K, CHADC.L, P, 1e-3)
    return ctl.feedback(x_e, d_hat)


@pytest.mark.parametrize("seed", range(5))
def test_envelope_law_is_law_44_to_first_order_at_hover(seed):
    """The difference to law (44) shrinks as the square of the perturbation (ratio ~100 for a
    perturbation 10 times smaller): the synthesis' certificate at hover applies."""
    rng = np.random.default_rng(seed)
    direction_e, direction_d = rng.normal(size=12), rng.normal(size=6)
    x_ref, u_ref = _pair(0.0, 0.0, M * G)
    gaps = []
    for eps in (1e-2, 1e-3):
        x_e, d_hat = eps * direction_e, eps * direction_d
        x = x_ref + x_e
        u_env, flags = envelope_feedback(x, x_ref, u_ref, x_e, d_hat, CHADC.K, EG, M, G)
        assert flags == 0
        gaps.append(np.abs(u_env - _linear_law(x_e, d_hat)).max())
    assert gaps[1] < 0.03 * gaps[0]
    assert gaps[1] < 1e-3


def test_envelope_law_is_exact_on_a_tilted_plan_and_cancels_the_estimated_force():
    """On a plan tilted 40 deg, with the vehicle on it and no estimate, nothing is added; with
    an estimated force, the thrust along the shifted attitude flies a_ref - d_hat exactly."""
    sigma = np.zeros((4, 5))
    sigma[0, 2], sigma[1, 2] = -6.0, 4.0  # a steady turn
    x_ref, u_ref = flat_to_state_input(sigma, P)
    u_fb, _ = envelope_feedback(x_ref, x_ref, u_ref, np.zeros(12), np.zeros(6), CHADC.K, EG, M, G)
    np.testing.assert_allclose(u_fb, 0.0, atol=1e-12)
    d_hat = np.array([2.0, -1.5, 0.7, 0.3, -0.2, 0.1])
    a0 = thrust_acceleration(x_ref[PHI], x_ref[THETA], u_ref[0], M, G) - d_hat[:3]
    phi0, theta0, _ = attitude_for_acceleration(a0, G, EG.e[0], EG.e[1])
    x = x_ref.copy()
    x[PHI], x[THETA] = phi0, theta0
    u_fb, _ = envelope_feedback(x, x_ref, u_ref, error_state(x, x_ref), d_hat, CHADC.K, EG, M, G)
    np.testing.assert_allclose(
        thrust_acceleration(phi0, theta0, u_ref[0] + u_fb[0], M, G), a0, atol=1e-9
    )
    np.testing.assert_allclose(u_fb[1:], -d_hat[3:], atol=1e-9)  # matched channels cancelled


def test_the_position_feedback_cannot_tilt_past_the_limit():
    x_ref, u_ref = _pair(0.0, 0.0, M * G)
    x_e = np.zeros(12)
    x_e[0] = 50.0  # far north of the plan
    u_fb, _ = envelope_feedback(x_ref + x_e, x_ref, u_ref, x_e, np.zeros(6), CHADC.K, EG, M, G)
    assert u_fb[2] > 0.0  # level: pitch up, to fly south, back to the plan
    x = x_ref + x_e
    x[THETA] = math.radians(60.0)
    u_at_limit, _ = envelope_feedback(x, x_ref, u_ref, x_e, np.zeros(6), CHADC.K, EG, M, G)
    assert abs(u_at_limit[2]) < 1e-9  # on the limit: no further pitch asked
    x[THETA] = math.radians(65.0)
    u_past, _ = envelope_feedback(x, x_ref, u_ref, x_e, np.zeros(6), CHADC.K, EG, M, G)
    assert u_past[2] < 0.0  # past it: pitched back


def test_recovery_levels_first_and_is_flagged():
    x_ref, u_ref = _pair(0.0, 0.2, M * G)
    x = x_ref.copy()
    x[THETA] = math.radians(80.0)
    x[DTHETA] = 2.0
    x_e = error_state(x, x_ref)
    u_fb, flags = envelope_feedback(x, x_ref, u_ref, x_e, np.zeros(6), CHADC.K, EG, M, G)
    assert flags == FLAG_RECOVERY
    assert u_fb[2] < 0.0  # pitch down towards level
    # the thrust is the plan's vertical force, level, projected on the tilted body axis
    a_z = thrust_acceleration(0.0, 0.2, M * G, M, G)[2]
    expected = M * (G - a_z) * math.cos(math.radians(80.0))
    assert u_ref[0] + u_fb[0] == pytest.approx(expected, rel=1e-9)
    # the same law inside the recovery bound is not flagged
    x[THETA] = math.radians(70.0)
    assert envelope_feedback(x, x_ref, u_ref, error_state(x, x_ref), np.zeros(6), CHADC.K, EG,
                             M, G)[1] == 0  # fmt: skip
    # rates: in recovery the law damps the body's rate itself, not its error to the plan
    x[THETA], x[DPHI] = math.radians(80.0), 0.0
    base = envelope_feedback(x, x_ref, u_ref, error_state(x, x_ref), np.zeros(6), CHADC.K, EG,
                             M, G)[0]  # fmt: skip
    x_ref2 = x_ref.copy()
    x_ref2[DTHETA] = 1.0
    moved = envelope_feedback(x, x_ref2, u_ref, error_state(x, x_ref2), np.zeros(6), CHADC.K,
                              EG, M, G)[0]  # fmt: skip
    assert moved[2] == pytest.approx(base[2], abs=1e-9)


# -- the allocation --------------------------------------------------------------------------

W2 = P.max_rotor_speed**2


def _wrench(thrust: float, tx: float, ty: float, tz: float) -> np.ndarray:
    return np.array([thrust, tx, ty, tz])


def test_allocation_keeps_every_torque_and_gives_up_thrust_first():
    w = _wrench(0.98 * P.max_thrust, 0.05, -0.04, 0.002)
    assert rotor_speeds_squared(w, P).max() > W2  # plain allocation would saturate
    out = prioritised_rotors(w, P)
    assert out.min() >= 0.0 and out.max() <= W2
    got = wrench_from_rotors(out, P)
    np.testing.assert_allclose(got[1:], w[1:], rtol=1e-12)  # torques kept
    assert got[0] < w[0]  # the collective gave way
    clipped = wrench_from_rotors(np.clip(rotor_speeds_squared(w, P), 0, W2), P)
    assert abs(clipped[1] - w[1]) > 1e-3 or abs(clipped[2] - w[2]) > 1e-3  # clipping doesn't


def test_allocation_gives_up_yaw_before_roll_and_pitch():
    w = _wrench(P.hover_thrust, 0.2, 0.15, 0.5)
    out = prioritised_rotors(w, P)
    got = wrench_from_rotors(out, P)
    assert out.min() >= -1e-9 and out.max() <= W2 * (1 + 1e-12)
    np.testing.assert_allclose(got[1:3], w[1:3], rtol=1e-9)
    assert 0.0 <= got[3] < w[3]


def test_allocation_scales_roll_and_pitch_together_when_they_alone_exceed():
    w = _wrench(P.hover_thrust, 3.0, -1.5, 0.1)
    out = prioritised_rotors(w, P)
    got = wrench_from_rotors(out, P)
    assert got[1] / got[2] == pytest.approx(w[1] / w[2], rel=1e-9)  # direction kept
    assert 0.0 <= got[3] <= w[3] + 1e-12  # yaw only where it fits beside them
    assert out.max() - out.min() == pytest.approx(W2, rel=1e-9)  # the whole range used


def test_allocation_is_plain_mixing_inside_the_range():
    w = _wrench(P.hover_thrust, 0.01, -0.02, 0.001)
    np.testing.assert_allclose(prioritised_rotors(w, P), rotor_speeds_squared(w, P), rtol=1e-12)


@settings(max_examples=80, deadline=None)
@given(st.floats(0, 25), st.floats(-3, 3), st.floats(-3, 3), st.floats(-0.5, 0.5))
def test_allocation_twin(t, a, b, c):
    w = _wrench(t, a, b, c)
    out = np.empty(4)
    prioritised_rotors_nb(w, P.packed, out)
    np.testing.assert_allclose(out, prioritised_rotors(w, P), rtol=1e-12, atol=1e-6)
    assert out.min() >= 0.0 and out.max() <= W2


# -- anti-windup -----------------------------------------------------------------------------


def test_the_baseline_integrates_only_while_the_rotors_follow():
    ctl = IntegralHinfController(HINF.K, P, 1e-3, envelope=EG_HINF)
    x_ref, u_ref = _pair(0.0, 0.0, M * G)
    x = x_ref.copy()
    x[0] = 0.1  # a small error: the rotors follow
    out = ctl.step(x, x_ref, u_ref)
    assert not out.flags & FLAG_SATURATED
    np.testing.assert_allclose(ctl.integral, [1e-4, 0, 0, 0])
    x[0] = 30.0  # a large one with a fast climb asked: the rotors saturate
    x[5] = 20.0
    before = ctl.integral.copy()
    out = ctl.step(x, x_ref, u_ref)
    assert out.flags & FLAG_SATURATED
    np.testing.assert_array_equal(ctl.integral, before)
    # the paper's linear scheme integrates regardless (no anti-windup there)
    lin = IntegralHinfController(HINF.K, P, 1e-3)
    out = lin.step(x, x_ref, u_ref)
    assert out.flags & FLAG_SATURATED and lin.integral[0] == pytest.approx(0.03)


def test_the_observer_learns_from_the_applied_input():
    """Saturated: the observer is stepped with what the rotors applied, not what was asked."""
    x_ref, u_ref = _pair(0.0, 0.0, M * G)
    x = x_ref.copy()
    x[0], x[5] = 30.0, 20.0
    a = CompositeController(CHADC.K, CHADC.L, P, 1e-3, envelope=EG)
    out = a.step(x, x_ref, u_ref)
    assert out.flags & FLAG_SATURATED
    b = CompositeController(CHADC.K, CHADC.L, P, 1e-3, envelope=EG)
    b.observer.step(error_state(x, x_ref), out.u_applied - u_ref)
    b.observer.correct(observer_mismatch(x, x_ref, u_ref, float(out.u_applied[0]), M, G))
    np.testing.assert_allclose(a.observer.xi, b.observer.xi, rtol=1e-12)


# -- the certificate over the envelope --------------------------------------------------------


def _closed_loop(scheme: str, plant: QuadrotorParams, a_plan: np.ndarray, d_ext: np.ndarray):
    """Continuous closed loop of eq. (6) (``plant``), the law and the observer (38), in the
    error coordinates of a plan with constant acceleration ``a_plan``; state [x_e (12), xi]."""
    sigma = np.zeros((4, 5))
    sigma[0:3, 2] = a_plan
    x_ref, u_ref = flat_to_state_input(sigma, P)
    A, B, Bd = hover_linearisation(P)
    L, K = CHADC.L, CHADC.K
    lin = CompositeController(K, L, P, 1e-3)

    def f(z: np.ndarray) -> np.ndarray:
        x_e, xi = z[:12], z[12:]
        x = x_ref + x_e
        d_hat = xi + L @ x_e
        if scheme == "envelope":
            u_fb, _ = envelope_feedback(x, x_ref, u_ref, x_e, d_hat, K, EG, M, G)
        else:
            u_fb = lin.feedback(x_e, d_hat)
        u = u_ref + u_fb
        xdot = nominal_dynamics(x, u, d_ext, plant)
        model = A @ x_e + B @ u_fb
        if scheme == "envelope":
            model[3:6] += observer_mismatch(x, x_ref, u_ref, float(u[0]), M, G)
        xi_dot = -L @ Bd @ d_hat - L @ model
        e_dot = xdot.copy()
        e_dot[3:6] -= a_plan
        return np.concatenate([e_dot, xi_dot])

    return f


def _max_real_eigenvalue(f, n=18) -> float:
    z0 = fsolve(f, np.zeros(n), xtol=1e-13)
    if np.abs(f(z0)).max() > 1e-8:
        return math.inf  # no equilibrium near the plan
    J = np.empty((n, n))
    h = 1e-6
    for j in range(n):
        dz = np.zeros(n)
        dz[j] = h
        J[:, j] = (f(z0 + dz) - f(z0 - dz)) / (2 * h)
    return float(np.linalg.eigvals(J).real.max())


def test_the_envelope_law_is_locally_stable_over_the_envelope():
    """At random points of the envelope (plan tilt to 40 deg, a constant force and torque, the
    two together asking at most 45 deg, plant mass and inertia +-20 %) the closed loop of eq.
    (6), the envelope law and the observer has an equilibrium on the plan, and it is stable:
    every eigenvalue of its Jacobian (central differences) has a real part below -1 1/s
    (measured: worst -1.49 over 37 points). Law (44) on the same gains and points is not:
    at some its equilibrium is unstable (measured: worst +0.40)."""
    rng = np.random.default_rng(2026)
    worst = {"envelope": -math.inf, "linear": -math.inf}
    points = 0
    for _ in range(40):
        tilt_plan = math.radians(rng.uniform(0, 40))
        heading = rng.uniform(0, 2 * math.pi)
        a_plan = np.array([math.cos(heading), math.sin(heading), 0.0]) * G * math.tan(tilt_plan)
        a_plan[2] = rng.uniform(-2.0, 2.0)
        d_ext = np.zeros(6)
        d_ext[0:3] = rng.normal(size=3) * 1.5
        d_ext[3:6] = rng.normal(size=3) * 2.0
        total = a_plan - d_ext[0:3]
        if math.degrees(math.atan2(np.hypot(total[0], total[1]), G - total[2])) > 45.0:
            continue
        scale_m, scale_j = rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2, size=3)
        plant = QuadrotorParams(mass=M * scale_m, inertia=tuple(np.array(P.inertia) * scale_j))
        points += 1
        for scheme in worst:
            f = _closed_loop(scheme, plant, a_plan, d_ext)
            worst[scheme] = max(worst[scheme], _max_real_eigenvalue(f))
    assert points >= 30
    assert worst["envelope"] < -1.0
    assert worst["linear"] > 0.0


# -- the disturbance-aware rows --------------------------------------------------------------


def _step_mpc(rows: bool):
    from cadc.outer.mpc import FlatnessMPC
    from cadc.references import StepReference
    from cadc.settings import MpcSettings

    settings = MpcSettings(disturbance_rows=rows, feedback_margin_deg=5.0, disturbance_step=10.0)
    ref = StepReference(position=(20.0, 0.0, 0.0), yaw_deg=0.0, at=0.0)
    return FlatnessMPC(settings, P, ref)


def test_the_rows_bound_what_the_vehicle_flies_against_the_estimated_force():
    """A 20 m step north with a 3 m/s^2 force estimate from the north (a head wind): the plan's
    acceleration minus the estimate stays in set (20) at the planned bound (40 deg) on a 1 ms
    grid; the plan without the estimate's rows asks for more than that bound against it."""
    from cadc.outer.rows import constraint_rows, constraint_violation

    d_hat = np.array([-3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    x0 = np.zeros(12)
    times = np.arange(0.0, 1.0, 1e-3)
    out = {}
    for rows in (True, False):
        mpc = _step_mpc(rows)
        mpc.set_disturbance(d_hat)
        res = mpc.step(0.0, x0, P.hover_thrust)
        assert res.status.value == "optimal"
        acc = np.array([res.plan.evaluate(t)[0:3, 2] for t in times])
        out[rows] = constraint_violation(acc - d_hat[:3], mpc.settings, P).max()
        if rows:
            np.testing.assert_allclose(mpc.shift, d_hat[:3])
            C, b = constraint_rows(mpc.settings, P)
            np.testing.assert_allclose(mpc._b6, b + C[:, :3] @ d_hat[:3])
    assert out[True] < 1e-6
    assert out[False] > 0.5


def test_the_shift_is_rate_limited_and_keeps_hover_inside_every_row():
    from cadc.outer.mpc import HOVER_SLACK, FlatnessMPC
    from cadc.outer.rows import constraint_rows
    from cadc.references import StepReference
    from cadc.settings import MpcSettings

    mpc = FlatnessMPC(MpcSettings(disturbance_step=1.0), P, StepReference(position=(0, 0, 0)))
    off = FlatnessMPC(MpcSettings(disturbance_rows=False), P, StepReference(position=(0, 0, 0)))
    off.set_disturbance(np.array([4.0, 0.0, 0.0, 0, 0, 0]))
    np.testing.assert_array_equal(off.shift, 0.0)  # the paper's rows: never shifted
    mpc.set_disturbance(np.array([4.0, 0.0, 0.0, 0, 0, 0]))
    np.testing.assert_allclose(mpc.shift, [1.0, 0.0, 0.0])  # one step of 1 m/s^2
    mpc.set_disturbance(np.array([np.nan, 0.0, 0.0, 0, 0, 0]))  # no estimate: held
    np.testing.assert_allclose(mpc.shift, [1.0, 0.0, 0.0])
    for _ in range(40):
        mpc.set_disturbance(np.array([30.0, 0.0, 0.0, 0, 0, 0]))  # beyond what hover allows
    C, b = constraint_rows(mpc.settings, P)
    rest = b + C[:, :3] @ mpc.shift  # the rows' slack at zero acceleration
    assert rest.min() == pytest.approx(HOVER_SLACK, rel=1e-9)


def test_with_a_moving_estimate_every_plan_keeps_its_shifted_set_and_the_start_moves_little():
    """The recursive argument with a moving disturbance term: the 300 m step north re-planned
    eight times on its own plan while the force estimate swings between -4 and +3 m/s^2
    (north) and 1.5 m/s^2 east. Every plan keeps the rows shifted by that re-plan's estimate
    on the 1 ms grid of its flown interval, no re-plan fails, and a start is projected by at
    most what the shift moved (sqrt(1 + t^2) disturbance_step)."""
    from cadc.outer.mpc import FlatnessMPC, MpcStatus
    from cadc.outer.rows import constraint_rows
    from cadc.references import StepReference
    from cadc.settings import MpcSettings

    settings = MpcSettings(disturbance_step=1.0)
    mpc = FlatnessMPC(settings, P, StepReference(position=(300.0, 0.0, -5.0)))
    C, b = constraint_rows(settings, P)
    x0 = np.zeros(12)
    estimates = [-4.0, -4.0, 3.0, 3.0, 0.0, 3.0, -4.0, 0.0]
    bound = math.sqrt(1.0 + settings.plan_tan_tilt**2) * settings.disturbance_step
    for k, dx in enumerate(estimates):
        t = float(k)
        mpc.set_disturbance(np.array([dx, 1.5, 0.0, 0, 0, 0]))
        res = mpc.step(t, x0, P.hover_thrust)
        assert res.status in (MpcStatus.OPTIMAL, MpcStatus.RELAXED) and not res.fallback
        assert res.start_violation <= bound + 1e-9
        grid = t + np.arange(0.0, 1.0, 1e-3)
        acc = np.array([res.plan.evaluate(s)[0:3, 2] for s in grid])
        excess = (acc - mpc.shift) @ C[:, :3].T - b
        assert excess.max() <= 1e-6, (k, excess.max())
    assert mpc.stats.failures == 0


def test_the_300_m_step_flies_with_cadc_s_defaults():
    """The 300 m step (climbing to 5 m up) with every default: the plan dives at its thrust
    floor and swings its pitch from -40 to +40 deg; the envelope law flies it as planned."""
    from cadc import simulate
    from cadc.scenario import Scenario

    sc = Scenario.model_validate(
        {"name": "step300", "duration": 40.0,
         "reference": {"kind": "step", "position": [300.0, 0.0, -5.0]}}
    )  # fmt: skip
    r = simulate(sc)
    m = r.metrics
    assert r.status.value == "completed", r.message
    assert m.tracking_rmse_m < 0.05
    assert m.tilt_within_bound_fraction == 1.0
    assert m.mpc.failures == 0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-6, 6), min_size=3, max_size=3),
    st.lists(st.floats(-30, 30), min_size=3, max_size=3),
    st.floats(0.1, 5.0),
)
def test_the_compiled_shift_is_next_shift_and_shifted_bounds(shift, target, step):
    from cadc.outer.rows import constraint_rows, next_shift, shift_rows_nb, shifted_bounds
    from cadc.settings import MpcSettings

    C, b = constraint_rows(MpcSettings(), P)
    C_rows = np.ascontiguousarray(C[[0, 3, 4, 5, 1, 2, 0]][:, :3])
    b_rows = b[[0, 3, 4, 5, 1, 2, 0]] - 1e-6
    s0 = np.array(shift)
    want = next_shift(s0, np.array(target + [0.0] * 3), C, b, step, 1.0)
    # the live bounds start at the shift s0
    s, b6, br = s0.copy(), shifted_bounds(C, b, s0), b_rows + C_rows @ s0
    moved = shift_rows_nb(s, np.array(target), np.ascontiguousarray(C), b, b6, C_rows, b_rows,
                          br, step, 1.0)  # fmt: skip
    np.testing.assert_allclose(s, want, rtol=1e-12, atol=1e-12)
    assert moved == (not np.allclose(want, s0, rtol=0, atol=0))
    np.testing.assert_allclose(b6, shifted_bounds(C, b, want), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(br, b_rows + C_rows @ want, rtol=1e-12, atol=1e-12)


def test_reset_disturbance_puts_the_rows_back_as_a_new_mpc_s():
    from cadc.outer.mpc import FlatnessMPC
    from cadc.references import StepReference
    from cadc.settings import MpcSettings

    ref = StepReference(position=(0, 0, 0))
    new = FlatnessMPC(MpcSettings(), P, ref)
    mpc = FlatnessMPC(MpcSettings(), P, ref)
    assert mpc._shifted.reset() is False  # nothing had moved
    mpc.set_disturbance(np.array([2.0, -1.0, 0.5, 0, 0, 0]))
    mpc.step(0.0, np.zeros(12), P.hover_thrust)  # a plan on the shifted rows
    assert np.any(mpc._b6 != new._b6) and np.any(mpc._shifted.b_rows != new._shifted.b_rows)
    mpc._relaxer = "a relaxer built on the shifted rows"
    mpc.reset_disturbance()
    np.testing.assert_array_equal(mpc.shift, 0.0)
    np.testing.assert_array_equal(mpc._b6, new._b6)
    np.testing.assert_array_equal(mpc._shifted.b_rows, new._shifted.b_rows)
    np.testing.assert_array_equal(mpc._shifted._target, 0.0)
    assert mpc._shifted.b6 is mpc._b6  # the live arrays, refilled in place
    assert mpc._relaxer is None
    mpc._relaxer = "kept"
    mpc.reset_disturbance()  # unshifted already: the relaxer still holds
    assert mpc._relaxer == "kept"
    # the first step after it moves the shift from zero, as a new MPC's first step does
    d = np.array([3.0, 0.0, 0.0, 0, 0, 0])
    mpc.set_disturbance(d)
    new.set_disturbance(d)
    np.testing.assert_array_equal(mpc.shift, new.shift)
    np.testing.assert_array_equal(mpc._b6, new._b6)
