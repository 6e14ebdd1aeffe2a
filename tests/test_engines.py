"""The compiled (numba) engine against the Python reference implementation."""

import numpy as np
import pytest

from cadc.scenario import Scenario, load_scenario
from cadc.sim import simulate


def _short(name, seconds, **changes):
    raw = load_scenario(name).model_dump()
    raw["duration"] = seconds
    for key, value in changes.items():
        section, field = key.split("__")
        raw[section][field] = value
    return Scenario.model_validate(raw)


@pytest.mark.parametrize(
    ("scenario", "controller"),
    [
        (_short("paper-square", 2.5), "chadc"),
        (_short("paper-square", 2.5), "hinf-integral"),
        (_short("paper-step20", 2.0), "chadc"),
        (_short("paper-square", 2.0, plant__model="nominal", plant__mass=0.55), "chadc"),
        (_short("paper-square", 2.0, inner__observer_enabled=False), "chadc"),
        (_short("paper-step20", 1.5, plant__max_rotor_speed=1000.0), "hinf-integral"),
        (_short("paper-square", 2.5), "se3"),
        (_short("windy-square", 2.0), "se3"),
        (_short("paper-step20", 1.5, plant__max_rotor_speed=1000.0), "se3"),
    ],
    ids=[
        "square-chadc",
        "square-hinf",
        "step20",
        "nominal-plant-mismatch",
        "no-observer",
        "weaker-plant-rotors",
        "square-se3",
        "windy-se3",
        "weaker-plant-rotors-se3",
    ],
)
def test_engines_agree(scenario, controller):
    a = simulate(scenario, controller=controller, engine="python")
    b = simulate(scenario, controller=controller, engine="compiled")
    assert a.status == b.status
    for name in ("x", "x_ref", "u_cmd", "u_applied", "d_true"):
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9), name
    assert np.allclose(a.d_hat, b.d_hat, rtol=1e-9, atol=1e-9, equal_nan=True)
    assert np.array_equal(a.flags, b.flags)
    assert a.metrics["position_rmse_m"] == pytest.approx(b.metrics["position_rmse_m"], rel=1e-9)
