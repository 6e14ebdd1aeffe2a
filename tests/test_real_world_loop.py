"""The real world in the closed loop (issue 11, docs/real-world.md): both engines, seeds, sensors,
motors."""

from __future__ import annotations

import numpy as np
import pytest

import cadc
from cadc.flags import StepFlag
from cadc.sim.logfile import log_columns

SHORT = 1.2  # [s] the numpy engine flies about 3 s of flight per 10 s


def _short(name: str, duration: float = SHORT, **update):
    sc = cadc.load_scenario(name)
    return sc.model_copy(update={"duration": duration, **update})


@pytest.mark.parametrize("name", ["windy-square", "gusty-hover"])
def test_same_seed_same_flight_in_both_engines(name):
    sc = _short(name)
    a = cadc.simulate(sc, engine="compiled")
    b = cadc.simulate(sc, engine="numpy")
    assert a.ok and b.ok
    for field in ("x", "x_ref", "u_applied", "d_true", "d_hat", "wind", "x_meas", "rotor_speeds"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-9, atol=1e-9)
    assert np.array_equal(a.flags, b.flags)
    assert np.abs(a.wind).max() > 1.0  # the wind is there
    if sc.sensors is not None:  # and the controllers see noisy measurements
        assert not np.array_equal(a.x_meas, a.x)


def test_another_seed_another_flight_and_the_same_seed_the_same_one():
    sc = _short("windy-square")
    a, b = cadc.simulate(sc), cadc.simulate(sc)
    c = cadc.simulate(sc.model_copy(update={"seed": 1}))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.wind, b.wind)
    assert not np.allclose(a.wind, c.wind) and not np.allclose(a.x, c.x)


def test_empty_tables_fly_as_none():
    """Zero noise, ideal motors: the same flight up to rounding (sqrt(w^2)^2, Psi^-1 Psi)."""
    base = _short("paper-square", 2.0)
    world = base.model_copy(
        update={
            "sensors": cadc.world.SensorSettings(),
            "faults": cadc.world.FaultSettings(),
            "plant": base.plant.model_copy(update={"motors": cadc.world.MotorSettings()}),
        }
    )
    a, b = cadc.simulate(base), cadc.simulate(world)
    np.testing.assert_allclose(b.x, a.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.u_applied, a.u_applied, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(a.x_meas, a.x)  # without [sensors] the measurement is exact
    np.testing.assert_array_equal(a.wind, 0.0)


def test_without_tables_the_log_holds_the_true_state_and_the_rotor_speeds():
    r = cadc.simulate(_short("paper-step20", 1.0))
    params = cadc.QuadrotorParams()
    # the actual rotor speeds give the applied thrust: rho sum(omega^2) = u
    thrust = params.thrust_coefficient * (r.rotor_speeds**2).sum(axis=1)
    unsaturated = (r.flags & StepFlag.SATURATED) == 0
    np.testing.assert_allclose(thrust[unsaturated], r.u_applied[unsaturated, 0], rtol=1e-9)
    np.testing.assert_array_equal(r.x_meas, r.x)
    names = log_columns()
    assert names[-1] == "flags" and "wind_n" in names and "meas_x" in names
    assert "rotor_speed_4" in names and len(names) == len(r.log_array()[0])


def _sensors(**sensors):
    sc = _short("paper-step20", 1.0)
    return sc.model_copy(update={"sensors": cadc.world.SensorSettings(**sensors)})


def test_a_delay_of_k_steps_is_exact_in_the_loop():
    r = cadc.simulate(_sensors(delay_steps=7))
    np.testing.assert_array_equal(r.x_meas[7:], r.x[:-7])
    np.testing.assert_array_equal(r.x_meas[:7], np.repeat(r.x[:1], 7, axis=0))


def test_a_dropout_reaches_the_controller_as_a_missing_measurement():
    r = cadc.simulate(_sensors(dropout_probability=0.3))
    missing = np.isnan(r.x_meas).all(axis=1)
    assert 0.2 < missing.mean() < 0.4 and r.ok
    rejected = (r.flags & StepFlag.MEASUREMENT_REJECTED) != 0
    np.testing.assert_array_equal(rejected, missing)
    assert np.isfinite(r.u_cmd).all()


def test_noisy_measurements_carry_the_configured_noise():
    r = cadc.simulate(_sensors(position_noise=0.05, position_bias=(0.1, 0.0, 0.0)))
    err = r.x_meas[:, 0:3] - r.x[:, 0:3]
    assert err[:, 0].mean() == pytest.approx(0.1, abs=0.01)
    assert err.std(axis=0) == pytest.approx(np.full(3, 0.05), rel=0.1)


def test_motors_lag_the_command_and_a_degraded_rotor_is_felt():
    sc = _short("paper-step20", 1.5)
    lag = cadc.world.MotorSettings(time_constant=0.05)
    r = cadc.simulate(sc.model_copy(update={"plant": sc.plant.model_copy(update={"motors": lag})}))
    ideal = cadc.simulate(sc)
    assert r.ok
    # the rotors follow the command through a first-order lag: smoother than the ideal ones
    assert (
        np.abs(np.diff(r.rotor_speeds, axis=0)).max()
        < np.abs(np.diff(ideal.rotor_speeds, axis=0)).max()
    )
    fault = cadc.world.FaultSettings(
        rotor=(cadc.world.RotorFault(rotor=1, at=0.5, thrust_scale=0.8),)
    )
    f = cadc.simulate(sc.model_copy(update={"faults": fault}))
    # the lost thrust shows in the lumped disturbance the plant feels from the onset on
    after = f.t >= 0.5
    assert np.abs(f.d_true[after, 3:6]).max() > 10 * np.abs(ideal.d_true[after, 3:6]).max()


def test_the_run_figures_add_the_wind_felt_and_its_spectrum(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from cadc.report.plots import run_figures

    sc = _short("gusty-hover", 2.0)
    paths = run_figures(cadc.simulate(sc), tmp_path, sc.mpc.max_tilt_deg, sc.wind)
    assert tmp_path / "wind.png" in paths and (tmp_path / "wind.png").stat().st_size > 10_000
    calm = _short("paper-step20", 1.0)
    assert not any(p.name == "wind.png" for p in run_figures(cadc.simulate(calm), tmp_path, 45.0))
