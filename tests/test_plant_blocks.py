"""Drag, motors and sensors (cadc.models.drag/motors/sensors): laws and numba twins."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import QuadrotorParams
from cadc.models.drag import (
    HUMMINGBIRD_PARASITIC,
    HUMMINGBIRD_ROTOR,
    DragModel,
    airspeed_body,
    airspeed_body_nb,
    body_drag,
    drag_wrench,
    drag_wrench_nb,
    rotor_positions,
)
from cadc.models.motors import motor_step, motor_step_nb, thrust_scales_at, thrust_scales_at_nb
from cadc.models.rotation import euler_rate_matrix, rotation_matrix
from cadc.models.sensors import (
    channel_faults,
    dropouts,
    measure,
    measure_nb,
    measure_series,
    sensor_noise,
    sensor_reading,
)

TOL = 1e-12
num = st.floats(-30.0, 30.0, allow_nan=False)
vec = lambda n, s=num: st.lists(s, min_size=n, max_size=n).map(np.array)  # noqa: E731
angles = st.floats(-1.3, 1.3)
rotor_speeds = vec(4, st.floats(0.0, 1200.0))
C = np.array(HUMMINGBIRD_PARASITIC)
K = np.array(HUMMINGBIRD_ROTOR)
POS = rotor_positions(0.22)


# -- drag ------------------------------------------------------------------------------------------


def test_rotor_positions_match_the_mixing():
    """r_i x (0, 0, -rho) must be the torque column of rotor i in cadc's mixing matrix."""
    p = QuadrotorParams()
    for i, r in enumerate(rotor_positions(p.arm_length)):
        torque = np.cross(r, [0.0, 0.0, -p.thrust_coefficient])
        np.testing.assert_allclose(torque[:2], p.mixing[1:3, i], atol=1e-15)


@settings(deadline=None)
@given(eta=vec(3, angles), v=vec(3), w=vec(3))
def test_airspeed_is_body_frame_relative_velocity(eta, v, w):
    R = rotation_matrix(eta)
    va = airspeed_body(R, v, w)
    np.testing.assert_allclose(R @ va, v - w, atol=1e-12)
    np.testing.assert_allclose(airspeed_body_nb(R, v, w, np.empty(3)), va, rtol=TOL, atol=TOL)


@settings(deadline=None)
@given(va=vec(3), om=vec(3, st.floats(-10, 10)), speeds=rotor_speeds)
def test_drag_twin(va, om, speeds):
    np.testing.assert_allclose(
        drag_wrench_nb(va, om, speeds, C, K, POS, np.empty(6)),
        drag_wrench(va, om, speeds, C, K, POS),
        rtol=TOL,
        atol=TOL,
    )


@given(om=vec(3, st.floats(-10, 10)), speeds=rotor_speeds)
def test_no_drag_in_still_air_without_rotation(om, speeds):
    np.testing.assert_array_equal(drag_wrench(np.zeros(3), np.zeros(3), speeds, C, K, POS), 0.0)
    # spinning in still air: the hubs move, so there is drag, but no net force (symmetric layout)
    np.testing.assert_allclose(
        drag_wrench(np.zeros(3), om, speeds * 0 + 600, C, K, POS)[:3], 0, atol=1e-12
    )


@given(va=vec(3), speeds=rotor_speeds)
def test_drag_opposes_the_airspeed(va, speeds):
    F = drag_wrench(va, np.zeros(3), speeds, C, K, POS)[:3]
    assert F @ va <= 0.0
    assert np.all(F * va <= 1e-15)  # every body component opposes (diagonal c and k)


@given(va=vec(3), om=vec(3, st.floats(-10, 10)), speeds=rotor_speeds)
def test_drag_is_dissipative(va, om, speeds):
    """Power F.v_a + M.Omega = sum_i H_i . v_a,i <= 0: drag never feeds energy in."""
    wrench = drag_wrench(va, om, speeds, C, K, POS)
    assert wrench[:3] @ va + wrench[3:] @ om <= 1e-12


def test_drag_by_hand_at_hover():
    speeds = np.full(4, 639.0)  # about hover for 0.5 kg at rho = 3e-6
    va = np.array([4.0, 0.0, 0.0])
    F = drag_wrench(va, np.zeros(3), speeds, C, K, POS)
    assert F[0] == pytest.approx(-(C[0] * 16.0 + 4 * 639.0 * K[0] * 4.0))
    # symmetric, the hubs in the plane of the centre of mass: no side force and no moment either
    np.testing.assert_allclose(F[1:], 0.0, atol=1e-15)


def test_hubs_lie_in_the_rotor_plane_at_the_arm_length():
    pos = rotor_positions(0.22)
    np.testing.assert_array_equal(pos[:, 2], 0.0)
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), 0.22, rtol=1e-15)
    # a climb through still air (axial airspeed -3 m/s) with rotor 3 spinning faster: parasitic
    # plus inflow drag down, and the extra inflow drag of the hub ahead pitches the nose down by
    # ell k_z (omega_3 - omega_1) |v_z| (by hand)
    speeds = np.array([600.0, 600.0, 700.0, 600.0])
    W = drag_wrench(np.array([0.0, 0.0, -3.0]), np.zeros(3), speeds, C, K, POS)
    np.testing.assert_allclose(W[2], C[2] * 9.0 + K[2] * 3.0 * speeds.sum(), rtol=1e-14)
    np.testing.assert_allclose(W[3:], [0.0, -0.22 * K[2] * 3.0 * 100.0, 0.0], atol=1e-16)


def test_body_drag_is_the_drag_of_the_body_airspeed_and_rates():
    """body_drag(s) = drag_wrench(R(eta)^T (v - w), Omega) with R written out (Ry Rx Rz)."""
    drag = DragModel(C, K, POS)
    s = np.array([1.0, 2.0, -3.0, 4.0, -1.0, 0.5, 0.2, -0.3, 0.7, 0.4, -0.6, 0.9])
    wind, speeds = np.array([-2.0, 3.0, 0.5]), np.array([610.0, 650.0, 590.0, 700.0])
    f, t, p = s[6:9]
    Rx = np.array([[1, 0, 0], [0, math.cos(f), -math.sin(f)], [0, math.sin(f), math.cos(f)]])
    Ry = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
    Rz = np.array([[math.cos(p), -math.sin(p), 0], [math.sin(p), math.cos(p), 0], [0, 0, 1]])
    va = (Ry @ Rx @ Rz).T @ (s[3:6] - wind)
    np.testing.assert_allclose(
        body_drag(s, wind, speeds, drag), drag_wrench(va, s[9:12], speeds, C, K, POS), rtol=1e-13
    )


# -- motors ----------------------------------------------------------------------------------------


def test_step_response_reaches_63_percent_at_tau():
    tau, dt = 0.03, 0.001
    w = np.zeros(4)
    for _ in range(round(tau / dt)):
        w = motor_step(w, np.full(4, 1000.0), tau, dt, 0.0, 1200.0)
    np.testing.assert_allclose(w, 1000.0 * (1 - math.exp(-1)), rtol=1e-12)
    assert 0.632 < w[0] / 1000.0 < 0.633


@given(
    w=rotor_speeds,
    c=vec(4, st.floats(-100.0, 1500.0)),
    tau=st.floats(0.0, 0.1),
    dt=st.floats(1e-4, 0.05),
    n=st.integers(1, 20),
)
def test_motor_update_is_exact(w, c, tau, dt, n):
    """n steps of dt are one step of n dt (exact), for tau above or below dt."""
    one = motor_step(w, c, tau, n * dt, 0.0, 1200.0)
    many = w
    for _ in range(n):
        many = motor_step(many, c, tau, dt, 0.0, 1200.0)
    np.testing.assert_allclose(many, one, rtol=1e-10, atol=1e-9)
    lo, hi = np.minimum(w, np.clip(c, 0, 1200)), np.maximum(w, np.clip(c, 0, 1200))
    assert np.all(one >= lo - 1e-9) and np.all(one <= hi + 1e-9)  # no overshoot


def test_ideal_motor_and_limits():
    c = np.array([-5.0, 50.0, 900.0, 5000.0])
    np.testing.assert_array_equal(
        motor_step(np.zeros(4), c, 0.0, 0.001, 10.0, 1200.0), [10.0, 50.0, 900.0, 1200.0]
    )


def test_integer_commands_and_limits_give_float_speeds():
    for tau in (0.0, 0.02):
        w = motor_step(np.zeros(4), np.array([0, 50, 900, 5000]), tau, 0.001, 10, 1200)
        assert w.dtype == np.float64
        want = np.array([10.0, 50.0, 900.0, 1200.0]) * (1.0 - (math.exp(-0.05) if tau else 0.0))
        np.testing.assert_allclose(w, want, rtol=1e-15)


@settings(deadline=None)
@given(
    w=rotor_speeds,
    c=vec(4, st.floats(-100.0, 1500.0)),
    tau=st.floats(0.0, 0.1),
    dt=st.floats(1e-4, 0.05),
)
def test_motor_twin(w, c, tau, dt):
    np.testing.assert_allclose(
        motor_step_nb(w, c, tau, dt, 5.0, 1100.0, np.empty(4)),
        motor_step(w, c, tau, dt, 5.0, 1100.0),
        rtol=TOL,
        atol=TOL,
    )


@settings(deadline=None)
@given(t=st.floats(0, 20))
def test_thrust_scales_and_twin(t):
    base = np.array([1.0, 1.0, 1.0, 0.9])
    rot, at, sc = np.array([0, 3], dtype=np.int64), np.array([5.0, 10.0]), np.array([0.7, 0.5])
    got = thrust_scales_at(t, base, rot, at, sc)
    want = base.copy()
    if t >= 5.0:
        want[0] = 0.7
    if t >= 10.0:
        want[3] = 0.45
    np.testing.assert_allclose(got, want, rtol=1e-15)
    np.testing.assert_allclose(
        thrust_scales_at_nb(t, base, rot, at, sc, np.empty(4)), got, rtol=TOL
    )


def test_a_fault_acts_from_its_onset_on_and_integer_scales_work():
    rot, at, sc = np.array([1, 1], dtype=np.int64), np.array([2.0, 3.0]), np.array([0.5, 0.5])
    base = np.array([1, 1, 1, 1])  # integers, as a TOML file may give them
    for t, want in ((1.999, 1.0), (2.0, 0.5), (2.5, 0.5), (3.0, 0.25)):
        got = thrust_scales_at(t, base, rot, at, sc)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, [1.0, want, 1.0, 1.0])
        np.testing.assert_array_equal(
            thrust_scales_at_nb(t, base.astype(float), rot, at, sc, np.empty(4)), got
        )


# -- sensors ---------------------------------------------------------------------------------------

state = st.tuples(vec(6), vec(3, angles), vec(3, st.floats(-3, 3))).map(np.concatenate)


@settings(deadline=None)
@given(
    x=state, n=vec(12, st.floats(-0.1, 0.1)), b=vec(12, st.floats(-0.1, 0.1)), dropped=st.booleans()
)
def test_measure_twin(x, n, b, dropped):
    np.testing.assert_allclose(
        measure_nb(x, n, b, dropped, np.empty(12)), measure(x, n, b, dropped), rtol=1e-11, atol=TOL
    )


def test_noise_and_bias_statistics_are_as_configured():
    n_steps = 40_000
    sig = np.array([0.02, 0.05, math.radians(0.3), math.radians(1.0)])
    bias = np.concatenate(
        [[0.1, -0.2, 0.3], [0.0] * 3, np.radians([1.0, -1.0, 0.5]), np.radians([0.5, 0.0, -0.5])]
    )
    noise = sensor_noise(np.random.default_rng(0), n_steps, sig)
    rng = np.random.default_rng(1)
    x = np.column_stack(
        [
            rng.normal(0, 3, (n_steps, 6)),
            rng.normal(0, 0.2, (n_steps, 3)),
            rng.normal(0, 1, (n_steps, 3)),
        ]
    )
    m = measure_series(x, noise, np.zeros(n_steps, bool), bias, 0)
    err = m[:, :9] - x[:, :9]
    assert np.all(np.abs(err.mean(0) - bias[:9]) < 4 * np.repeat(sig[:3], 3) / math.sqrt(n_steps))
    np.testing.assert_allclose(err.std(0), np.repeat(sig[:3], 3), rtol=0.02)
    # body rates: noise and bias act on Omega (the gyro), compared with the true Omega
    om_meas = np.array([euler_rate_matrix(m[k, 6:9]) @ m[k, 9:12] for k in range(0, n_steps, 10)])
    om_true = np.array([euler_rate_matrix(x[k, 6:9]) @ x[k, 9:12] for k in range(0, n_steps, 10)])
    e = om_meas - om_true
    assert np.all(np.abs(e.mean(0) - bias[9:]) < 4 * sig[3] / math.sqrt(len(e)))
    np.testing.assert_allclose(e.std(0), sig[3], rtol=0.05)


@pytest.mark.parametrize("d", [0, 1, 7])
def test_delay_of_k_steps_is_exact(d):
    n = 50
    x = np.random.default_rng(2).normal(0, 0.3, (n, 12))
    m = measure_series(x, np.zeros((n, 12)), np.zeros(n, bool), np.zeros(12), d)
    for k in range(n):
        np.testing.assert_allclose(m[k], x[max(k - d, 0)], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m[d:, :9], x[: n - d, :9])  # p, v, eta: bit for bit


def test_dropouts_give_whole_nan_rows_at_the_configured_rate():
    n = 200_000
    dropped = dropouts(np.random.default_rng(4), n, 0.1)
    assert dropped.mean() == pytest.approx(0.1, abs=0.003)
    dropped = dropped[:5000]
    m = measure_series(np.zeros((5000, 12)), np.zeros((5000, 12)), dropped, np.zeros(12), 0)
    assert np.all(np.isnan(m[dropped]))
    assert np.all(np.isfinite(m[~dropped]))
    assert not dropouts(np.random.default_rng(4), 1000, 0.0).any()
    assert dropouts(np.random.default_rng(4), 1000, 1.0).all()


def test_channel_faults():
    f = channel_faults(np.random.default_rng(5), 100_000, 0.01)
    bad = ~np.isfinite(f)
    assert bad.mean() == pytest.approx(0.01, rel=0.05)
    assert np.all(f[~bad] == 0.0)
    assert np.isnan(f).any() and np.isposinf(f).any() and np.isneginf(f).any()
    np.testing.assert_array_equal(channel_faults(np.random.default_rng(5), 10, 0.0), 0.0)


def test_measured_roll_at_90_degrees_gives_no_rates_in_both():
    # the Euler-rate map is singular at roll +-90 deg: the rates are missing, the rest is measured
    x = np.zeros(12)
    x[0:3] = (1.0, 2.0, -3.0)
    x[6], x[9:12] = math.pi / 2, (0.1, 0.2, 0.3)
    zeros = np.zeros(12)
    for m in (measure(x, zeros, zeros, False), measure_nb(x, zeros, zeros, False, np.empty(12))):
        assert np.all(np.isnan(m[9:12]))
        np.testing.assert_array_equal(m[0:9], x[0:9])
    x[6] = math.pi / 2 - 1e-3  # just off it: finite rates again
    assert np.all(np.isfinite(measure(x, zeros, zeros, False)))


def test_measure_series_checks_its_shapes():
    with pytest.raises(ValueError, match=r"expected \(n, 12\), \(n, 12\), \(n,\), got \(3, 12\)"):
        measure_series(np.zeros((3, 12)), np.zeros((3, 12)), np.zeros(2, bool), np.zeros(12), 0)


@pytest.mark.parametrize(("k", "delay"), [(0, 0), (4, 0), (4, 1), (4, 3), (4, 4), (2, 5)])
def test_sensor_reading_is_the_delayed_measurement_with_this_steps_errors(k, delay):
    """Step k reads the true state of step max(k - d, 0) (x_true itself when that is k), with
    step k's noise, dropout and channel faults and the bias (docs/real-world.md)."""
    n = 6
    rng = np.random.default_rng(k + 10 * delay)
    history = rng.normal(0.0, 0.3, (n, 12))
    x_true = rng.normal(0.0, 0.3, 12)
    zeros, noise = np.zeros((n, 12)), rng.normal(0.0, 0.01, (n, 12))
    bias = rng.normal(0.0, 0.01, 12)
    j = max(k - delay, 0)
    seen = x_true if j == k else history[j]
    # no noise, no bias: the state read back exactly in p, v, eta and to rounding in the rates
    clean = sensor_reading(k, x_true, history, zeros, np.zeros(12), np.zeros(n, bool), zeros, delay)
    np.testing.assert_array_equal(clean[0:9], seen[0:9])
    np.testing.assert_allclose(clean[9:12], seen[9:12], rtol=1e-12, atol=1e-15)
    # noise of step k (not of step j) and the bias, as measure() adds them
    got = sensor_reading(k, x_true, history, noise, bias, np.zeros(n, bool), zeros, delay)
    np.testing.assert_array_equal(got[0:9], seen[0:9] + noise[k, 0:9] + bias[0:9])
    np.testing.assert_array_equal(got, measure(seen, noise[k], bias, False))
    # step k's dropout and faults, and only those
    dropped = np.zeros(n, bool)
    dropped[k] = True
    assert np.all(np.isnan(sensor_reading(k, x_true, history, noise, bias, dropped, zeros, delay)))
    others = np.ones(n, bool)
    others[k] = False
    read = sensor_reading(k, x_true, history, noise, bias, others, zeros, delay)
    assert np.all(np.isfinite(read))
    faults = np.zeros((n, 12))
    faults[k, 3], faults[k, 10] = np.inf, np.nan
    faults[(k + 1) % n, 0] = np.nan
    bad = sensor_reading(k, x_true, history, noise, bias, np.zeros(n, bool), faults, delay)
    assert np.isposinf(bad[3]) and np.isnan(bad[10])
    np.testing.assert_array_equal(np.delete(bad, [3, 10]), np.delete(got, [3, 10]))


class _Draws:
    """A stand-in for numpy's Generator whose uniform draws are all ``value``: numpy's
    ``random()`` lies in [0, 1) and can return exactly 0.0."""

    def __init__(self, value):
        self.value = value

    def random(self, size):
        return np.full(size, self.value)

    def integers(self, low, high=None, size=None):
        return np.zeros(size, dtype=np.int64)


def test_a_probability_is_a_strict_bound_on_the_uniform_draw():
    """P(r < p) = p for r uniform on [0, 1): probability 0 never drops a step or a channel, even
    for a draw of exactly 0.0, and a draw equal to p is not a hit."""
    for p in (0.0, 0.25):
        assert not dropouts(_Draws(p), 50, p).any()
        np.testing.assert_array_equal(channel_faults(_Draws(p), 5, p), 0.0)
    assert dropouts(_Draws(0.0), 50, 0.25).all()
    assert np.isnan(channel_faults(_Draws(0.0), 5, 0.25)).all()


def test_measure_series_names_every_bad_shape():
    good = (np.zeros((3, 12)), np.zeros((3, 12)), np.zeros(3, bool))
    for i, bad in ((0, np.zeros((3, 11))), (1, np.zeros((3, 11))), (1, np.zeros((2, 12)))):
        args = list(good)
        args[i] = bad
        with pytest.raises(ValueError, match="expected") as err:
            measure_series(*args, np.zeros(12), 0)
        shapes = [np.shape(a) for a in args]
        assert str(err.value).endswith(f"got {shapes[0]}, {shapes[1]}, {shapes[2]}")


def test_roll_threshold_is_strict_as_in_the_twin(monkeypatch):
    """|cos(roll)| below 1e-9 has no rates; exactly 1e-9 is still measured (measure_nb's test is
    ``abs(cf) < 1e-9`` too): the maths module is replaced to put cos there exactly."""
    import types

    from cadc.models import sensors

    x = np.zeros(12)
    x[9:12] = (0.1, 0.2, 0.3)
    zeros = np.zeros(12)
    for c, finite in ((1e-9, True), (0.99e-9, False)):
        fake = types.SimpleNamespace(cos=lambda _, c=c: c)
        monkeypatch.setattr(sensors, "math", fake)
        assert np.isfinite(sensors.measure(x, zeros, zeros, False)[9:12]).all() == finite
