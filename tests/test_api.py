"""The public Python API of SPEC §8."""

import numpy as np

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
    x, u = cadc.flat.flatness.flat_to_state_input(np.zeros((4, 5)), p)
    assert x.shape == (12,) and u.shape == (4,)
    g = cadc.inner.synthesis.synthesize_chadc(p, gamma=0.8, lam=2.0)
    assert g.K.shape == (4, 12) and g.L.shape == (6, 12) and g.hinf_norm <= 0.8
    sc = cadc.load_scenario("paper-step20")
    r = cadc.simulate(sc)
    assert r.metrics["scenario"] == "paper-step20"


def test_errors_inherit_the_builtins():
    assert issubclass(cadc.ConfigError, ValueError) and issubclass(cadc.ConfigError, cadc.CadcError)
    assert issubclass(cadc.SynthesisError, RuntimeError)
