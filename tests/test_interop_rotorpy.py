"""The RotorPy adapter (extra cadc[rotorpy]): frames, parameters, the controller interface.

The whole square in RotorPy's simulator with its wind is examples/rotorpy_square.py, which
tests/test_examples.py runs; here a short flight checks the interface and the frames."""

import math

import numpy as np
import pytest

pytest.importorskip("rotorpy", reason="RotorPy missing: pip install 'cadc[rotorpy]'")

from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.wind.default_winds import ConstantWind
from scipy.spatial.transform import Rotation

from cadc.errors import ConfigError
from cadc.flags import StepFlag
from cadc.interop.rotorpy import (
    RotorpyController,
    fly,
    params_from_rotorpy,
    state_from_rotorpy,
    state_to_rotorpy,
)
from cadc.references import StepReference

HOVER = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3)}


def test_frames_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = rng.normal(size=12)
        x[6:9] = rng.uniform(-1.0, 1.0, 3)
        back = state_from_rotorpy(state_to_rotorpy(x))
        back[8] = x[8] + math.remainder(back[8] - x[8], 2 * math.pi)
        assert np.allclose(back, x, atol=1e-10)


def test_frames_point_the_right_way():
    # 5 m up, RotorPy's y (left of its x) is cadc's -y, yawed 30 deg to the left
    q = Rotation.from_euler("z", 30, degrees=True).as_quat()
    st = {"x": [1.0, 2.0, 5.0], "v": [0.0, 1.0, 0.0], "q": q, "w": [0.0, 0.0, 0.5]}
    x = state_from_rotorpy(st)
    assert np.allclose(x[0:3], [1.0, -2.0, -5.0]) and np.allclose(x[3:6], [0.0, -1.0, 0.0])
    assert x[8] == pytest.approx(math.radians(-30.0))  # z up yaw left = NED yaw right negative
    assert x[11] == pytest.approx(-0.5)
    # RotorPy pitch about its y (left) axis by +10 deg puts the nose down: cadc theta = -10 deg
    st = {**HOVER, "q": Rotation.from_euler("y", 10, degrees=True).as_quat()}
    assert state_from_rotorpy(st)[7] == pytest.approx(math.radians(-10.0))
    # RotorPy roll about x (forward) by +10 deg lowers the right side: cadc phi = +10 deg
    st = {**HOVER, "q": Rotation.from_euler("x", 10, degrees=True).as_quat()}
    assert state_from_rotorpy(st)[6] == pytest.approx(math.radians(10.0))


def test_params_from_the_hummingbird():
    p = params_from_rotorpy(quad_params)
    assert p.mass == 0.5 and p.inertia == (3.65e-3, 3.68e-3, 7.03e-3)
    assert p.arm_length == pytest.approx(math.sqrt(2) * 0.17)  # X layout: equal torque per rotor
    assert p.thrust_coefficient == 5.57e-6 and p.max_rotor_speed == 1500
    with pytest.raises(ConfigError, match="mass"):
        params_from_rotorpy({k: v for k, v in quad_params.items() if k != "mass"})
    with pytest.raises(ConfigError, match="Ixy"):
        params_from_rotorpy({**quad_params, "Ixy": 1e-4})
    with pytest.raises(ConfigError, match="mass"):
        params_from_rotorpy({**quad_params, "mass": float("nan")})
    with pytest.raises(ConfigError, match="num_rotors: cadc models 4 rotors, got 6"):
        params_from_rotorpy({**quad_params, "num_rotors": 6})
    lifted = {**quad_params["rotor_pos"], "r1": np.array([0.12, 0.12, 0.02])}
    with pytest.raises(ConfigError, match="rotor_pos: expected 4 finite hub positions in the body"):
        params_from_rotorpy({**quad_params, "rotor_pos": lifted})


def test_controller_interface_never_raises():
    ref = StepReference(start_position=(0, 0, 0), position=(0, 0, -1.0))
    ctl = RotorpyController(quad_params, ref, 0.01)
    out = ctl.update(0.0, HOVER, None)
    assert set(out) >= {"cmd_thrust", "cmd_moment", "cmd_q", "cmd_motor_speeds"}
    assert out["cmd_thrust"] > 0.0 and out["cmd_moment"].shape == (3,)
    # RotorPy's allocation of the thrust and moments gives the motor speeds it reports
    assert np.sum(quad_params["k_eta"] * out["cmd_motor_speeds"] ** 2) == pytest.approx(
        out["cmd_thrust"], rel=1e-9
    )
    out = ctl.update(0.01, {"x": "broken"}, None)
    assert np.all(np.isfinite(out["cmd_moment"]))
    assert ctl.commands[-1].flags & StepFlag.MEASUREMENT_REJECTED


def test_short_flight_in_rotorpy_with_wind():
    ref = StepReference(start_position=(0, 0, 0), position=(1.0, 1.0, -1.0))
    f = fly(quad_params, ref, 2.0, wind=ConstantWind(1.0, 0.0, 0.0), sim_rate=100.0)
    assert f.exit_status.startswith("Timeout")  # ran to the end (RotorPy's name for it)
    assert f.non_finite_commands == 0 and f.measurement_rejections == 0
    assert f.x.shape == (len(f.t), 12)
    assert f.x[-1, 2] < -0.2  # climbing (NED z up is negative)
    assert f.max_tilt_deg < 30.0
