"""The public Python API of docs/reference/api.md."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import cadc


def test_public_api_shapes():
    assert isinstance(cadc.__version__, str)
    p = cadc.QuadrotorParams()
    xdot = cadc.models.nominal_dynamics(
        np.zeros(12), np.array([p.hover_thrust, 0, 0, 0]), np.zeros(6), p
    )
    assert xdot.shape == (12,)
    A, B, Bd = cadc.models.hover_linearisation(p)
    assert (A.shape, B.shape, Bd.shape) == ((12, 12), (12, 4), (12, 6))
    x, u = cadc.flatness.flat_to_state_input(np.zeros((4, 5)), p)
    assert x.shape == (12,) and u.shape == (4,)
    g = cadc.synthesis.synthesize_chadc(p, gamma=0.8, lam=2.0)
    assert g.K.shape == (4, 12) and g.L.shape == (6, 12) and g.hinf_norm <= 0.8
    sc = cadc.load_scenario("paper-step20")
    r = cadc.simulate(sc)
    assert r.metrics["scenario"] == "paper-step20"


def test_errors_inherit_the_builtins():
    assert issubclass(cadc.ConfigError, ValueError) and issubclass(cadc.ConfigError, cadc.CadcError)
    assert issubclass(cadc.SynthesisError, RuntimeError)


def test_simulate_with_the_papers_gains_imports_no_cvxpy():
    code = (
        "import sys, cadc\n"
        "sc = cadc.load_scenario('paper-step20').model_copy(update={'duration': 1.0})\n"
        "r = cadc.simulate(sc)\n"
        "print(r.status.value, 'cvxpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["completed", "False"]


def test_metrics_are_frozen_typed_and_read_like_metrics_json(tmp_path):
    sc = cadc.load_scenario("paper-step20").model_copy(update={"duration": 1.0})
    r = cadc.simulate(sc)
    m = r.metrics
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.tracking_rmse_m = 0.0  # type: ignore[misc]
    d = m.to_dict()
    assert list(d) == list(m) and d["mpc"]["solves"] == m.mpc.solves == 1
    assert m["attitude_max_deg"] == {
        "roll": m.attitude_max_deg.roll,
        "pitch": m.attitude_max_deg.pitch,
    }
    r.write_metrics(tmp_path / "metrics.json")
    assert json.loads((tmp_path / "metrics.json").read_text()) == json.loads(json.dumps(d))
    with pytest.raises(KeyError):
        m["no_such_metric"]


def test_result_plots_itself():
    import matplotlib

    matplotlib.use("Agg")
    sc = cadc.load_scenario("paper-step20").model_copy(update={"duration": 0.5})
    fig = cadc.simulate(sc).plot()
    assert len(fig.axes) == 4 and all(ax.lines for ax in fig.axes)
