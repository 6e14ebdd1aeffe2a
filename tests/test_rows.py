"""The rows of set (20) against the physics they stand for (tilt, thrust floor and ceiling)."""

import math

import numpy as np
import pytest

from cadc.outer.rows import ROW_NAMES, constraint_rows, constraint_violation
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

#: a vehicle whose thrust ceiling binds above -g (the default 0.5 kg one is capped at -g)
HEAVY = QuadrotorParams(mass=0.6)

#: the rows of set (20) at the full tilt bound (no feedback margin), as the paper writes them
PAPER_ROWS = MpcSettings(feedback_margin_deg=0.0)


def _by_hand(a: np.ndarray, settings: MpcSettings, params: QuadrotorParams) -> np.ndarray:
    """C a - b of set (20), written out row by row (docs/guide/paper.md, erratum 4)."""
    g, t = params.gravity, math.tan(math.radians(settings.max_tilt_deg))
    ceiling = max(-g, g - params.max_thrust / (params.mass * math.sqrt(1 + 2 * t * t)))
    ax, ay, az = a[0], a[1], a[2]
    return np.array(
        [
            ax + t * az - t * g,
            -ax + t * az - t * g,
            ay + t * az - t * g,
            -ay + t * az - t * g,
            az - (g - settings.vertical_accel_margin),
            ceiling - az,
        ]
    )


@pytest.mark.parametrize("params", [QuadrotorParams(), HEAVY])
@pytest.mark.parametrize("tilt", [30.0, 45.0])
def test_rows_are_set_20_written_out(params, tilt):
    settings = MpcSettings(max_tilt_deg=tilt, vertical_accel_margin=0.7, feedback_margin_deg=0.0)
    C, b = constraint_rows(settings, params)
    assert C.shape == (len(ROW_NAMES), 4) and b.shape == (len(ROW_NAMES),)
    assert not C[:, 3].any()  # yaw's acceleration is free
    rng = np.random.default_rng(3)
    for a in rng.normal(scale=8.0, size=(50, 4)):
        np.testing.assert_allclose(C @ a - b, _by_hand(a, settings, params), atol=1e-12)


def test_the_tilt_rows_bound_the_tilt():
    # on the boundary of a tilt row the thrust vector (a - g e3, NED) leans by max_tilt exactly
    settings, params = MpcSettings(max_tilt_deg=40.0, feedback_margin_deg=0.0), QuadrotorParams()
    C, b = constraint_rows(settings, params)
    g, t = params.gravity, settings.tan_tilt
    for az in (-3.0, 0.0, 4.0):
        lat = t * (g - az)
        for row, a in enumerate([[lat, 0, az], [-lat, 0, az], [0, lat, az], [0, -lat, az]]):
            acc = np.array([*a, 0.0])
            assert C[row] @ acc == pytest.approx(b[row], abs=1e-12)
            lean = math.degrees(math.atan2(math.hypot(acc[0], acc[1]), g - az))
            assert lean == pytest.approx(40.0, abs=1e-9)


def test_the_ceiling_row_is_the_largest_thrust_at_the_tilt_bound():
    # z'' at the ceiling with both tilt rows active: the thrust m |a - g e3| is u_max exactly
    settings, params = MpcSettings(max_tilt_deg=45.0, feedback_margin_deg=0.0), HEAVY
    _, b = constraint_rows(settings, params)
    g, t = params.gravity, settings.tan_tilt
    az = -b[5]
    assert az > -g  # it binds for this vehicle
    lateral = t * (g - az)
    thrust = params.mass * math.sqrt(2 * lateral**2 + (g - az) ** 2)
    assert thrust == pytest.approx(params.max_thrust, rel=1e-12)
    _, b_light = constraint_rows(settings, QuadrotorParams())
    assert b_light[5] == pytest.approx(g)  # the default vehicle: capped at z'' >= -g


def test_the_floor_row_keeps_the_thrust_margin():
    settings, params = (
        MpcSettings(vertical_accel_margin=1.5, feedback_margin_deg=0.0),
        QuadrotorParams(),
    )
    C, b = constraint_rows(settings, params)
    assert b[4] == pytest.approx(params.gravity - 1.5)  # thrust >= m * 1.5
    np.testing.assert_array_equal(C[4], [0, 0, 1, 0])


def test_violation_is_the_largest_positive_excess_per_sample():
    settings, params = PAPER_ROWS, HEAVY
    rng = np.random.default_rng(5)
    acc = rng.normal(scale=10.0, size=(40, 4))  # the yaw column is ignored
    v = constraint_violation(acc, settings, params)
    assert v.shape == (40,)
    by_hand = [max(_by_hand(a, settings, params).max(), 0.0) for a in acc]
    np.testing.assert_allclose(v, by_hand, atol=1e-12)
    assert (v == 0).any() and (v > 0).any()
    np.testing.assert_array_equal(constraint_violation(acc[:, :3], settings, params), v)


# exact numbers for one vehicle, worked by hand (moved from tests/test_mpc.py)


def _heavy_rows_case():
    """A vehicle heavy enough that the thrust ceiling, not -g, bounds z'' from below; tilt 30 deg
    (tan^2 = 1/3, so t * t, t / t and 2 / t * t all differ)."""
    params = QuadrotorParams(mass=0.9)
    settings = MpcSettings(max_tilt_deg=30.0, vertical_accel_margin=0.75, feedback_margin_deg=0.0)
    g, t = params.gravity, 1.0 / np.sqrt(3.0)
    u_max = 4.0 * params.thrust_coefficient * params.max_rotor_speed**2
    z_min = g - u_max / (0.9 * np.sqrt(1.0 + 2.0 / 3.0))
    assert -g < z_min < 0.0
    return params, settings, g, t, z_min


def test_constraint_rows_by_hand():
    params, settings, g, t, z_min = _heavy_rows_case()
    C, b = constraint_rows(settings, params)
    C_hand = [
        [1.0, 0.0, t, 0.0],
        [-1.0, 0.0, t, 0.0],
        [0.0, 1.0, t, 0.0],
        [0.0, -1.0, t, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
    ]
    np.testing.assert_allclose(C, C_hand, rtol=1e-14, atol=0)
    np.testing.assert_allclose(b, [t * g] * 4 + [g - 0.75, -z_min], rtol=1e-14)
    # the default vehicle can pull more than 2 g at full tilt: the floor -g binds
    _, b = constraint_rows(PAPER_ROWS, QuadrotorParams())
    assert b[5] == QuadrotorParams().gravity


def test_constraint_violation_per_sample_by_hand():
    params, settings, g, t, z_min = _heavy_rows_case()
    tg = t * g
    acc = np.array(
        [
            [0.0, 0.0, 0.0, 100.0],  # inside; the yaw column is never read
            [tg + 0.3, 0.0, 0.0, -50.0],  # x+z tilt row by 0.3
            [-(tg + 0.1), 0.5, 0.0, 7.0],  # -x+z tilt row by 0.1 (y inside)
            [0.0, tg + 0.6, 0.0, 0.0],  # y+z tilt row by 0.6
            [0.0, -(tg + 0.2), 0.0, 0.0],  # -y+z tilt row by 0.2
            [0.0, 0.0, g, 0.0],  # thrust floor by the margin, 0.75; on the tilt rows
            [0.5, 0.3, z_min - 0.4, 0.0],  # thrust ceiling by 0.4 (x and y inside)
        ]
    )
    expected = [0.0, 0.3, 0.1, 0.6, 0.2, 0.75, 0.4]
    v = constraint_violation(acc, settings, params)
    assert v.shape == (7,) and v.dtype == np.float64
    np.testing.assert_allclose(v, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        constraint_violation(acc[:, :3], settings, params), expected, atol=1e-12
    )
    # rows read as text (a csv reader's strings) are parsed as floats
    text = [[repr(float(a)) for a in row] for row in acc]
    np.testing.assert_allclose(constraint_violation(text, settings, params), expected, atol=1e-12)


def test_the_feedback_margin_lowers_the_planned_tilt_bound():
    """``feedback_margin_deg`` keeps tilt for the inner loop: the rows are set (20) at
    ``max_tilt_deg - feedback_margin_deg``."""
    with_margin = constraint_rows(MpcSettings(max_tilt_deg=45.0, feedback_margin_deg=5.0), HEAVY)
    at_40 = constraint_rows(MpcSettings(max_tilt_deg=40.0, feedback_margin_deg=0.0), HEAVY)
    np.testing.assert_allclose(with_margin[0], at_40[0])
    np.testing.assert_allclose(with_margin[1], at_40[1])
