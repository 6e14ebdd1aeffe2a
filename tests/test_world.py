"""docs/real-world.md tables (cadc.world, hooked into cadc.scenario): validation, errors, seeds,
built-ins."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cadc import ConfigError
from cadc.cli import app
from cadc.models.wind import TURBULENCE_W20
from cadc.scenario import Scenario, load_scenario
from cadc.world import (
    STREAMS,
    FaultSettings,
    SensorSettings,
    WindSettings,
    draw_world,
    world_streams,
)

HEAD = 'name = "w"\nduration = 1.0\n'
REF = '\n[reference]\nkind = "step"\nposition = [1.0, 0.0, 0.0]\n'
FULL = (
    HEAD
    + "seed = 7\n"
    + REF
    + """
[wind]
mean = [4.0, 0.0, 0.0]
turbulence = "moderate"

[plant.drag]
parasitic = [5e-3, 5e-3, 1e-2]
rotor = [1.2e-4, 1.2e-4, 2.3e-4]

[plant.motors]
time_constant = 0.03
min_speed = 0.0
thrust_scale = [1, 1, 1, 0.9]

[sensors]
position_noise = 0.02
velocity_noise = 0.05
attitude_noise_deg = 0.3
rate_noise_deg = 1.0
position_bias = [0.0, 0.0, 0.0]
attitude_bias_deg = [0.0, 0.0, 0.0]
delay_steps = 2
dropout_probability = 0.01

[faults]
nan_probability = 0.001
qp_failure_probability = 0.1
[[faults.rotor]]
rotor = 1
at = 10.0
thrust_scale = 0.7
"""
)
runner = CliRunner()


def _load(tmp_path: Path, text: str) -> Scenario:
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


# -- tables ----------------------------------------------------------------------------------------


def test_spec_example_validates(tmp_path):
    s = _load(tmp_path, FULL)
    assert s.seed == 7
    assert s.wind is not None and s.wind.w20_mps == TURBULENCE_W20["moderate"]
    assert s.plant.drag is not None and s.plant.drag.rotor == (1.2e-4, 1.2e-4, 2.3e-4)
    assert s.plant.motors is not None and s.plant.motors.thrust_scale == (1, 1, 1, 0.9)
    assert s.sensors is not None and s.sensors.delay_steps == 2
    assert s.faults is not None and s.faults.rotor[0].rotor == 1
    # drag and motors are not vehicle-parameter overrides
    assert s.plant.overrides() == {}
    idx, at, scale = s.faults.rotor_arrays()
    assert idx.tolist() == [0] and at.tolist() == [10.0] and scale.tolist() == [0.7]


def test_without_the_tables_nothing_changes(tmp_path):
    s = _load(tmp_path, HEAD + REF)
    assert (s.seed, s.wind, s.sensors, s.faults, s.plant.drag, s.plant.motors) == (
        0,
        None,
        None,
        None,
        None,
        None,
    )
    assert s.plant_params() == s.vehicle


def test_empty_tables_take_documented_defaults(tmp_path):
    s = _load(tmp_path, HEAD + REF + "[wind]\n[plant.drag]\n[plant.motors]\n[sensors]\n[faults]\n")
    assert s.wind is not None and not s.wind.turbulent and s.wind.min_airspeed == 1.0
    assert s.plant.drag is not None and s.plant.drag.parasitic == (5e-3, 5e-3, 1e-2)
    assert s.plant.drag.rotor == (1.19e-4, 1.19e-4, 2.32e-4)  # RotorPy's Hummingbird
    assert s.plant.motors is not None and s.plant.motors.time_constant == 0.0
    assert s.sensors is not None and not s.sensors.sigmas().any()
    assert s.faults is not None and s.faults.rotor == ()


def test_w20_instead_of_a_name():
    assert WindSettings(w20=10.0).w20_mps == 10.0
    assert WindSettings(turbulence="none").w20_mps == 0.0
    assert WindSettings().w20_mps == 0.0


def test_sensor_units():
    s = SensorSettings(attitude_noise_deg=180.0, rate_noise_deg=90.0, rate_bias_deg=(0, 0, 180))
    np.testing.assert_allclose(s.sigmas(), [0.0, 0.0, np.pi, np.pi / 2])
    assert s.bias()[11] == pytest.approx(np.pi)


BAD = {
    "negative-sigma": ("[sensors]\nposition_noise = -0.1\n", "sensors.position_noise"),
    "negative-rate-noise": ("[sensors]\nrate_noise_deg = -1\n", "sensors.rate_noise_deg"),
    "negative-tau": ("[plant.motors]\ntime_constant = -0.01\n", "plant.motors.time_constant"),
    "negative-drag": ("[plant.drag]\nrotor = [1e-4, -1e-4, 2e-4]\n", "plant.drag.rotor[1]"),
    "dropout>1": ("[sensors]\ndropout_probability = 1.5\n", "sensors.dropout_probability"),
    "nan-prob<0": ("[faults]\nnan_probability = -0.1\n", "faults.nan_probability"),
    "qp-prob>1": ("[faults]\nqp_failure_probability = 2\n", "faults.qp_failure_probability"),
    "delay-fraction": ("[sensors]\ndelay_steps = 1.5\n", "sensors.delay_steps"),
    "delay-float": ("[sensors]\ndelay_steps = 2.0\n", "sensors.delay_steps"),
    "delay-negative": ("[sensors]\ndelay_steps = -1\n", "sensors.delay_steps"),
    "delay-string": ('[sensors]\ndelay_steps = "2"\n', "sensors.delay_steps"),
    "unknown-wind-key": ("[wind]\nspeed = 3.0\n", "wind.speed"),
    "unknown-drag-key": ("[plant.drag]\nlinear = [1, 1, 1]\n", "plant.drag.linear"),
    "unknown-fault-key": (
        "[[faults.rotor]]\nrotor = 1\nthrust_scale = 0.5\nwhen = 1\n",
        "faults.rotor[0].when",
    ),
    "bad-turbulence": ('[wind]\nturbulence = "hurricane"\n', "wind.turbulence"),
    "two-intensities": ('[wind]\nturbulence = "light"\nw20 = 3.0\n', "wind.w20"),
    "wind-two-vector": ("[wind]\nmean = [4.0, 0.0]\n", "wind.mean"),
    "scale-three": ("[plant.motors]\nthrust_scale = [1, 1, 1]\n", "plant.motors.thrust_scale"),
    "rotor-5": ("[[faults.rotor]]\nrotor = 5\nthrust_scale = 0.5\n", "faults.rotor[0].rotor"),
    "min-above-max": ("[plant.motors]\nmin_speed = 1300.0\n", "plant.motors.min_speed"),
    "negative-seed": ("", "seed"),
    "nan-sigma": ("[sensors]\nvelocity_noise = nan\n", "sensors.velocity_noise"),
}


def _bad_text(case: str) -> str:
    table, _ = BAD[case]
    return HEAD + ("seed = -1\n" if case == "negative-seed" else "") + REF + table


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_names_the_key(tmp_path, case):
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, _bad_text(case))
    assert BAD[case][1] in str(err.value), str(err.value)


@pytest.mark.parametrize("case", sorted(BAD))
def test_cli_exits_2_naming_the_key(tmp_path, case):
    path = tmp_path / f"{case}.toml"
    path.write_text(_bad_text(case), encoding="utf-8")
    out = tmp_path / "never"
    res = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert BAD[case][1] in res.output
    assert not out.exists()


def test_cli_bad_table_in_a_fresh_process_has_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_bad_text("delay-fraction"), encoding="utf-8")
    res = subprocess.run(
        [sys.executable, "-c", "from cadc.cli import main; main()", "run", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 2
    assert "sensors.delay_steps" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


# -- seeds -----------------------------------------------------------------------------------------


def _draws(seed, n=500, sensors=True, faults=True):
    return draw_world(
        seed,
        n,
        5,
        WindSettings(turbulence="moderate"),
        SensorSettings(position_noise=0.1, dropout_probability=0.2) if sensors else None,
        FaultSettings(nan_probability=0.1, qp_failure_probability=0.5) if faults else None,
    )


def test_same_seed_same_numbers_other_seed_other_numbers():
    a, b, c = _draws(3), _draws(3), _draws(4)
    for name in ("turbulence", "sensor_noise", "dropped", "channel_faults", "qp_failures"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert not np.array_equal(getattr(a, name), getattr(c, name), equal_nan=True), name


def test_streams_are_independent_of_the_other_tables():
    full, bare = _draws(9), _draws(9, sensors=False, faults=False)
    np.testing.assert_array_equal(full.turbulence, bare.turbulence)
    assert bare.sensor_noise is None and bare.channel_faults is None and bare.qp_failures is None
    assert draw_world(9, 10, 1, None, None, None).turbulence is None


def test_stream_order_is_the_documented_contract():
    assert STREAMS[:5] == (
        "turbulence",
        "sensor_noise",
        "dropouts",
        "channel_faults",
        "qp_failures",
    )
    children = np.random.SeedSequence(12).spawn(len(STREAMS))
    streams = world_streams(12)
    for i, name in enumerate(STREAMS):
        want = np.random.default_rng(children[i]).random(3)
        np.testing.assert_array_equal(streams[name].random(3), want)
    # the turbulence noise is the first draw of its stream
    np.testing.assert_array_equal(
        _draws(12).turbulence, np.random.default_rng(children[0]).standard_normal((501, 5))
    )


# -- the real-world built-ins -------------------------------------------------------------------


@pytest.mark.parametrize("name", ["windy-square", "gusty-hover"])
def test_real_world_builtins_validate(name):
    s = load_scenario(name)
    assert s.name == name and s.wind is not None and s.plant.drag is not None
    assert s.plant.motors is not None and s.plant.motors.time_constant == 0.03


def test_windy_square_is_the_issue_s_configuration():
    s = load_scenario("windy-square")
    square = load_scenario("paper-square")
    assert s.wind is not None and s.wind.mean == (4.0, 0.0, 0.0) and s.wind.turbulence == "moderate"
    assert s.sensors is not None and s.sensors.position_noise > 0
    # the paper's MPC configuration, with the disturbance-aware rows and their feedback margin
    # (the defaults); the paper's square pins the paper's rows
    assert s.reference == square.reference
    assert s.mpc == square.mpc.model_copy(
        update={"disturbance_rows": True, "feedback_margin_deg": 5.0}
    )
    # the windy square flies cadc's tuned designs on the envelope scheme; the paper's square
    # its printed gains on the linear one
    assert s.inner == square.inner.model_copy(update={"gains": "cadc", "scheme": "envelope"})
    assert s.disturbances == ()
