"""Scenario files (docs/reference/scenarios.md): the built-ins load, bad input gives one line
naming the key."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import ConfigError, QuadrotorParams
from cadc.disturbances import StepDisturbance
from cadc.models.rotation import euler_rate_matrix
from cadc.references import StepReference, WaypointsReference
from cadc.scenario import (
    InitialSettings,
    PlantSettings,
    Scenario,
    builtin_scenarios,
    load_scenario,
)
from cadc.settings import InnerSettings, MpcSettings

BUILTINS = [
    "paper-step20",
    "paper-step25",
    "paper-square",
    "smooth-step20",
    "smooth-step25",
    "windy-square",
    "gusty-hover",
]
CRANE_BUILTINS = ["crane-transfer", "crane-gusts"]  # tests/test_crane_scenario.py

MINIMAL = """\
name = "t"
duration = 2.0

[reference]
kind = "step"
position = [1.0, 2.0, 3.0]
"""


def _write(tmp_path: Path, text: str, name: str = "my.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- built-ins -----------------------------------------------------------------------------------


def test_builtin_names_are_the_contract():
    listed = builtin_scenarios()
    assert sorted(listed) == sorted(BUILTINS + CRANE_BUILTINS)
    assert all(desc.strip() for desc in listed.values())


@pytest.mark.parametrize("name", BUILTINS)
def test_every_builtin_loads_and_validates(name):
    s = load_scenario(name)
    assert s.name == name
    assert s.description == builtin_scenarios()[name]
    assert s.dt == 0.001
    assert s.n_steps == round(s.duration / s.dt)
    assert s.vehicle == QuadrotorParams()
    assert s.plant_params() == QuadrotorParams()
    start = np.zeros(12)
    if name == "gusty-hover":  # hovers at 5 m from the start
        start[2] = -5.0
    np.testing.assert_array_equal(s.initial_state(), start)
    assert s.inner.controller == "chadc"
    # a round trip through the dict form keeps it the same
    assert Scenario.model_validate(s.model_dump()) == s


PAPER_MPC = {
    "horizon": 6.0,
    "replan_interval": 1.0,
    "degree": 7,
    "interior_knots": (0.3, 0.6),
    "terminal_weight": 1.0,
    "tracking_weight": 1.0,
    "acceleration_weight": 1.0,
    "max_tilt_deg": 45.0,
    "continuity": 2,
    "initial_condition": "plan",
    "constraint_form": "continuous",
}


@pytest.mark.parametrize("name", ["paper-step20", "paper-step25", "paper-square"])
def test_paper_scenarios_pin_the_paper_configuration(name):
    s = load_scenario(name)
    for key, value in PAPER_MPC.items():
        assert getattr(s.mpc, key) == value, key
    assert s.mpc.n_control_points == 10
    assert (s.inner.controller, s.inner.gains, s.inner.gamma, s.inner.lam) == (
        "chadc",
        "paper",
        0.8,
        2.0,
    )


@pytest.mark.parametrize(("name", "dist"), [("20", 20.0), ("25", 25.0)])
def test_step_scenarios(name, dist):
    paper, smooth = load_scenario(f"paper-step{name}"), load_scenario(f"smooth-step{name}")
    for s in (paper, smooth):
        assert s.duration == 15.0
        assert s.disturbances == ()
        assert isinstance(s.reference, StepReference)
        assert s.reference.position == (dist, 0.0, 0.0)
        assert s.reference.at == 0.0
        assert s.reference.start_position == (0.0, 0.0, 0.0)  # filled from [initial]
        np.testing.assert_array_equal(s.reference.evaluate(0.0), [dist, 0.0, 0.0, 0.0])
    # the outer loop's defaults but the paper's rows and inner loop (the reproduction's steps)
    assert smooth.mpc == MpcSettings(disturbance_rows=False, feedback_margin_deg=0.0)
    assert smooth.inner == InnerSettings(scheme="linear")


def test_paper_square():
    s = load_scenario("paper-square")
    assert s.duration == 45.0
    ref = s.reference
    assert isinstance(ref, WaypointsReference)
    assert ref.times == (0.0, 5.0, 13.0, 21.0, 29.0, 37.0, 42.0)
    assert ref.points[2] == (10.0, 0.0, -5.0) and ref.points[3] == (10.0, 10.0, -5.0)
    np.testing.assert_array_equal(ref.evaluate(44.0), [0.0, 0.0, 0.0, 0.0])
    assert s.disturbances == (
        StepDisturbance(start=1.0, stop=15.0, force=(1, 1, 1), torque=(0.1, -0.1, 0.1)),
        StepDisturbance(start=20.0, stop=None, force=(-1, -1, -1), torque=(-0.1, 0.1, -0.1)),
    )


# -- loading from files --------------------------------------------------------------------------


def test_minimal_file_takes_the_defaults(tmp_path):
    s = load_scenario(_write(tmp_path, MINIMAL))
    assert s.dt == 0.001 and s.n_steps == 2000 and s.steps_per_replan == 1000
    assert s.mpc == MpcSettings() and s.inner == InnerSettings()
    assert s.plant.model == "rigid-body" and s.disturbances == ()
    assert s.description == ""
    # the path may also be given as a str
    assert load_scenario(str(tmp_path / "my.toml")) == s


def test_full_spec_example_loads(tmp_path):
    text = """\
name = "my-mission"
duration = 30.0
dt = 0.001

[vehicle]
mass = 0.5
inertia = [5e-3, 5e-3, 9e-3]
arm_length = 0.22
thrust_coefficient = 3e-6
torque_coefficient = 1.5e-7
max_rotor_speed = 1200.0
gravity = 9.81

[plant]
model = "nominal"
mass = 0.6

[initial]
position = [0.0, 0.0, -1.0]
velocity = [0.0, 0.0, 0.0]
attitude_deg = [0.0, 0.0, 10.0]
body_rates = [0.0, 0.0, 0.0]

[reference]
kind = "waypoints"
times = [0.0, 5.0, 13.0]
points = [[0,0,0], [0,0,-5], [10,0,-5]]
yaw_deg = 0.0

[mpc]
horizon = 6.0
replan_interval = 0.5
samples = 40

[inner]
controller = "hinf-integral"

[[disturbances]]
kind = "step"
start = 1.0
stop = 15.0
force = [1.0, 1.0, 1.0]
torque = [0.1, -0.1, 0.1]

[[disturbances]]
kind = "sine"
amplitude_force = [0.5, 0, 0]
frequency_hz = 0.2

[[disturbances]]
kind = "gust"
start = 3.0
duration = 2.0
force = [0, 2, 0]
"""
    s = load_scenario(_write(tmp_path, text))
    assert s.plant.model == "nominal"
    assert s.plant_params() == QuadrotorParams(mass=0.6)
    assert s.vehicle.mass == 0.5
    assert [d.kind for d in s.disturbances] == ["step", "sine", "gust"]
    assert s.steps_per_replan == 500
    assert s.initial_state()[2] == -1.0
    assert s.initial_state()[8] == pytest.approx(math.radians(10.0))


BAD = [
    # (what, file text, pieces that the one-line message must contain)
    ("unknown top-level key", "colour = 'red'\n" + MINIMAL, ["my.toml: colour: unknown key"]),
    ("unknown nested key", MINIMAL + "[mpc]\nhorizn = 3.0\n", ["my.toml: mpc.horizn: unknown key"]),
    (
        "unknown reference key",
        MINIMAL.replace("kind", "radius = 2.0\nkind"),
        ["reference.radius: unknown key"],
    ),
    (
        "2-vector position",
        MINIMAL.replace("[1.0, 2.0, 3.0]", "[1.0, 2.0]"),
        ["my.toml: reference.position: expected 3 values [x, y, z], got 2"],
    ),
    (
        "2-vector initial position",
        MINIMAL + "[initial]\nposition = [0.0, 0.0]\n",
        ["initial.position: expected 3 values [x, y, z], got 2"],
    ),
    ("negative duration", MINIMAL.replace("2.0", "-2.0", 1), ["my.toml: duration:", "-2.0"]),
    ("mass -1", MINIMAL + "[vehicle]\nmass = -1\n", ["my.toml: vehicle.mass: ", "greater than 0"]),
    ("plant mass 0", MINIMAL + "[plant]\nmass = 0.0\n", ["plant.mass: "]),
    ("dt 0", "dt = 0\n" + MINIMAL, ["my.toml: dt: ", "greater than 0"]),
    (
        "nan in a vector",
        MINIMAL.replace("2.0, 3.0", "nan, 3.0"),
        ["reference.position[1]", "finite"],
    ),
    ("inf duration", MINIMAL.replace("2.0", "inf", 1), ["duration", "finite"]),
    (
        "replan_interval > horizon",
        MINIMAL + "[mpc]\nhorizon = 2.0\nreplan_interval = 3.0\n",
        ["my.toml: mpc: replan_interval (3.0 s) must not exceed the horizon"],
    ),
    (
        "missing reference",
        MINIMAL.split("[reference]")[0],
        ["my.toml: reference: required key missing: add a [reference] table"],
    ),
    ("missing name", MINIMAL.replace('name = "t"', ""), ["name: required key missing"]),
    ("empty name", MINIMAL.replace('"t"', '""'), ["name: expected a non-empty name"]),
    ("missing kind", MINIMAL.replace('kind = "step"', ""), ["reference.kind: missing"]),
    (
        "unknown kind",
        MINIMAL.replace('"step"', '"spiral"'),
        ["reference.kind: unknown kind 'spiral'"],
    ),
    ("wrong type", MINIMAL + "[mpc]\ndegree = 'seven'\n", ["mpc.degree: ", "integer"]),
    ("bad literal", MINIMAL + "[inner]\ncontroller = 'pid'\n", ["inner.controller: ", "'pid'"]),
    ("table as number", MINIMAL.replace("[reference]", "mpc = 3\n[reference]"), ["mpc: "]),
    ("dt > replan_interval", "dt = 2.0\n" + MINIMAL, ["dt (2.0 s) must not exceed mpc.replan"]),
    ("replan not a multiple of dt", "dt = 0.003\n" + MINIMAL, ["integer multiple of dt"]),
    (
        "duration < dt",
        MINIMAL.replace("2.0", "0.0005", 1),
        ["duration (0.0005 s) must be at least"],
    ),
    ("too many steps", MINIMAL.replace("2.0", "1e5", 1), ["exceeds 10000000"]),
    ("roll 90 deg", MINIMAL + "[initial]\nattitude_deg = [90, 0, 0]\n", ["initial.attitude_deg"]),
    (
        "waypoints lengths",
        'name = "t"\nduration = 2.0\n[reference]\nkind = "waypoints"\ntimes = [0, 1, 2]\n'
        "points = [[0, 0, 0], [1, 1, 1]]\n",
        ["my.toml: reference: times has 3 entries but points has 2"],
    ),
    (
        "disturbance stop before start",
        MINIMAL + "[[disturbances]]\nkind = 'step'\nstart = 5.0\nstop = 1.0\n",
        ["my.toml: disturbances[0]: stop (1.0 s) must come after start (5.0 s)"],
    ),
    (
        "second disturbance bad",
        MINIMAL + "[[disturbances]]\nkind = 'step'\n[[disturbances]]\nkind = 'gust'\nforce = [1]\n",
        [
            "disturbances[1].duration: required key missing",
            "disturbances[1].force: expected 3 values",
        ],
    ),
    ("TOML syntax", MINIMAL + "[mpc\nhorizon = 1\n", ["my.toml: invalid TOML", "line 7"]),
    ("TOML duplicate key", MINIMAL + "[mpc]\n[mpc]\n", ["my.toml: invalid TOML"]),
]


@pytest.mark.parametrize(("what", "text", "pieces"), BAD, ids=[b[0] for b in BAD])
def test_bad_files_give_one_line_naming_the_key(tmp_path, what, text, pieces):
    with pytest.raises(ConfigError) as info:
        load_scenario(_write(tmp_path, text))
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(tmp_path / "my.toml") + ": ") or msg.startswith("my.toml")
    for piece in pieces:
        assert piece in msg.replace(str(tmp_path) + "/", ""), msg


def test_missing_file_names_builtins_and_the_path(tmp_path):
    with pytest.raises(ConfigError, match=r"no scenario 'foo': not a built-in name") as info:
        load_scenario("foo")
    assert "cadc scenarios" in str(info.value) and "no file at foo" in str(info.value)
    with pytest.raises(ConfigError, match="did you mean 'paper-step20'"):
        load_scenario("paper-stp20")
    with pytest.raises(ConfigError, match="no file at"):
        load_scenario(tmp_path / "nope.toml")


def test_directory_is_rejected(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_scenario(tmp_path)


def test_not_utf8(tmp_path):
    path = tmp_path / "my.toml"
    path.write_bytes(b"name = '\xff'\n")
    with pytest.raises(ConfigError, match=r"my\.toml: not a UTF-8"):
        load_scenario(path)


# -- the model in Python ------------------------------------------------------------------------


def test_keyword_construction_errors_name_the_nested_key():
    with pytest.raises(ConfigError, match=r"mpc\.horizn: unknown key"):
        Scenario(name="t", duration=1.0, reference={"kind": "step", "position": [0, 0, 0]},
                 mpc={"horizn": 1.0})  # fmt: skip


def test_model_validate_raises_config_error_too():
    with pytest.raises(ConfigError, match=r"mpc\.horizon: .*greater than 0"):
        Scenario.model_validate(
            {"name": "t", "duration": 1.0, "reference": {"kind": "step", "position": [0, 0, 0]},
             "mpc": {"horizon": -1.0}}
        )  # fmt: skip
    with pytest.raises(ConfigError, match="mass"):
        QuadrotorParams.model_validate({"mass": float("nan")})


def test_step_start_is_filled_from_initial():
    s = Scenario(
        name="t",
        duration=5.0,
        initial={"position": [1.0, 2.0, -3.0], "attitude_deg": [0.0, 0.0, 30.0]},
        reference=StepReference(position=(5.0, 0.0, 0.0), at=1.0),
    )
    assert s.reference.start_position == (1.0, 2.0, -3.0)
    assert s.reference.start_yaw_deg == 30.0
    np.testing.assert_allclose(s.reference.evaluate(0.5), [1, 2, -3, math.radians(30)])
    # an explicit start wins
    s2 = Scenario.model_validate(
        {
            "name": "t",
            "duration": 5.0,
            "initial": {"position": [1.0, 2.0, -3.0]},
            "reference": {"kind": "step", "position": [5, 0, 0], "start_position": [9, 9, 9]},
        }
    )
    assert s2.reference.start_position == (9.0, 9.0, 9.0)


def test_with_controller():
    s = load_scenario("paper-square")
    h = s.with_controller("hinf-integral")
    assert h.inner.controller == "hinf-integral" and s.inner.controller == "chadc"
    assert h.mpc == s.mpc and h.disturbances == s.disturbances
    with pytest.raises(ConfigError, match=r"inner\.controller"):
        s.with_controller("pid")


def test_frozen():
    s = load_scenario("paper-step20")
    with pytest.raises(Exception):  # noqa: B017 - pydantic raises its own ValidationError
        s.duration = 3.0  # type: ignore[misc]


def test_plant_settings_cover_every_vehicle_field():
    # besides the vehicle fields: the model choice and the docs/real-world.md tables drag, motors
    extra = {"model", "drag", "motors"}
    assert set(PlantSettings.model_fields) == set(QuadrotorParams.model_fields) | extra
    vehicle = QuadrotorParams(mass=0.7)
    assert PlantSettings().params(vehicle) is vehicle
    p = PlantSettings(inertia=(1e-2, 1e-2, 2e-2), gravity=9.8).params(vehicle)
    assert p == QuadrotorParams(mass=0.7, inertia=(1e-2, 1e-2, 2e-2), gravity=9.8)
    with pytest.raises(ConfigError, match="inertia"):
        PlantSettings(inertia=(1e-2, 1e-2))


@settings(max_examples=60, deadline=None)
@given(
    att=st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-180, 180)),
    rates=st.tuples(*[st.floats(-10, 10)] * 3),
)
def test_initial_state_maps_body_rates_back(att, rates):
    init = InitialSettings(
        position=(1.0, 2.0, 3.0), velocity=(4.0, 5.0, 6.0), attitude_deg=att, body_rates=rates
    )
    x = init.state()
    assert x.shape == (12,)
    np.testing.assert_array_equal(x[:6], [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(x[6:9], np.radians(att), rtol=1e-15)
    # Omega = Psi(eta) eta_dot, eq. (3); Psi is well conditioned for |phi| <= 80 deg
    np.testing.assert_allclose(euler_rate_matrix(x[6:9]) @ x[9:12], rates, rtol=0, atol=1e-9)


def test_the_inner_loop_tilt_stays_below_the_recovery_tilt(tmp_path):
    """inner.max_tilt_deg (default 70) is what the law may ask for; recovery_tilt_deg (75)
    levels the vehicle: a law that asks for the recovery's tilt is refused, naming both."""
    assert InnerSettings().max_tilt_deg == 70.0 < InnerSettings().recovery_tilt_deg == 75.0
    assert InnerSettings(max_tilt_deg=74.9).max_tilt_deg == 74.9
    with pytest.raises(ConfigError, match=r"max_tilt_deg \(75 deg\) must be below recovery"):
        InnerSettings(max_tilt_deg=75.0)
    p = tmp_path / "tilt.toml"
    p.write_text(
        'name = "t"\nduration = 1.0\n[reference]\nkind = "step"\nposition = [1.0, 0.0, 0.0]\n'
        "[inner]\nmax_tilt_deg = 80.0\nrecovery_tilt_deg = 78.0\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError) as err:
        load_scenario(p)
    assert str(err.value) == (
        f"{p}: inner: max_tilt_deg (80 deg) must be below recovery_tilt_deg (78 deg): the law "
        "would ask for a tilt that the recovery mode levels"
    )
