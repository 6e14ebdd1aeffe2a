import math

import pytest

from cadc import ConfigError, QuadrotorParams


def test_defaults_are_spec_section_3():
    p = QuadrotorParams()
    assert p.mass == 0.5
    assert p.inertia == (5e-3, 5e-3, 9e-3)
    assert p.arm_length == 0.22
    assert p.thrust_coefficient == 3e-6
    assert p.torque_coefficient == 1.5e-7
    assert p.max_rotor_speed == 1200.0
    # 4 rho w_max^2 = 17.28 N >= 2 sqrt(3) m g = 16.99 N, the thrust that set (20) allows
    assert p.max_thrust == pytest.approx(17.28)
    assert p.max_thrust >= 2 * math.sqrt(3) * p.mass * p.gravity


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"mass": -1.0}, "mass"),
        ({"mass": 0.0}, "mass"),
        ({"mass": float("nan")}, "mass"),
        ({"inertia": (5e-3, 0.0, 9e-3)}, "inertia"),
        ({"inertia": (5e-3, 5e-3)}, "inertia"),
        ({"arm_length": float("inf")}, "arm_length"),
        ({"max_rotor_speed": -3.0}, "max_rotor_speed"),
        ({"massa": 1.0}, "massa"),
    ],
)
def test_bad_parameters_name_the_field(changes, field):
    with pytest.raises(ConfigError, match=field):
        QuadrotorParams(**changes)


def test_frozen():
    p = QuadrotorParams()
    with pytest.raises(Exception):  # noqa: B017 - pydantic raises its own ValidationError
        p.mass = 2.0  # type: ignore[misc]


def test_equal_parameters_compare_and_hash_by_value():
    a, b = QuadrotorParams(), QuadrotorParams()
    _ = a.J, a.mixing, b.J  # cached derived arrays must not take part in ==
    assert a == b and hash(a) == hash(b)
    assert a != QuadrotorParams(mass=0.6)
