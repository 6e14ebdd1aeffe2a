"""References y_r(t) and disturbances F_d(t), M_d(t): values, edges, vectorised = scalar."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import ConfigError, ShapeError
from cadc.disturbances import (
    GustDisturbance,
    SineDisturbance,
    StepDisturbance,
    sample_disturbances,
)
from cadc.references import CircleReference, StepReference, WaypointsReference

SQUARE = WaypointsReference(
    times=(0.0, 5.0, 13.0, 21.0, 29.0, 37.0, 42.0),
    points=(
        (0.0, 0.0, 0.0),
        (0.0, 0.0, -5.0),
        (10.0, 0.0, -5.0),
        (10.0, 10.0, -5.0),
        (0.0, 10.0, -5.0),
        (0.0, 0.0, -5.0),
        (0.0, 0.0, 0.0),
    ),
    yaw_deg=30.0,
)
STEP = StepReference(
    position=(20.0, 0.0, -1.0), yaw_deg=90.0, at=2.0, start_position=(1.0, 2.0, 3.0)
)
CIRCLE = CircleReference(center=(1.0, -2.0, -3.0), radius=4.0, period=8.0, yaw_deg=-45.0)
REFERENCES = [SQUARE, STEP, CIRCLE]


# -- references ----------------------------------------------------------------------------------


def test_waypoints_interpolate_linearly_in_time():
    # exact values: tolerances at float64 round-off
    np.testing.assert_allclose(SQUARE.evaluate(2.5), [0, 0, -2.5, math.radians(30)], atol=1e-12)
    np.testing.assert_allclose(SQUARE.evaluate(9.0)[:3], [5.0, 0.0, -5.0], atol=1e-12)
    np.testing.assert_allclose(SQUARE.evaluate(21.0)[:3], [10.0, 10.0, -5.0], atol=1e-12)
    np.testing.assert_allclose(SQUARE.evaluate(39.5)[:3], [0.0, 0.0, -2.5], atol=1e-12)


def test_waypoints_hold_before_first_and_after_last():
    ref = WaypointsReference(times=(1.0, 2.0), points=((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)))
    np.testing.assert_array_equal(ref.evaluate(-10.0)[:3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(ref.evaluate(0.5)[:3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(ref.evaluate(2.0)[:3], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(ref.evaluate(1e6)[:3], [4.0, 5.0, 6.0])


def test_single_waypoint_is_constant():
    ref = WaypointsReference(times=(3.0,), points=((1.0, 2.0, 3.0),))
    out = ref.evaluate_many(np.array([0.0, 3.0, 10.0]))
    np.testing.assert_array_equal(out[:, :3], np.tile([1.0, 2.0, 3.0], (3, 1)))


def test_step_switches_at_its_instant():
    before = [1.0, 2.0, 3.0, 0.0]
    after = [20.0, 0.0, -1.0, math.pi / 2]
    np.testing.assert_allclose(STEP.evaluate(0.0), before, atol=1e-15)
    np.testing.assert_allclose(STEP.evaluate(np.nextafter(2.0, 0.0)), before, atol=1e-15)
    np.testing.assert_allclose(STEP.evaluate(2.0), after, atol=1e-15)  # t >= at: the target
    np.testing.assert_allclose(STEP.evaluate(100.0), after, atol=1e-15)


def test_step_without_start_holds_the_origin():
    ref = StepReference(position=(5.0, 0.0, 0.0), at=1.0)
    np.testing.assert_array_equal(ref.evaluate(0.5), [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(ref.evaluate(1.5), [5.0, 0.0, 0.0, 0.0])


def test_circle_keeps_its_radius_and_period():
    ts = np.linspace(0.0, 16.0, 101)
    out = CIRCLE.evaluate_many(ts)
    r = np.hypot(out[:, 0] - 1.0, out[:, 1] + 2.0)
    np.testing.assert_allclose(r, 4.0, rtol=1e-12)
    np.testing.assert_allclose(out[:, 2], -3.0)
    np.testing.assert_allclose(out[:, 3], math.radians(-45.0))
    np.testing.assert_allclose(CIRCLE.evaluate(0.0)[:2], [5.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(CIRCLE.evaluate(2.0)[:2], [1.0, 2.0], atol=1e-12)  # quarter turn
    np.testing.assert_allclose(CIRCLE.evaluate(8.0), CIRCLE.evaluate(0.0), atol=1e-12)


@pytest.mark.parametrize("ref", REFERENCES, ids=lambda r: r.kind)
@settings(max_examples=50, deadline=None)
@given(ts=st.lists(st.floats(-10.0, 60.0), min_size=0, max_size=60))
def test_evaluate_many_equals_evaluate(ref, ts):
    grid = np.array(ts, dtype=float)
    many = ref.evaluate_many(grid)
    assert many.shape == (len(ts), 4)
    for t, row in zip(ts, many, strict=True):
        np.testing.assert_allclose(row, ref.evaluate(t), rtol=0, atol=1e-12)


def test_evaluate_many_rejects_a_matrix():
    with pytest.raises(ShapeError, match=r"expected \(n,\)"):
        SQUARE.evaluate_many(np.zeros((2, 2)))


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (
            lambda: StepReference(position=(1.0, 2.0)),
            r"position.*expected 3 values \[x, y, z\], got 2",
        ),
        (
            lambda: WaypointsReference(times=(0.0, 1.0), points=((0, 0, 0), (1, 1))),
            r"points.*expected 3 values \[x, y, z\], got 2",
        ),
        (
            lambda: WaypointsReference(times=(0.0, 0.0), points=((0, 0, 0), (1, 1, 1))),
            "times must be strictly increasing",
        ),
        (
            lambda: WaypointsReference(times=(0.0, 1.0), points=((0, 0, 0),)),
            "times has 2 entries but points has 1",
        ),
        (lambda: WaypointsReference(times=(), points=()), "times"),
        (lambda: CircleReference(center=(0, 0, 0), radius=0.0, period=1.0), "radius"),
        (lambda: CircleReference(center=(0, 0, 0), radius=1.0, period=-1.0), "period"),
        (lambda: StepReference(position=(0.0, math.nan, 0.0)), "position"),
        (lambda: StepReference(position=(0.0, 0.0, 0.0), at=math.inf), "at"),
    ],
)
def test_bad_references_name_the_key(make, match):
    with pytest.raises(ConfigError, match=match):
        make()


# -- disturbances --------------------------------------------------------------------------------


def test_step_disturbance_is_on_for_start_le_t_lt_stop():
    d = StepDisturbance(start=1.0, stop=15.0, force=(1.0, 1.0, 1.0), torque=(0.1, -0.1, 0.1))
    ts = np.array([0.0, np.nextafter(1.0, 0.0), 1.0, 7.0, np.nextafter(15.0, 0.0), 15.0, 20.0])
    F, M = d.sample(ts)
    on = np.array([0, 0, 1, 1, 1, 0, 0], dtype=float)
    np.testing.assert_array_equal(F, on[:, None] * [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(M, on[:, None] * [0.1, -0.1, 0.1])


def test_step_disturbance_without_stop_stays_on():
    d = StepDisturbance(start=20.0, force=(-1.0, -1.0, -1.0))
    F, M = d.force_torque(1e6)
    np.testing.assert_array_equal(F, [-1.0, -1.0, -1.0])
    np.testing.assert_array_equal(M, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(d.force_torque(19.999)[0], [0.0, 0.0, 0.0])


def test_gust_peaks_mid_way_and_is_zero_at_its_ends():
    d = GustDisturbance(start=2.0, duration=4.0, force=(3.0, 0.0, -1.0), torque=(0.0, 0.2, 0.0))
    F, M = d.force_torque(4.0)
    np.testing.assert_allclose(F, [3.0, 0.0, -1.0], rtol=1e-15)
    np.testing.assert_allclose(M, [0.0, 0.2, 0.0], rtol=1e-15)
    for t in (1.0, 2.0, 6.0, 7.0):
        F, M = d.force_torque(t)
        np.testing.assert_allclose(F, 0.0, atol=1e-15)
        np.testing.assert_allclose(M, 0.0, atol=1e-15)
    # half-way up the ramp: (1 - cos(pi/2)) / 2 = 1/2
    np.testing.assert_allclose(d.force_torque(3.0)[0], [1.5, 0.0, -0.5], rtol=1e-12)


def test_sine_values_and_window():
    d = SineDisturbance(
        amplitude_force=(2.0, 0.0, 0.0),
        amplitude_torque=(0.0, 0.0, 0.5),
        frequency_hz=0.5,
        phase_deg=90.0,
        start=1.0,
        stop=5.0,
    )
    ts = np.array([0.5, 1.0, 1.5, 2.0, 5.0])
    F, M = d.sample(ts)
    # sin(pi (t - 1) + pi/2) = cos(pi (t - 1)): 1, 0, -1 at t = 1, 1.5, 2; off outside [1, 5)
    np.testing.assert_allclose(F[:, 0], [0.0, 2.0, 0.0, -2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(M[:, 2], [0.0, 0.5, 0.0, -0.5, 0.0], atol=1e-12)
    np.testing.assert_array_equal(F[:, 1:], 0.0)


def test_sample_disturbances_sums_and_is_zero_when_empty():
    ts = np.linspace(0.0, 30.0, 301)
    a = StepDisturbance(start=1.0, stop=15.0, force=(1.0, 1.0, 1.0), torque=(0.1, -0.1, 0.1))
    b = GustDisturbance(start=10.0, duration=2.0, force=(0.0, 0.0, 5.0))
    c = SineDisturbance(amplitude_torque=(0.01, 0.0, 0.0), frequency_hz=2.0)
    F, M = sample_disturbances([a, b, c], ts)
    parts = [d.sample(ts) for d in (a, b, c)]
    np.testing.assert_allclose(F, sum(p[0] for p in parts), rtol=0, atol=1e-15)
    np.testing.assert_allclose(M, sum(p[1] for p in parts), rtol=0, atol=1e-15)
    F0, M0 = sample_disturbances([], ts)
    assert F0.shape == M0.shape == (301, 3)
    assert not F0.any() and not M0.any()


@pytest.mark.parametrize(
    "d",
    [
        StepDisturbance(start=1.0, stop=2.0, force=(1.0, 2.0, 3.0), torque=(0.1, 0.2, 0.3)),
        SineDisturbance(amplitude_force=(1.0, -1.0, 0.5), frequency_hz=3.0, phase_deg=10.0),
        GustDisturbance(start=0.5, duration=1.5, force=(1.0, 0.0, 0.0), torque=(0, 0, 1)),
    ],
    ids=lambda d: d.kind,
)
def test_sample_equals_force_torque(d):
    ts = np.linspace(-1.0, 4.0, 77)
    F, M = d.sample(ts)
    for t, f, m in zip(ts, F, M, strict=True):
        f1, m1 = d.force_torque(t)
        np.testing.assert_allclose(f, f1, rtol=0, atol=1e-15)
        np.testing.assert_allclose(m, m1, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: StepDisturbance(start=2.0, stop=1.0), "stop .* must come after start"),
        (lambda: StepDisturbance(start=2.0, stop=2.0), "stop"),
        (lambda: SineDisturbance(frequency_hz=0.0), "frequency_hz"),
        (lambda: SineDisturbance(), "frequency_hz"),
        (lambda: GustDisturbance(duration=-1.0), "duration"),
        (lambda: StepDisturbance(force=(1.0, 2.0)), r"force.*expected 3 values"),
        (lambda: StepDisturbance(torque=(1.0, math.inf, 0.0)), "torque"),
        (lambda: StepDisturbance(strat=1.0), "strat"),
    ],
)
def test_bad_disturbances_name_the_key(make, match):
    with pytest.raises(ConfigError, match=match):
        make()
