"""The design search's wiring, checked without solving LMIs: the order of the trials, the draws
(bounds, log-uniform, seed), validation on its own seed, the scoring and naming of flights that
did not complete, the record written when nothing completes, and the noise budget by hand."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from cadc.campaign import load_campaign
from cadc.cli import app
from cadc.errors import CadcError
from cadc.inner.synthesis import paper_gains
from cadc.models.actuators import pseudo_to_wrench, rotor_speeds_squared
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.sim.result import SimStatus
from cadc.sim.simulator import simulate
from cadc.tune import budgets, command, search
from cadc.tune.search import BASELINE_SPACE, BUDGET_RADIUS, CHADC_SPACE, Trial

runner = CliRunner()


@pytest.fixture(scope="module")
def plan():
    return load_campaign("robustness-square-ideal")


# -- the order of the trials ---------------------------------------------------------------------


def test_trials_come_best_first_ties_by_the_smaller_gain(plan, monkeypatch):
    # five designs; the score and the gain of each are set by the test
    scores = [[0.3, 0.3], [0.1, math.inf, 0.1], [0.2], [math.inf], [0.1]]
    gain = [10.0, 50.0, 20.0, 5.0, 30.0]
    designs = [{"i": float(i)} for i in range(5)]
    monkeypatch.setattr(search, "draw_designs", lambda *a: [dict(d) for d in designs])
    monkeypatch.setattr(search, "synthesize_design", lambda f, d, p, g: d["i"])
    monkeypatch.setattr(search, "gain_budget", lambda g: gain[int(g)])
    monkeypatch.setattr(search, "noise_budget", lambda *a, **k: 0.0)
    monkeypatch.setattr(search, "fly_designs", lambda p, fl, fam, g, why: list(scores[int(g)]))
    trials = search.tune("chadc", plan, flights=1, candidates=5, max_gain=100.0)
    # medians: 0.3, 0.1, 0.2, inf, 0.1; the two at 0.1 ordered by their gain (30 before 50)
    assert [int(t.design["i"]) for t in trials] == [4, 1, 2, 0, 3]
    assert [t.median_rmse for t in trials] == [0.1, 0.1, 0.2, 0.3, math.inf]


# -- the draws -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("family", "space"), [("chadc", CHADC_SPACE), ("hinf-integral", BASELINE_SPACE)]
)
def test_designs_are_drawn_log_uniformly_from_the_space_with_the_seed(family, space):
    n, seed = 7, 42
    got = search.draw_designs(family, n, seed)
    assert len(got) == n
    rng = np.random.default_rng(seed)  # by hand: exp(U(ln lo, ln hi)), the space's order
    for d in got[1:]:
        want = {
            k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in space.items()
        }
        if want["radius"] <= 2.0 * want["decay"]:
            want["radius"] = 2.0 * want["decay"] + 1.0
        assert d == want
    assert search.draw_designs(family, n, seed) == got
    assert search.draw_designs(family, n, seed + 1)[1:] != got[1:]
    assert search.draw_designs(family, n, seed + 1)[0] == got[0]  # the default design first


def test_draws_stay_in_their_bounds_and_are_uniform_in_the_log():
    got = search.draw_designs("chadc", 401, 0)[1:]
    for k, (lo, hi) in CHADC_SPACE.items():
        v = np.array([d[k] for d in got])
        assert np.all(v >= lo) and np.all(v <= hi), k
        if k == "radius":
            continue  # raised above 2 decay + 1 where needed
        u = (np.log(v) - np.log(lo)) / (np.log(hi) - np.log(lo))
        assert stats.kstest(u, "uniform").pvalue > 1e-3, k
        # uniform (not in the log) would put the median at (lo + hi) / 2
        assert np.median(v) == pytest.approx(math.sqrt(lo * hi), rel=0.15), k


def test_the_baseline_search_also_flies_the_budget_radius_design(plan, monkeypatch):
    seen = []
    monkeypatch.setattr(search, "synthesize_design", lambda f, d, p, g: seen.append(d) or 0)
    monkeypatch.setattr(search, "gain_budget", lambda g: 1.0)
    monkeypatch.setattr(search, "noise_budget", lambda *a, **k: 0.0)
    monkeypatch.setattr(search, "fly_designs", lambda *a: [0.1])
    search.tune("hinf-integral", plan, flights=1, candidates=2, max_gain=154.0, search_seed=3)
    assert seen[0] == BUDGET_RADIUS and seen[1:] == search.draw_designs("hinf-integral", 2, 3)


# -- the scoring of flights that did not complete ------------------------------------------------


def _fake_results(monkeypatch, outcomes):
    seen = []

    def fake(sc, gains=None, **kw):
        k = int(sc.name.rsplit("#", 1)[1])
        seen.append((k, sc.inner.controller, gains))
        o = outcomes[k]
        if isinstance(o, Exception):
            raise o
        status, rmse = o
        msg = "completed" if status is SimStatus.COMPLETED else f"{status.value} at t = 1.000 s"
        ok = status is SimStatus.COMPLETED
        return SimpleNamespace(ok=ok, status=status, message=msg, metrics={"tracking_rmse_m": rmse})

    monkeypatch.setattr(search, "simulate", fake)
    return seen


def test_a_flight_that_did_not_complete_scores_inf_and_says_why(plan, monkeypatch):
    outcomes = [
        (SimStatus.COMPLETED, 0.25),
        (SimStatus.DIVERGED, 0.5),  # a finite RMSE until it diverged: not a score
        CadcError("gains: LMIs infeasible"),
        (SimStatus.COMPLETED, math.nan),
        (SimStatus.BEYOND_AUTHORITY, 3.0),
    ]
    seen = _fake_results(monkeypatch, outcomes)
    why: list[str] = []
    g = paper_gains()
    rm = search.fly_designs(plan, range(5), "hinf-integral", g, why)
    assert rm == [0.25, math.inf, math.inf, math.inf, math.inf]
    assert [s[:2] for s in seen] == [(k, "hinf-integral") for k in range(4)] + [
        (4, "hinf-integral")
    ]
    assert all(s[2] is g for s in seen)
    assert why == [
        "flight 1: diverged: diverged at t = 1.000 s",
        "flight 2: error: CadcError: gains: LMIs infeasible",
        "flight 3: completed with a non-finite tracking RMSE (nan)",
        "flight 4: beyond_authority: beyond_authority at t = 1.000 s",
    ]
    assert search.fly_designs(plan, [0], "chadc", g) == [0.25]  # why is optional


def test_a_trial_records_why_it_scored_inf(plan, monkeypatch):
    _fake_results(monkeypatch, [(SimStatus.DIVERGED, 0.5), (SimStatus.COMPLETED, 0.2)] * 3)
    monkeypatch.setattr(search, "synthesize_design", lambda *a: paper_gains())
    monkeypatch.setattr(search, "noise_budget", lambda *a, **k: 1.0)
    lines = []
    trials = search.tune(
        "chadc", plan, flights=2, candidates=1, max_gain=200.0, progress=lines.append
    )
    t = trials[0]
    assert t.rmses == [math.inf, 0.2] and t.median_rmse == math.inf
    r = t.record()
    assert r["not_completed"] == ["flight 0: diverged: diverged at t = 1.000 s"]
    assert r["note"] == "1 of 2 flights not completed" and r["completed"] == 1 and r["flown"] == 2


def test_tune_writes_its_record_even_when_no_design_completes(tmp_path, monkeypatch):
    monkeypatch.setattr(search, "synthesize_design", lambda *a: paper_gains())
    monkeypatch.setattr(search, "noise_budget", lambda *a, **k: 1.0)

    def boom(*a, **k):
        raise CadcError("boom")

    monkeypatch.setattr(search, "simulate", boom)
    rec = tmp_path / "r.json"
    res = runner.invoke(app, ["tune", "--flights", "2", "--candidates", "2", "--record", str(rec),
                              "--max-gain", "200"])  # fmt: skip
    assert res.exit_code == 1, res.output
    assert "no design within the budgets completed" in res.output and str(rec) in res.output
    assert "flight 1: error: CadcError: boom" in res.output  # in the progress lines too
    doc = json.loads(rec.read_text())
    assert len(doc["trials"]) == 2 and "validation" not in doc
    for t in doc["trials"]:
        assert t["not_completed"] == ["flight 0: error: CadcError: boom",
                                      "flight 1: error: CadcError: boom"]  # fmt: skip
        assert t["note"] == "2 of 2 flights not completed"


# -- validation ----------------------------------------------------------------------------------


def test_the_best_design_is_validated_on_the_validation_seed(monkeypatch):
    best = Trial("chadc", {"gamma": 0.5}, 100.0, 1.0, 0.2, [0.2], gains=paper_gains())
    trained = []

    def fake_tune(family, train, **kw):
        trained.append((family, train.campaign.seed, kw["flights"]))
        return [best]

    flown = []

    def fake_fly(p, flights, family, gains, why):
        flown.append((p.campaign.seed, p.flights, list(flights), family, gains))
        why.append("flight 2: diverged: at t = 3.000 s")
        return [0.1, 0.3, math.inf]

    monkeypatch.setattr(command, "tune", fake_tune)
    monkeypatch.setattr(command, "fly_designs", fake_fly)
    doc, gains = command.run_tune(
        "chadc", "robustness-square-ideal", flights=2, seed=5, candidates=1, search_seed=0,
        max_gain=154.0, max_noise=None, validate_flights=3, validate_seed=9, command="cadc tune",
        echo=lambda s: None,
    )  # fmt: skip
    assert trained == [("chadc", 5, 2)]
    assert flown == [(9, 3, [0, 1, 2], "chadc", best.gains)] and gains is best.gains
    assert doc["validation"] == {
        "seed": 9,
        "flights": 3,
        "median_tracking_rmse_m": 0.3,
        "completed": 2,
        "not_completed": ["flight 2: diverged: at t = 3.000 s"],
    }
    assert doc["training"] == {"seed": 5, "flights": 2} and doc["best"] == best.record()


# -- the noise budget ----------------------------------------------------------------------------


def test_the_noise_budget_by_hand_on_a_short_hover():
    g, params, seed = paper_gains(), QuadrotorParams(), 4
    got = budgets.noise_budget(g, params, seed=seed, duration=1.6)
    sc = Scenario.model_validate(
        {
            "name": "hand",
            "duration": 1.6,
            "seed": seed,
            "vehicle": params.model_dump(),
            "initial": {"position": [0.0, 0.0, -5.0]},
            "reference": {"kind": "step", "position": [0.0, 0.0, -5.0]},
            "inner": {"controller": "chadc", "gains": "paper"},
            "sensors": dict(budgets.DEFAULT_NOISE),
        }
    )
    res = simulate(sc, gains=g)
    keep = res.t >= 1.0  # the settling second left out
    assert keep.sum() == 600 and np.isfinite(res.x_meas).all()
    omega = np.array(
        [
            np.sqrt(np.maximum(rotor_speeds_squared(pseudo_to_wrench(x, u, params), params), 0))
            for x, u in zip(res.x_meas[keep], res.u_cmd[keep], strict=True)
        ]
    )  # the commanded rotor speeds at the *measured* state
    dev = omega - omega.mean(axis=0)
    assert got == pytest.approx(math.sqrt(float(np.mean(dev**2))), rel=1e-12)
    # the settling window and the measured state matter at this precision
    omega_true = np.array(
        [
            np.sqrt(np.maximum(rotor_speeds_squared(pseudo_to_wrench(x, u, params), params), 0))
            for x, u in zip(res.x[keep], res.u_cmd[keep], strict=True)
        ]
    )
    dev_true = omega_true - omega_true.mean(axis=0)
    assert abs(got - math.sqrt(float(np.mean(dev_true**2)))) > 1e-6 * got


def test_the_noise_budget_of_the_paper_gains_is_pinned():
    # measured with this code (python -c "from cadc.tune import noise_budget; from
    # cadc.inner.synthesis import paper_gains; print(noise_budget(paper_gains()))")
    assert budgets.noise_budget(paper_gains()) == pytest.approx(PAPER_NOISE, rel=1e-6)


PAPER_NOISE = 20.098729077269788  # rad/s
