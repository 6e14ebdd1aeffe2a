"""Bad input that each layer must refuse with a message naming what is wrong (branches the
scenario and CLI tests do not reach)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cadc import ConfigError, QuadrotorParams, ShapeError, SynthesisError, load_scenario
from cadc.errors import finite_matrix, format_validation_error
from cadc.settings import InnerSettings, MpcSettings, hover_feasibility_problem
from cadc.sim import simulate
from cadc.synthesis import hinf_norm, synthesize_chadc, synthesize_integral_hinf


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"interior_knots": (0.3, 1.2)}, "strictly inside"),
        ({"interior_knots": (0.6, 0.3)}, "strictly increasing"),
        ({"solver": "da qp!"}, "solver name"),
        ({"solver": ""}, "solver name"),
        ({"replan_interval": 7.0, "horizon": 6.0}, "must not exceed the horizon"),
        ({"continuity": 4, "degree": 4}, "needs a B-spline degree above it"),
    ],
)
def test_mpc_settings_refuse(change, words):
    with pytest.raises(ConfigError, match=words):
        MpcSettings(**change)


def test_solver_name_is_lower_cased():
    assert MpcSettings(solver="DAQP").solver == "daqp"
    assert MpcSettings(solver="qp-oases_2").solver == "qp-oases_2"


def test_hover_feasibility():
    s = MpcSettings()
    assert hover_feasibility_problem(s, 0.5, 9.81, 20.0) is None
    assert "cannot hold hover" in hover_feasibility_problem(s, 0.5, 9.81, 1.0)
    margin = s.model_copy(update={"vertical_accel_margin": 9.81})
    assert "would forbid hover" in hover_feasibility_problem(margin, 0.5, 9.81, 20.0)


def test_inner_gains_must_name_something():
    with pytest.raises(ConfigError, match="gains file"):
        InnerSettings(gains="  ")


def test_models_compare_by_value_and_not_with_other_types():
    assert MpcSettings() == MpcSettings()
    assert MpcSettings() != MpcSettings(horizon=7.0)
    assert MpcSettings() != {"horizon": 6.0}  # NotImplemented, then identity: unequal
    assert MpcSettings().__eq__(3) is NotImplemented


def test_format_validation_error_of_a_plain_exception():
    assert format_validation_error(ValueError("plain")) == "plain"


def test_finite_matrix():
    np.testing.assert_array_equal(finite_matrix("M", [[1, 2]], (1, 2)), [[1.0, 2.0]])
    with pytest.raises(ShapeError, match=r"M: expected shape \(2, 2\), got \(1, 2\)"):
        finite_matrix("M", [[1, 2]], (2, 2))
    with pytest.raises(ConfigError, match="M: entries must be finite"):
        finite_matrix("M", [[1, math.inf]], (1, 2), ConfigError)


def test_simulate_refuses_an_unknown_engine():
    sc = load_scenario("paper-step20")
    with pytest.raises(ConfigError, match="engine: expected"):
        simulate(sc, engine="fortran")  # type: ignore[arg-type]


def test_hinf_norm_refuses_bad_shapes_and_values():
    A, B, C = -np.eye(2), np.ones((2, 1)), np.ones((1, 2))
    with pytest.raises(ConfigError, match="inconsistent shapes"):
        hinf_norm(A, np.ones((3, 1)), C)
    with pytest.raises(ConfigError, match=r"expected D of shape \(1, 1\)"):
        hinf_norm(A, B, C, np.ones((2, 2)))
    with pytest.raises(ConfigError, match="must be finite"):
        hinf_norm(A, B * np.nan, C)
    assert hinf_norm(A, np.zeros((2, 1)), C) == 0.0  # no input: only D


def test_hinf_norm_of_a_pure_integrator_chain_peak_at_a_single_crossing():
    # one lightly damped mode only: the Hamiltonian has a single imaginary pair at first
    A = np.array([[-0.01, 1.0], [-1.0, -0.01]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[1.0, 0.0]])
    w = np.linspace(0.9, 1.1, 200001)
    G = [abs((C @ np.linalg.solve(1j * wi * np.eye(2) - A, B))[0, 0]) for wi in w]
    assert hinf_norm(A, B, C, tol=1e-9) == pytest.approx(max(G), rel=1e-6)


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (
            lambda: synthesize_chadc(QuadrotorParams(), radius=0.5, decay=1.0),
            "pole region is empty",
        ),
        (lambda: synthesize_chadc(QuadrotorParams(), observer_radius=0.4), "pole region is empty"),
        (lambda: synthesize_integral_hinf(QuadrotorParams(), radius=0.4), "pole region is empty"),
        (lambda: synthesize_integral_hinf(QuadrotorParams(), max_gain=-1.0), "max_gain"),
        (lambda: synthesize_integral_hinf(QuadrotorParams(), gamma_slack=0.0), "gamma_slack"),
        (lambda: synthesize_chadc(QuadrotorParams(), gamma="big"), "gamma must be a number"),  # type: ignore[arg-type]
    ],
)
def test_synthesis_refuses_arguments(call, words):
    with pytest.raises(ConfigError, match=words):
        call()


def test_lam_beyond_the_margin_is_refused_before_solving():
    with pytest.raises(SynthesisError, match="cannot hold"):
        synthesize_chadc(QuadrotorParams(), gamma=0.8, lam=2000.0)


def test_more_refusals_name_what_is_wrong(tmp_path):
    import cadc
    from cadc.inner.observer import DisturbanceObserver
    from cadc.inner.synthesis import paper_gains
    from cadc.models import hover_linearisation
    from cadc.sim.logfile import read_log
    from cadc.tune import noise_budget

    s = MpcSettings(degree=4, continuity=2, interior_knots=())  # the fewest control points
    assert s.n_control_points == 5 > s.continuity + 1
    with pytest.raises(ConfigError, match=r"duration: expected > 1\.0 s, got 0\.5"):
        noise_budget(paper_gains(), duration=0.5)
    A, B, Bd = hover_linearisation(QuadrotorParams())
    with pytest.raises(ShapeError, match=r"L: expected \(6, 12\), got \(4, 12\)"):
        DisturbanceObserver(np.zeros((4, 12)), A, B, Bd, 0.001)
    with pytest.raises(ConfigError, match=r"expected a \.parquet or \.csv log"):
        read_log(tmp_path / "log.txt")
    (tmp_path / "old.csv").write_text("time,x\n0.0,1.5\n0.001,2.5\n")
    log = read_log(tmp_path / "old.csv")  # a log without the flags column reads as it is
    assert sorted(log) == ["time", "x"] and log["x"].tolist() == [1.5, 2.5]
    assert cadc.Controller.__name__ == "Controller" and cadc.flat.__name__ == "cadc.flat"
    with pytest.raises(AttributeError, match="module 'cadc' has no attribute 'simulte'"):
        cadc.simulte  # noqa: B018


def test_an_mpc_for_a_vehicle_that_cannot_hover_is_refused():
    from cadc.outer.mpc import FlatnessMPC

    sc = load_scenario("paper-step20")
    weak = QuadrotorParams(max_rotor_speed=300.0)
    with pytest.raises(ConfigError) as info:
        FlatnessMPC(sc.mpc, weak, sc.reference)
    assert "cannot hold hover inside the MPC's constraints" in str(info.value)
    assert "raise vehicle.max_rotor_speed" in str(info.value)
