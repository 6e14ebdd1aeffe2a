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
