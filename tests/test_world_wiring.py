"""The flight's world is wired from the scenario: each table's setting, measured in a flight.

Each test writes a scenario file, flies it, and compares what the log shows with the formula
of the setting: a motor reaches 63.2 % of a commanded step after its time constant, the log
shear scales the mean wind by ln(h / z0) / ln(20 ft / z0), the rotor drag at rest in a wind
is sum(omega_i) k_d w, and a faulty rotor loses (1 - thrust_scale) of its thrust.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cadc import controller as controller_module
from cadc.scenario import load_scenario
from cadc.sim.setup import hover_rotor_speeds
from cadc.sim.simulator import simulate

HOVER = """
name = "wiring"
duration = {duration}
dt = 0.001
seed = 3

[initial]
position = [0.0, 0.0, {z}]

[reference]
kind = "step"
position = [0.0, 0.0, {z}]
"""


def _flight(tmp_path, body: str, *, duration: float = 0.2, z: float = -5.0, engine="numpy"):
    path = tmp_path / "wiring.toml"
    path.write_text(HOVER.format(duration=duration, z=z) + body, encoding="utf-8")
    sc = load_scenario(path)
    return sc, simulate(sc, engine=engine)


def test_a_motor_reaches_63_percent_of_a_step_after_its_time_constant(tmp_path, monkeypatch):
    tau, t0, dt = 0.04, 0.05, 0.001
    real = controller_module.Controller.update
    step = {}

    def update(self, t, y):
        out = real(self, t, y)
        if t >= t0 - 1e-12:  # from t0 on, every rotor is commanded 1.2 x its hover speed
            return dataclasses.replace(out, rotor_speeds=step["to"])
        return out

    monkeypatch.setattr(controller_module.Controller, "update", update)
    path = tmp_path / "m.toml"
    path.write_text(
        HOVER.format(duration=0.15, z=-5.0)
        + f"\n[plant.motors]\ntime_constant = {tau}\nmin_speed = 0.0\n",
        encoding="utf-8",
    )
    sc = load_scenario(path)
    hover = hover_rotor_speeds(sc.vehicle)
    step["to"] = 1.2 * hover
    res = simulate(sc, engine="numpy")
    k0 = round(t0 / dt)
    # rotor_speeds[k] is the speed at the end of step k: just before t0 the rotors are where
    # the closed loop had them; the command then steps and is held
    w0 = res.rotor_speeds[k0 - 1]
    n = round(tau / dt)
    frac = (res.rotor_speeds[k0 - 1 + n] - w0) / (step["to"] - w0)
    np.testing.assert_allclose(frac, 1.0 - math.exp(-1.0), rtol=1e-9)  # 63.2 % at tau
    half = (res.rotor_speeds[k0 - 1 + n // 2] - w0) / (step["to"] - w0)
    np.testing.assert_allclose(half, 1.0 - math.exp(-0.5), rtol=1e-9)


LOG_SHEAR = """
[wind]
mean = [4.0, -2.0, 0.0]
turbulence = "none"
shear = "{shear}"
"""


def _ln_profile(h_m: float) -> float:
    # MIL-F-8785C: W(h) = W20 ln(h / z0) / ln(20 ft / z0), z0 = 0.15 ft, written out here
    h_ft = min(max(h_m / 0.3048, 10.0), 1000.0)
    return math.log(h_ft / 0.15) / math.log(20.0 / 0.15)


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_the_log_shear_profile_between_two_heights(tmp_path, engine):
    _, low = _flight(tmp_path, LOG_SHEAR.format(shear="log"), z=-5.0, engine=engine)
    _, high = _flight(tmp_path, LOG_SHEAR.format(shear="log"), z=-40.0, engine=engine)
    w_low, w_high = low.wind[0], high.wind[0]  # at the start: exactly 5 m and 40 m up
    np.testing.assert_allclose(w_low, np.array([4.0, -2.0, 0.0]) * _ln_profile(5.0), rtol=1e-12)
    np.testing.assert_allclose(w_high[:2] / w_low[:2], _ln_profile(40.0) / _ln_profile(5.0))
    assert w_high[0] / w_low[0] == pytest.approx(1.4429, abs=1e-4)  # ln(131.2/.15) / ln(16.4/.15)
    _, flat = _flight(tmp_path, LOG_SHEAR.format(shear="none"), z=-40.0, engine=engine)
    np.testing.assert_array_equal(flat.wind[0], [4.0, -2.0, 0.0])


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_the_rotor_drag_force_at_a_known_airspeed(tmp_path, engine):
    kd, kz = 2e-4, 3e-4
    body = (
        '\n[wind]\nmean = [3.0, 1.0, 0.0]\nturbulence = "none"\nshear = "none"\n'
        f"\n[plant.drag]\nparasitic = [0.0, 0.0, 0.0]\nrotor = [{kd}, {kd}, {kz}]\n"
    )
    sc, res = _flight(tmp_path, body, engine=engine)
    # at the first step the vehicle is at rest and level: airspeed v - w = -w, in the body frame
    # too; each hub feels -omega_i diag(k) (v - w), so the force is sum(omega_i) k_d w
    omega = res.rotor_speeds[0]
    force = omega.sum() * np.array([kd * 3.0, kd * 1.0, 0.0])
    np.testing.assert_allclose(res.d_true[0, :3], force / sc.plant_params().mass, rtol=1e-9)
    assert abs(res.d_true[0, 0]) > 0.3  # a clearly measurable force: ~0.36 m/s^2


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_a_faulty_rotor_gives_its_scale_of_the_thrust(tmp_path, engine):
    scale, at = 0.25, 0.1
    body = f"\n[[faults.rotor]]\nrotor = 2\nat = {at}\nthrust_scale = {scale}\n"
    sc, res = _flight(tmp_path, body, engine=engine)
    p = sc.plant_params()
    k = round(at / sc.dt)
    # before the fault the plant is the model: no lumped disturbance
    assert np.max(np.abs(res.d_true[:k])) < 1e-9
    # at the fault's first step the vehicle is still level: the lost thrust is
    # (1 - scale) rho omega_2^2 along the body's -z, the vertical acceleration's deficit
    omega2 = res.rotor_speeds[k, 1]
    lost = (1.0 - scale) * p.thrust_coefficient * omega2**2
    level = np.max(np.abs(res.x[k, 6:8]))
    assert level < 1e-3
    assert res.d_true[k, 2] == pytest.approx(lost / p.mass, rel=2e-3)


# -- every table's setting reaches the World both engines fly ------------------------------------

FULL = """
[wind]
mean = [3.0, -1.0, 0.5]
turbulence = "light"
shear = "log"
min_airspeed = 2.5

[plant.drag]
parasitic = [1e-3, 2e-3, 3e-3]
rotor = [1e-4, 1e-4, 2e-4]

[plant.motors]
time_constant = 0.02
min_speed = 50.0
max_speed = 1100.0
thrust_scale = [1.0, 0.9, 1.05, 0.95]

[sensors]
position_noise = 0.01
velocity_noise = 0.02
attitude_noise_deg = 0.1
rate_noise_deg = 0.2
position_bias = [0.1, 0.0, 0.0]
attitude_bias_deg = [0.0, 1.0, 0.0]
delay_steps = 3
dropout_probability = 0.2

[faults]
nan_probability = 0.1
qp_failure_probability = 1.0
rotor = [{ rotor = 3, at = 0.05, thrust_scale = 0.5 }, { rotor = 1, at = 0.1, thrust_scale = 0.8 }]
"""


def _scenario(tmp_path, body: str, duration: float = 0.25):
    path = tmp_path / "full.toml"
    path.write_text(HOVER.format(duration=duration, z=-5.0) + body, encoding="utf-8")
    return load_scenario(path)


def test_every_table_reaches_the_world(tmp_path):
    from cadc.models.drag import rotor_positions
    from cadc.sim.setup import build_world
    from cadc.world import draw_world

    sc = _scenario(tmp_path, FULL)
    w = build_world(sc)
    n = sc.n_steps
    n_replans = -(-n // sc.steps_per_replan)
    d = draw_world(sc.seed, n, n_replans, sc.wind, sc.sensors, sc.faults)
    assert w.sensing and w.motors and w.windy and w.shear and w.turbulent and w.drag_on
    np.testing.assert_array_equal(w.noise, d.sensor_noise)
    np.testing.assert_array_equal(w.dropped, d.dropped)
    np.testing.assert_array_equal(w.faults, d.channel_faults)
    np.testing.assert_array_equal(w.turbulence, d.turbulence)
    np.testing.assert_array_equal(w.qp_failures, d.qp_failures)
    assert w.qp_failures.shape == (n_replans,) and w.qp_failures.all()
    assert w.turbulence.shape == (n + 1, 5)
    bias = np.zeros(12)
    bias[0], bias[7] = 0.1, math.radians(1.0)
    np.testing.assert_allclose(w.bias, bias, rtol=1e-15)
    assert w.delay == 3
    assert (w.tau, w.min_speed, w.max_speed) == (0.02, 50.0, 1100.0)
    np.testing.assert_array_equal(w.base_scale, [1.0, 0.9, 1.05, 0.95])
    np.testing.assert_array_equal(w.fault_rotor, [2, 0])
    np.testing.assert_array_equal(w.fault_at, [0.05, 0.1])
    np.testing.assert_array_equal(w.fault_scale, [0.5, 0.8])
    np.testing.assert_array_equal(w.mean20, [3.0, -1.0, 0.5])
    assert w.w20 == sc.wind.w20_mps > 0 and w.min_airspeed == 2.5
    np.testing.assert_array_equal(w.drag.parasitic, [1e-3, 2e-3, 3e-3])
    np.testing.assert_array_equal(w.drag.rotor, [1e-4, 1e-4, 2e-4])
    np.testing.assert_array_equal(w.drag.positions, rotor_positions(sc.plant_params().arm_length))
    for name in ("noise", "bias", "faults", "base_scale", "fault_at", "fault_scale", "mean20"):
        assert getattr(w, name).dtype == np.float64, name
    assert w.fault_rotor.dtype == np.int64 and w.dropped.dtype == bool


def test_a_world_without_tables_is_the_empty_world(tmp_path):
    from cadc.sim.setup import build_world, empty_world

    sc = _scenario(tmp_path, "")
    w, e = build_world(sc), empty_world(sc.n_steps)
    assert w._fields == e._fields
    for name, a, b in zip(w._fields, w, e, strict=True):
        if name == "drag":  # zero drag, at the vehicle's hubs (the empty world's at zero)
            np.testing.assert_array_equal(a.parasitic, b.parasitic)
            np.testing.assert_array_equal(a.rotor, b.rotor)
            assert a.positions.shape == b.positions.shape == (4, 3)
            continue
        if name == "qp_failures":  # one per re-plan (the empty world's: one per step, enough)
            assert a.shape == (1,) and b.shape == (sc.n_steps,) and not a.any() and not b.any()
            assert a.dtype == b.dtype == bool
            continue
        if name == "max_speed":
            assert a == sc.plant_params().max_rotor_speed and b == 1.0
            continue
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
        else:
            assert type(a) is type(b) and a == b, name
    # the drag of no table is zero, at the vehicle's hubs
    np.testing.assert_array_equal(w.drag.parasitic, np.zeros(3))
    np.testing.assert_array_equal(w.drag.rotor, np.zeros(3))
    assert w.noise.shape == (1, 12) and w.dropped.shape == (1,) and w.faults.shape == (1, 12)
    assert w.turbulence.shape == (1, 5)


def test_bad_values_alone_make_a_sensing_world_and_rotor_faults_alone_a_motor_world(tmp_path):
    from cadc.sim.setup import build_world

    sc = _scenario(tmp_path, "\n[faults]\nnan_probability = 0.3\n")
    w = build_world(sc)
    assert w.sensing and not w.motors and w.delay == 0 and not np.any(w.bias)
    assert w.noise.shape == (sc.n_steps, 12) and not np.any(w.noise)
    assert w.faults.shape == (sc.n_steps, 12) and np.isnan(w.faults).any()
    assert w.dropped.shape == (sc.n_steps,) and not w.dropped.any()
    quiet = build_world(_scenario(tmp_path, "\n[faults]\nqp_failure_probability = 0.3\n"))
    assert not quiet.sensing and quiet.faults.shape == (1, 12) and not np.any(quiet.faults)
    rotor = build_world(
        _scenario(tmp_path, "\n[[faults.rotor]]\nrotor = 4\nat = 0.0\nthrust_scale = 0.7\n")
    )
    assert rotor.motors and rotor.tau == 0.0 and rotor.min_speed == 0.0
    assert rotor.max_speed == sc.plant_params().max_rotor_speed
    np.testing.assert_array_equal(rotor.base_scale, np.ones(4))
    calm = build_world(_scenario(tmp_path, '\n[wind]\nmean = [1.0, 0.0, 0.0]\nshear = "none"\n'))
    assert calm.windy and not calm.shear and not calm.turbulent and calm.w20 == 0.0
    assert calm.min_airspeed == 1.0 and calm.turbulence.shape == (1, 5)
    motors = build_world(_scenario(tmp_path, "\n[plant.motors]\ntime_constant = 0.01\n"))
    assert motors.max_speed == sc.plant_params().max_rotor_speed


def test_the_hover_rotor_speeds_and_the_disturbance_times(tmp_path):
    from cadc.params import QuadrotorParams
    from cadc.sim.setup import disturbance_event_times

    p = QuadrotorParams(mass=0.6)
    w = hover_rotor_speeds(p)
    # four equal rotors carry the weight: rho sum(omega^2) = m g
    np.testing.assert_allclose(w, math.sqrt(p.mass * p.gravity / (4 * p.thrust_coefficient)))
    strong = QuadrotorParams(thrust_coefficient=10.0)  # rotors so strong that omega < 1 rad/s
    np.testing.assert_allclose(hover_rotor_speeds(strong), math.sqrt(0.5 * 9.81 / 40.0))
    body = (
        '\n[[disturbances]]\nkind = "step"\nstart = 0.1\nforce = [1.0, 0.0, 0.0]\n'
        '\n[[disturbances]]\nkind = "step"\nstart = 0.1\nstop = 0.2\nforce = [0.0, 1.0, 0.0]\n'
        '\n[[disturbances]]\nkind = "step"\nstart = 0.05\nstop = 0.9\nforce = [0.0, 1.0, 0.0]\n'
    )
    body += (
        '\n[[disturbances]]\nkind = "gust"\nstart = 0.25\nduration = 0.125\nforce = [1.0, 0, 0]\n'
    )
    body += '\n[[disturbances]]\nkind = "step"\nstart = 0.0\nstop = 0.5\nforce = [0, 0, 1.0]\n'
    sc = _scenario(tmp_path, body, duration=0.5)
    # sorted, once each, within the run [0, duration); a gust stops after its duration
    assert disturbance_event_times(sc) == [0.0, 0.05, 0.1, 0.2, 0.25, 0.375]


@pytest.mark.parametrize("model", ["rigid-body", "nominal"])
def test_the_plant_is_the_scenario_plant_model_with_its_drag(tmp_path, model):
    from cadc.models.plants import NominalPlant, RigidBodyPlant
    from cadc.sim.setup import build_plant, build_world

    body = (
        f'\n[plant]\nmodel = "{model}"\nmass = 0.55\n'
        "\n[plant.drag]\nparasitic = [1e-3, 1e-3, 1e-3]\nrotor = [1e-4, 1e-4, 1e-4]\n"
    )
    path = tmp_path / "p.toml"
    path.write_text(HOVER.format(duration=0.2, z=-7.0) + body, encoding="utf-8")
    sc = load_scenario(path)
    drag = build_world(sc).drag
    plant = build_plant(sc, drag)
    assert type(plant) is (RigidBodyPlant if model == "rigid-body" else NominalPlant)
    assert plant.params == sc.plant_params() and plant.params.mass == 0.55
    assert plant.drag is drag and build_plant(sc).drag is None
    np.testing.assert_allclose(plant.x, sc.initial_state(), atol=1e-15)
    assert plant.x[2] == -7.0
