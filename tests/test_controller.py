"""cadc.Controller (docs/guide/embedding.md): the embedded controller flies what simulate()
flies."""

import math
from pathlib import Path

import numpy as np
import pytest

from cadc.controller import Command, Controller
from cadc.disturbances import sample_disturbances
from cadc.errors import ConfigError, ShapeError
from cadc.flags import StepFlag
from cadc.inner.synthesis import load_gains, paper_gains
from cadc.models.plants import RigidBodyPlant
from cadc.references import StepReference
from cadc.scenario import Scenario, load_scenario
from cadc.settings import InnerSettings, MpcSettings
from cadc.sim import simulate


def _short(name, seconds, **changes):
    raw = load_scenario(name).model_dump()
    raw["duration"] = seconds
    for key, value in changes.items():
        section, field = key.split("__")
        raw[section][field] = value
    return Scenario.model_validate(raw)


PAPER_GAINS = paper_gains(load_scenario("paper-square").vehicle)


#: the baseline's gains as `inner.gains = "paper"` synthesises them (cadc synth), stored: the
#: test is about the loop, and the synthesis takes 20 s
BASELINE_GAINS = Path(__file__).parent / "data" / "baseline_gains.toml"


def _fly_by_hand(sc, compiled, gains=None):
    """A user's own loop: their plant, cadc's Controller, the scenario's disturbance."""
    ctl = Controller.from_scenario(sc, compiled=compiled, gains=gains)
    plant = RigidBodyPlant(sc.plant_params(), sc.initial_state())
    times = np.arange(sc.n_steps) * sc.dt
    force, torque = sample_disturbances(sc.disturbances, times)
    w_max_sq = sc.plant_params().max_rotor_speed ** 2
    xs, us, flags = [], [], []
    ctl.reset(0.0, plant.x)
    for k, t in enumerate(times):
        x = plant.x.copy()
        cmd = ctl.update(t, x)
        xs.append(x)
        us.append(cmd.u)
        flags.append(int(cmd.flags))
        plant.step(np.minimum(cmd.rotor_speeds**2, w_max_sq), force[k], torque[k], sc.dt)
    return np.array(xs), np.array(us), np.array(flags)


@pytest.mark.parametrize(
    "sc",
    [
        _short("paper-square", 2.5),
        _short("paper-square", 2.5, inner__controller="hinf-integral"),
        _short("paper-step20", 1.5),
        _short("paper-square", 2.5, inner__controller="se3"),
    ],
    ids=["square-chadc", "square-hinf", "step20", "square-se3"],
)
def test_controller_flight_equals_simulate(sc):
    gains = load_gains(BASELINE_GAINS) if sc.inner.controller == "hinf-integral" else None
    runs = {e: simulate(sc, engine=e, gains=gains) for e in ("numpy", "compiled")}
    for compiled in (False, True):
        xs, us, flags = _fly_by_hand(sc, compiled, gains)
        for engine, res in runs.items():
            assert res.status.value == "completed"
            assert np.allclose(xs, res.x, rtol=1e-9, atol=1e-9), (compiled, engine)
            assert np.allclose(us, res.u_applied, rtol=1e-9, atol=1e-9), (compiled, engine)
            assert np.array_equal(flags, res.flags), (compiled, engine)


def test_controller_on_the_simulators_measurements():
    """The real world (sensor noise, bias, delay, dropouts; wind; motors) is the plant's side:
    fed what the simulator's controller measured, the Controller commands what it commanded."""
    sc = _short("windy-square", 1.5)
    for engine in ("numpy", "compiled"):
        res = simulate(sc, engine=engine)
        assert np.isnan(res.x_meas).any() or np.any(res.x_meas != res.x)  # a real sensor
        for compiled in (False, True):
            ctl = Controller.from_scenario(sc, compiled=compiled)
            us = np.array([ctl.update(t, y).u for t, y in zip(res.t, res.x_meas, strict=True)])
            assert np.allclose(us, res.u_applied, rtol=1e-9, atol=1e-9), (engine, compiled)


def _controller(compiled=True, **kw):
    sc = _short("paper-step20", 1.0)
    args = dict(params=sc.vehicle, mpc=sc.mpc, inner=sc.inner, reference=sc.reference, dt=sc.dt)
    args.update(kw)
    return Controller(**args, compiled=compiled)


@pytest.mark.parametrize("compiled", [False, True])
def test_command_is_frozen_and_complete(compiled):
    ctl = _controller(compiled)
    ctl.reset(0.0, np.zeros(12))
    cmd = ctl.update(0.0, np.zeros(12))
    assert isinstance(cmd, Command) and cmd.replanned is False  # reset planned at t = 0
    assert cmd.rotor_speeds.shape == (4,) and cmd.torques.shape == (3,) and cmd.u.shape == (4,)
    assert isinstance(cmd.flags, StepFlag)
    wrench = ctl.params.mixing @ cmd.rotor_speeds**2
    assert cmd.thrust == pytest.approx(wrench[0]) and np.allclose(cmd.torques, wrench[1:])
    with pytest.raises(ValueError):
        cmd.u[0] = 1.0
    with pytest.raises(AttributeError):
        cmd.thrust = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("compiled", [False, True])
def test_replans_every_interval_and_never_raises_on_bad_measurements(compiled):
    ctl = _controller(compiled)
    ctl.reset(0.0, np.zeros(12))
    per = round(ctl.replan_interval / ctl.dt)
    flags = []
    for k in range(2 * per + 1):
        meas = np.zeros(12) if k % 7 else np.full(12, np.nan)
        if k == 5:
            meas = "garbage"
        if k == 6:
            meas = np.zeros(3)
        cmd = ctl.update(k * ctl.dt, meas)
        assert np.all(np.isfinite(cmd.rotor_speeds))
        assert cmd.replanned == (k in (per, 2 * per)), k
        flags.append(cmd.flags)
    assert flags[0] & StepFlag.MEASUREMENT_REJECTED
    assert flags[5] & StepFlag.MEASUREMENT_REJECTED and flags[6] & StepFlag.MEASUREMENT_REJECTED
    assert not flags[1] & StepFlag.MEASUREMENT_REJECTED
    cmd = ctl.update(math.nan, np.zeros(12))  # a bad time: one dt after the last call
    assert np.all(np.isfinite(cmd.u))


def test_update_before_reset_starts_as_the_simulator():
    ctl = _controller()
    cmd = ctl.update(0.0, np.zeros(12))  # plans (once) and starts the law at the first call
    assert cmd.replanned and ctl.plan is not None and np.all(np.isfinite(cmd.u))
    assert ctl.mpc.stats.solves == 1
    ctl = _controller()
    cmd = ctl.update(0.0, np.full(12, np.nan))  # nothing measured: the MPC's hold plan
    assert cmd.flags & StepFlag.MEASUREMENT_REJECTED and cmd.flags & StepFlag.MPC_FALLBACK
    assert np.all(np.isfinite(cmd.rotor_speeds))


def test_set_reference_takes_effect_at_the_next_replan():
    ctl = _controller()
    ctl.reset(0.0, np.zeros(12))
    per = round(ctl.replan_interval / ctl.dt)
    before = ctl.plan
    ctl.set_reference({"kind": "step", "start_position": [0, 0, 0], "position": [3.0, 0, -2.0]})
    for k in range(per):
        ctl.update(k * ctl.dt, np.zeros(12))
    assert ctl.plan is before  # not yet re-planned
    ctl.update(per * ctl.dt, np.zeros(12))
    assert ctl.plan is not before
    end = ctl.plan.evaluate(ctl.plan.t_end)[:3, 0]
    assert end[0] > 0.5 and end[2] < -0.3  # heading for the new target
    ctl.set_reference(StepReference(start_position=(0, 0, 0), position=(0, 0, -1)))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"reference": 3.0}, "reference"),
        ({"reference": {"kind": "spiral"}}, "reference"),
        ({"params": {"mass": float("nan")}}, "params"),
        ({"params": {"mass": -1.0}}, "params"),
        ({"mpc": {"horizon": float("inf")}}, "mpc"),
        ({"inner": {"controller": "pid"}}, "inner"),
        ({"dt": float("nan")}, "dt"),
        ({"dt": 0.0007}, "dt"),
        ({"gains": PAPER_GAINS, "inner": {"controller": "hinf-integral"}}, "gains"),
    ],
    ids=[
        "ref-number",
        "ref-kind",
        "mass-nan",
        "mass-negative",
        "horizon-inf",
        "inner",
        "dt-nan",
        "dt-not-dividing",
        "gains-kind",
    ],
)
def test_bad_construction_names_the_argument(kw, match):
    with pytest.raises(ConfigError) as info:
        _controller(**kw)
    assert str(info.value).startswith(match), str(info.value)


def test_bad_reference_shape_and_state():
    class Wrong:
        def evaluate_many(self, ts):
            return np.zeros((len(ts), 3))

    with pytest.raises(ShapeError, match="reference"):
        _controller(reference=Wrong())
    ctl = _controller()
    with pytest.raises(ShapeError, match="state"):
        ctl.reset(0.0, np.zeros(11))
    with pytest.raises(ConfigError, match="state"):
        ctl.reset(0.0, np.full(12, np.nan))
    with pytest.raises(ConfigError, match="scenario"):
        Controller.from_scenario({"name": "x"})  # type: ignore[arg-type]


def test_settings_from_dicts():
    ctl = Controller(
        {"mass": 0.5}, MpcSettings().model_dump(), InnerSettings().model_dump(),
        {"kind": "step", "start_position": [0, 0, 0], "position": [1.0, 0, -1.0]}, 0.001,
    )  # fmt: skip
    ctl.reset(0.0, np.zeros(12))
    assert np.all(np.isfinite(ctl.update(0.0, np.zeros(12)).rotor_speeds))


def test_a_reference_that_fails_or_gives_nan_and_a_bad_time_are_named():
    class Raises:
        def evaluate_many(self, ts):
            raise KeyError("no such waypoint")

    class Nan:
        def evaluate_many(self, ts):
            return np.full((len(ts), 4), np.nan)

    with pytest.raises(ConfigError, match="reference: evaluate_many failed: KeyError"):
        _controller(reference=Raises())
    with pytest.raises(ConfigError, match="evaluate_many returned non-finite values at t = 0, 1"):
        _controller(reference=Nan())
    with pytest.raises(ConfigError, match="mpc: expected MpcSettings or a dict of its keys, got 3"):
        _controller(mpc=3)
    with pytest.raises(ConfigError, match="t: expected a finite time"):
        _controller().reset(float("inf"), np.zeros(12))
