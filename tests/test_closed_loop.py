"""Closed loop: the paper's section 6 studies (full runs; the compiled engine makes them cheap)."""

from functools import cache

import numpy as np
import pytest

from cadc import QuadrotorParams
from cadc.scenario import Scenario, load_scenario
from cadc.sim import SimStatus, simulate
from cadc.sim.setup import resolve_gains

METRIC_KEYS = {
    "scenario", "controller", "duration_s", "position_rmse_m", "position_error_max_m",
    "final_position_error_m", "tracking_rmse_m", "attitude_max_deg",
    "reference_attitude_max_deg", "reference_constraint_violation", "thrust_range_n",
    "rotor_saturation_fraction", "mpc", "wall_time_s", "realtime_factor",
}  # fmt: skip


@cache
def _run(name, controller=None):
    return simulate(load_scenario(name), controller=controller)


def test_metrics_have_the_spec_keys():
    m = _run("paper-step20").metrics
    assert METRIC_KEYS <= set(m)
    assert set(m["attitude_max_deg"]) == {"roll", "pitch"}
    assert set(m["mpc"]["solve_time_us"]) == {"median", "p99", "max"}
    assert m["duration_s"] == 15.0


@pytest.mark.parametrize("name", ["paper-step20", "paper-step25", "smooth-step20", "smooth-step25"])
def test_steps_keep_the_reference_inside_the_bound(name):
    r = _run(name)
    m = r.metrics
    assert r.status is SimStatus.COMPLETED
    assert m["reference_constraint_violation"] == 0.0
    assert -45.0 <= m["reference_attitude_min_deg"]["pitch"] <= -44.5  # reaches the bound
    assert m["reference_attitude_max_deg"]["pitch"] <= 45.0
    assert m["final_position_error_m"] < 0.05
    assert m["mpc"]["failures"] == 0


def test_paper_configuration_pitch_overshoots_the_reference():
    """docs/guide/paper.md: with continuity 2 the reference pitch rate jumps at each re-plan, so
    the vehicle
    overshoots the -45 deg reference (measured here: about 12.5 deg past the envelope)."""
    m = _run("paper-step20").metrics
    assert m["attitude_envelope_excess_deg"] > 5.0


@pytest.mark.parametrize("name", ["smooth-step20", "smooth-step25"])
def test_default_configuration_flies_within_a_degree_of_the_envelope(name):
    m = _run(name).metrics
    assert m["attitude_envelope_excess_deg"] <= 1.0
    assert m["attitude_tracking_error_max_deg"]["pitch"] < 0.5


def test_square_chadc_recovers_after_each_disturbance_change():
    m = _run("paper-square", "chadc").metrics
    events = m["disturbance_events"]
    assert [e["time_s"] for e in events] == [1.0, 15.0, 20.0]
    for e in events:
        assert e["peak_tracking_error_m"] < 0.7
        assert e["recovery_time_s"] < 5.0
    assert m["tracking_rmse_m"] < 0.2
    assert m["final_position_error_m"] < 0.1


def test_square_baseline_flies_the_same_plan_with_the_same_gain_budget():
    chadc = _run("paper-square", "chadc")
    base = _run("paper-square", "hinf-integral")
    assert base.status is SimStatus.COMPLETED
    # both inner loops follow the same MPC plan over the whole run (initial_condition = "plan":
    # the plan depends only on the reference)
    assert chadc.x_ref.shape == base.x_ref.shape
    np.testing.assert_allclose(chadc.x_ref[:, 0:3], base.x_ref[:, 0:3], rtol=0, atol=1e-9)
    assert base.metrics["final_position_error_m"] < 0.1
    # and with the same gain budget: the baseline's largest gain is CHADC's (the paper's 154)
    # to within the search's tolerance, never above it
    inner = load_scenario("paper-square").inner
    chadc_gains = resolve_gains(inner, QuadrotorParams())
    base_gains = resolve_gains(
        inner.model_copy(update={"controller": "hinf-integral"}), QuadrotorParams()
    )
    budget = float(np.max(np.abs(chadc_gains.K)))
    assert budget == 154.0
    assert 0.97 * budget <= float(np.max(np.abs(base_gains.K))) <= budget


def test_a_vehicle_that_cannot_hover_diverges_with_a_status():
    sc = load_scenario("paper-step20")
    raw = sc.model_dump()
    raw["plant"]["max_rotor_speed"] = 300.0  # 4 rho w^2 = 1.1 N < m g
    r = simulate(Scenario.model_validate(raw))
    # the rotors saturate while the error grows: said plainly (issue 14)
    assert r.status is SimStatus.BEYOND_AUTHORITY
    assert "beyond authority" in r.message and "mostly along z" in r.message
    assert r.t.size < sc.n_steps


def test_model_mismatch_is_lumped_into_d():
    sc = load_scenario("paper-step20")
    raw = sc.model_dump()
    raw["duration"] = 8.0
    raw["reference"]["position"] = (0.0, 0.0, 0.0)  # hover
    raw["plant"]["mass"] = 0.55  # 10 % heavier than the controller believes
    r = simulate(Scenario.model_validate(raw))
    assert r.ok
    # d_z = u (1/m_model - 1/m_plant): g (1 - m_model/m_plant) at the model's hover thrust,
    # g (m_plant/m_model - 1) once the thrust holds the heavier plant
    g = QuadrotorParams().gravity
    assert r.d_true[0, 2] == pytest.approx(g * (1 - 0.5 / 0.55), rel=1e-6)
    assert r.d_true[-1, 2] == pytest.approx(g * (0.55 / 0.5 - 1), rel=1e-3)
    assert r.d_hat[-1, 2] == pytest.approx(r.d_true[-1, 2], rel=5e-3)
    assert abs(r.x[-1, 2]) < 1e-3  # and the observer cancels it: no altitude error


def test_several_scenarios_and_controllers_in_one_process():
    """Caches keyed on equal-valued parameters (a regression: numpy arrays in ==)."""
    for name in ("paper-square", "smooth-step20"):
        sc = load_scenario(name)
        short = Scenario.model_validate({**sc.model_dump(), "duration": 1.0})
        for controller in ("chadc", "hinf-integral"):
            assert simulate(short, controller=controller).ok


def test_metrics_json_is_strict_even_for_a_diverged_run(tmp_path):
    import json

    sc = load_scenario("paper-square")
    raw = sc.model_dump()
    raw["duration"] = 8.0
    raw["plant"]["max_rotor_speed"] = 300.0
    r = simulate(Scenario.model_validate(raw))
    assert r.status is SimStatus.BEYOND_AUTHORITY
    path = tmp_path / "metrics.json"
    r.write_metrics(path)

    def reject(token):
        raise AssertionError(f"non-standard JSON constant {token}")

    m = json.loads(path.read_text(), parse_constant=reject)
    assert m["realtime_factor"] == pytest.approx(m["simulated_s"] / m["wall_time_s"], rel=1e-6)
    assert m["simulated_s"] < 8.0


def test_a_vehicle_too_heavy_for_the_constraints_is_rejected():
    from cadc import ConfigError

    raw = load_scenario("smooth-step20").model_dump()
    raw["vehicle"]["mass"] = 2.0
    with pytest.raises(ConfigError, match="cannot hold hover"):
        Scenario(**raw)
