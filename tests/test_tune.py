"""Issue 13: the observer's bandwidths as design parameters, the budgets, the design search."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from cadc import ConfigError, QuadrotorParams
from cadc.cli import app
from cadc.inner.synthesis import (
    ChadcGains,
    IntegralHinfGains,
    load_gains,
    paper_gains,
    save_gains,
    synthesize_chadc,
)
from cadc.inner.synthesis.files import shipped_gains
from cadc.models import hover_linearisation
from cadc.tune import gain_budget, noise_budget

runner = CliRunner()


def _in_region(eigs, decay, radius, tol=1e-6):
    return np.all(eigs.real <= -decay * (1 - tol)) and np.all(np.abs(eigs) <= radius * (1 + tol))


@pytest.mark.parametrize(
    ("gamma", "trans", "rot"),
    [(0.8, (2.0, 8.0), (10.0, 40.0)), (0.3, (4.0, 6.0), (1.0, 3.0))],
)
def test_observer_regions_are_placed_separately(gamma, trans, rot):
    g = synthesize_chadc(gamma=gamma, observer_translational=trans, observer_rotational=rot)
    _, _, Bd = hover_linearisation(QuadrotorParams())
    np.testing.assert_allclose(Bd.T @ Bd, np.eye(6))  # Bd picks the six rows
    M = -g.L @ Bd
    # block structured: translational (d_x, d_y, d_z) and rotational (d_phi, d_theta, d_psi)
    assert np.max(np.abs(M[:3, 3:])) < 1e-9 and np.max(np.abs(M[3:, :3])) < 1e-9
    assert _in_region(np.linalg.eigvals(M[:3, :3]), *trans)
    assert _in_region(np.linalg.eigvals(M[3:, 3:]), *rot)
    assert g.hinf_norm <= gamma * (1 + 1e-6)  # the independent H-infinity check still holds
    assert np.max(g.controller_poles.real) < 0
    assert g.design["observer_translational_decay"] == trans[0]
    assert g.design["observer_rotational_radius"] == rot[1]


def test_empty_observer_region_is_rejected():
    with pytest.raises(ConfigError, match="observer_rotational"):
        synthesize_chadc(observer_rotational=(5.0, 4.0))


def test_design_round_trips_and_version_1_files_load(tmp_path):
    g = synthesize_chadc(gamma=0.5, observer_translational=(1.0, 4.0))
    back = load_gains(save_gains(tmp_path / "g.toml", g, command="cadc synth ..."))
    assert isinstance(back, ChadcGains) and back.design == g.design
    old = {
        "kind": "chadc",
        "version": 1,
        "mass": 0.5,
        "gamma": 0.8,
        "lam": 2.0,
        "K": paper_gains().K.tolist(),
        "L": paper_gains().L.tolist(),
    }
    path = tmp_path / "old.toml"
    with path.open("wb") as f:
        tomli_w.dump(old, f)
    assert load_gains(path).design == {}


def test_gain_budget_and_noise_budget():
    paper = paper_gains()
    assert gain_budget(paper) == 154.0
    quiet = noise_budget(paper, sensors={})
    base = noise_budget(paper)
    double = noise_budget(
        paper,
        sensors={
            "position_noise": 0.04,
            "velocity_noise": 0.1,
            "attitude_noise_deg": 0.6,
            "rate_noise_deg": 1.2,
        },
    )
    assert quiet < 1e-6 < base  # no noise, no deviation in hover
    assert double == pytest.approx(2 * base, rel=0.05)  # linear in the noise


def test_shipped_designs_load_and_respect_the_budget():
    c, b = shipped_gains("chadc"), shipped_gains("hinf-integral")
    assert isinstance(c, ChadcGains) and isinstance(b, IntegralHinfGains)
    assert gain_budget(c) <= 154.0 and gain_budget(b) <= 154.0
    assert c.hinf_norm <= c.gamma * (1 + 1e-6)
    assert "cadc tune" in (load_gains_command(c.source) or "")


def test_shipped_chadc_passes_no_more_sensor_noise_than_the_shipped_baseline():
    # docs/guide/fairness.md's noise budget, binding: the baseline's own (17.83 rad/s), CHADC's
    # 16.74
    params = QuadrotorParams()
    c, b = shipped_gains("chadc"), shipped_gains("hinf-integral")
    assert noise_budget(c, params) <= noise_budget(b, params)


def load_gains_command(path: str) -> str | None:
    import tomllib

    with open(path, "rb") as f:
        return tomllib.load(f).get("command")


def test_inner_gains_cadc_is_the_default():
    from cadc.scenario import load_scenario
    from cadc.sim.setup import resolve_gains

    sc = load_scenario("smooth-step20")
    assert sc.inner.gains == "cadc"
    g = resolve_gains(sc.inner, sc.vehicle)
    np.testing.assert_array_equal(g.K, shipped_gains("chadc").K)
    assert load_scenario("paper-square").inner.gains == "paper"


@pytest.mark.slow
def test_cadc_design_is_resynthesised_for_another_vehicle():
    from cadc.settings import InnerSettings
    from cadc.sim.setup import resolve_gains

    heavy = QuadrotorParams(mass=0.7)
    g = resolve_gains(InnerSettings(), heavy)
    assert isinstance(g, ChadcGains) and g.mass == 0.7
    assert g.design == shipped_gains("chadc").design


def test_tune_cli_rejects_bad_input(tmp_path):
    out = tmp_path / "t"
    for args in (
        ["--campaign", "nope"],
        ["--trials", "0"],
        ["--controller", "pid"],
        ["--validate-flights", "-1"],
        ["--flights", "500"],
        ["--campaign", "validation-hop", "--validate-flights", "1"],  # trained and validated
        ["--sampler", "grid"],
    ):
        res = runner.invoke(app, ["tune", "--workers", "1", "--out", str(out), *args])
        assert res.exit_code == 2, (args, res.output)
        assert not (out / "record.json").exists()
    both = ["--campaign", "validation-hop", "--validate", "validation-hop"]
    res = runner.invoke(app, ["tune", *both, "--validate-flights", "1", "--out", str(out)])
    assert "validate on other seeds" in res.output


@pytest.mark.slow
def test_tune_cli_writes_the_best_design(tmp_path, monkeypatch):
    import json
    import sys

    args = ["tune", "--campaign", "train-hover", "--flights", "1", "--trials", "2",
            "--workers", "1", "--validate", "validation-hop", "--validate-flights", "1",
            "--out", str(tmp_path)]  # fmt: skip
    # the command line is recorded as the shell gave it (sys.argv), not as pytest was started
    monkeypatch.setattr(sys, "argv", ["/usr/bin/cadc", *args])
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    g = load_gains(tmp_path / "chadc.toml")
    assert isinstance(g, ChadcGains) and gain_budget(g) <= 154.0
    assert load_gains_command(str(tmp_path / "chadc.toml")) == " ".join(["cadc", *args])
    doc = json.loads((tmp_path / "record.json").read_text())
    fam = doc["families"]["chadc"]
    assert len(fam["trials"]) == 2 and doc["training"]["campaigns"] == [
        {"name": "train-hover", "seed": 101}
    ]
    assert math.isfinite(fam["best"]["median_tracking_rmse_m"])
    assert (
        fam["validation"]["flown"] == 1
        and "validation-hop" in fam["validation"]["per_campaign_median_m"]
    )
    assert doc["storage"] == f"sqlite:///{(tmp_path / 'tune.db').resolve()}"
