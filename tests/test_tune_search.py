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
    n, seed = 200, 42
    got = search.draw_designs(family, n, seed)
    assert len(got) == n
    first = {
        "chadc": {"gamma": 0.8, "lam": 2.0, "observer_translational": 0.5,
                  "observer_rotational": 0.5, "decay": 1.0, "radius": 12.0},
        "hinf-integral": {"gamma_slack": 0.1, "integral_weight": 0.3, "decay": 0.5, "radius": 5.0},
    }[family]  # fmt: skip
    assert got[0] == first  # the default design first
    assert search.draw_designs(family, 1, seed) == [first]
    raised = 0
    rng = np.random.default_rng(seed)  # by hand: exp(U(ln lo, ln hi)), the space's order
    for d in got[1:]:
        want = {
            k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in space.items()
        }
        if want["radius"] <= 2.0 * want["decay"]:
            want["radius"] = 2.0 * want["decay"] + 1.0
            raised += 1
        assert d == want
    assert search.draw_designs(family, n, seed) == got
    assert search.draw_designs(family, n, seed + 1)[1:] != got[1:]
    # a baseline radius drawn below twice its decay is raised (CHADC's space never needs it)
    assert (raised > 0) == (family == "hinf-integral")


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
    flown.clear()
    doc, _ = command.run_tune(
        "chadc", "robustness-square-ideal", flights=2, seed=5, candidates=1, search_seed=0,
        max_gain=154.0, max_noise=None, validate_flights=1, validate_seed=9, command="",
        echo=lambda s: None,
    )  # fmt: skip
    assert [f[:3] for f in flown] == [(9, 1, [0])] and doc["validation"]["flights"] == 1
    lines = []
    doc, _ = command.run_tune(
        "chadc", "robustness-square-ideal", flights=2, seed=5, candidates=1, search_seed=0,
        max_gain=154.0, max_noise=None, validate_flights=1, validate_seed=9, command="",
        echo=lines.append,
    )  # fmt: skip
    assert lines[-1] == f"validation: {doc['validation']}"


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


# rad/s; on the envelope scheme (the default; 20.098729077269788 on the paper's linear law)
PAPER_NOISE = 20.128017199519796


# -- the designs' synthesis, the budgets' arguments, the command ---------------------------------


def _spy_synthesis(monkeypatch):
    from cadc.inner.synthesis import baseline, lmi

    calls = []
    monkeypatch.setattr(lmi, "synthesize_chadc", lambda *a, **k: calls.append(("c", a, k)) or "C")
    monkeypatch.setattr(
        baseline, "synthesize_integral_hinf", lambda *a, **k: calls.append(("b", a, k)) or "B"
    )
    return calls


def test_a_design_reaches_the_synthesis_as_its_parameters(monkeypatch):
    calls = _spy_synthesis(monkeypatch)
    p = QuadrotorParams(mass=0.6)
    d = {"gamma": 0.4, "lam": 1.5, "observer_translational": 2.0, "observer_rotational": 5.0}
    d |= {"decay": 1.2, "radius": 9.0}
    assert search.synthesize_design("chadc", d, p, 100.0) == "C"
    assert calls.pop() == (
        "c",
        (p,),
        {
            "gamma": 0.4,
            "lam": 1.5,
            "decay": 1.2,
            "radius": 9.0,
            "observer_translational": (2.0, 8.0),  # radius = 4 x decay
            "observer_rotational": (5.0, 20.0),
        },
    )
    b = {"gamma_slack": 0.2, "integral_weight": 0.7, "decay": 0.4, "radius": 6.0}
    assert search.synthesize_design("hinf-integral", b, p, 100.0) == "B"
    kw = {"integral_weight": 0.7, "gamma_slack": 0.2, "decay": 0.4}
    assert calls.pop() == ("b", (p,), kw | {"radius": 6.0, "max_gain": None})
    # the budget-radius design: its radius searched up to the gain budget (if finite)
    assert search.synthesize_design("hinf-integral", dict(BUDGET_RADIUS), p, 100.0) == "B"
    kw = {"integral_weight": 0.3, "gamma_slack": 0.1, "decay": 0.5}
    assert calls.pop() == ("b", (p,), kw | {"radius": 12.0, "max_gain": 100.0})
    search.synthesize_design("hinf-integral", dict(BUDGET_RADIUS), p, math.inf)
    assert calls.pop()[2]["max_gain"] is None
    search.synthesize_design("hinf-integral", {**kw, "radius_search": 9.0}, p, 100.0)
    assert calls.pop()[2] == kw | {"radius": 9.0, "max_gain": 100.0}
    search.synthesize_design("hinf-integral", dict(kw), p, 100.0)  # neither: radius 12
    assert calls.pop()[2] == kw | {"radius": 12.0, "max_gain": None}


def test_the_search_screens_with_the_budgets_and_the_campaign_vehicle(plan, monkeypatch):
    got = []
    monkeypatch.setattr(search, "synthesize_design", lambda f, d, p, g: got.append((p, g)) or 0)
    gains = [154.0 * (1 + 1e-9), 154.0 * (1 + 1e-8), 10.0, 10.0]
    monkeypatch.setattr(search, "gain_budget", lambda g: gains.pop(0) if gains else 10.0)
    noise = []
    monkeypatch.setattr(
        search, "noise_budget", lambda g, p, sensors=None: noise.append((p, sensors)) or 2.0
    )
    monkeypatch.setattr(search, "fly_designs", lambda *a: [0.5])
    sens = {"position_noise": 0.1}
    trials = search.tune(
        "chadc", plan, flights=1, candidates=4, max_gain=154.0, max_noise=2.0, sensors=sens
    )
    notes = sorted(t.note for t in trials)
    # 1e-9 of slack over the gain budget (a radius searched up to it), no more; a noise
    # budget equal to the bound passes
    assert notes == ["", "", "", "over the gain budget"]
    vehicle = QuadrotorParams(**plan.base_raw["vehicle"])
    assert all(p == vehicle and g == 154.0 for p, g in got) and len(got) == 4
    assert noise == [(vehicle, sens)] * 4
    over = search.tune("chadc", plan, flights=1, candidates=1, max_gain=154.0, max_noise=1.99)
    assert over[0].note == "over the noise budget"


def test_the_search_defaults_and_what_a_trial_keeps(plan, monkeypatch):
    got = []
    made = object()
    monkeypatch.setattr(search, "synthesize_design", lambda f, d, p, g: got.append((d, p)) or made)
    monkeypatch.setattr(search, "gain_budget", lambda g: 1.0)
    monkeypatch.setattr(search, "noise_budget", lambda *a, **k: 0.0)
    monkeypatch.setattr(search, "fly_designs", lambda *a: [0.5])
    trials = search.tune("chadc", plan, flights=1, candidates=3, max_gain=154.0)
    assert [d for d, _ in got] == search.draw_designs("chadc", 3, 0)  # search seed 0
    assert all(t.family == "chadc" and t.gains is made for t in trials)
    mine = QuadrotorParams(mass=0.7)
    got.clear()
    search.tune("chadc", plan, flights=1, candidates=1, max_gain=154.0, params=mine)
    assert got[0][1] is mine
    with pytest.raises(CadcError, match=r"^flights and candidates: expected positive numbers$"):
        search.tune("chadc", plan, flights=1, candidates=0, max_gain=154.0)


def test_the_command_checks_its_seeds_and_flights():
    with pytest.raises(
        CadcError, match=r"^--validate-seed: must differ from --seed \(the training seed\)$"
    ):
        command.run_tune("chadc", "robustness-square-ideal", flights=1, seed=3, candidates=1,
                         search_seed=0, max_gain=1.0, max_noise=None, validate_flights=0,
                         validate_seed=3, command="")  # fmt: skip
    with pytest.raises(CadcError, match=r"^--validate-flights: expected >= 0, got -1$"):
        command.run_tune("chadc", "robustness-square-ideal", flights=1, seed=3, candidates=1,
                         search_seed=0, max_gain=1.0, max_noise=None, validate_flights=-1,
                         validate_seed=4, command="")  # fmt: skip


def test_the_command_record_and_its_progress_lines(monkeypatch):
    note = "1 of 2 flights not completed"
    t = Trial("chadc", {"gamma": 0.5}, 120.5, 3.25, 0.125, [0.125, math.inf], note,
              ["flight 1: diverged: boom"], gains=paper_gains())  # fmt: skip
    passed = {}

    def fake_tune(family, train, **kw):
        passed.update(kw)
        kw["progress"](t)
        return [t]

    monkeypatch.setattr(command, "tune", fake_tune)
    monkeypatch.setattr(command, "fly_designs", lambda *a: pytest.fail("no validation asked"))
    lines = []
    doc, gains = command.run_tune(
        "chadc", "robustness-square-ideal", flights=3, seed=5, candidates=4, search_seed=7,
        max_gain=154.0, max_noise=2.5, validate_flights=0, validate_seed=9, command="cadc tune x",
        echo=lines.append,
    )  # fmt: skip
    assert {k: passed[k] for k in ("flights", "candidates", "max_gain", "max_noise")} == {
        "flights": 3, "candidates": 4, "max_gain": 154.0, "max_noise": 2.5,
    }  # fmt: skip
    assert passed["search_seed"] == 7 and gains is t.gains
    assert lines[0] == (
        "max|K|   120.5  noise   3.25 rad/s  median RMSE 0.1250 m  1 of 2 flights not completed"
    )
    assert lines[1] == "  flight 1: diverged: boom" and lines[2] == f"best: {t.record()}"
    assert doc == {
        "command": "cadc tune x",
        "controller": "chadc",
        "campaign": "robustness-square-ideal",
        "training": {"seed": 5, "flights": 3},
        "budgets": {"max_gain": 154.0, "max_noise_rad_s": 2.5},
        "best": t.record(),
        "trials": [t.record()],
    }
    # training flights beyond the campaign's are not asked for
    command.run_tune("chadc", "robustness-square-ideal", flights=10**6, seed=5, candidates=1,
                     search_seed=0, max_gain=1.0, max_noise=None, validate_flights=0,
                     validate_seed=9, command="", echo=lines.append)  # fmt: skip
    assert passed["flights"] == load_campaign("robustness-square-ideal").flights


def test_no_completed_design_gives_no_gains_and_no_validation(monkeypatch):
    inf = Trial("chadc", {}, 10.0, 1.0, math.inf, [math.inf], gains=paper_gains())
    none = Trial("chadc", {}, note="synthesis failed: x")
    for best in (inf, none):
        monkeypatch.setattr(command, "tune", lambda *a, best=best, **k: [best])
        monkeypatch.setattr(command, "fly_designs", lambda *a: pytest.fail("validated"))
        doc, gains = command.run_tune(
            "chadc", "robustness-square-ideal", flights=1, seed=5, candidates=1, search_seed=0,
            max_gain=1.0, max_noise=None, validate_flights=3, validate_seed=9, command="",
            echo=lambda s: None,
        )  # fmt: skip
        assert gains is None and "validation" not in doc and doc["best"] == best.record()


def test_synth_command_passes_its_options(monkeypatch):
    calls = _spy_synthesis(monkeypatch)
    assert command.synthesize_named("chadc", 0.7, gamma=0.5, lam=1.0, decay=None, radius=9.0,
                                    observer_translational=(1.0, 4.0),
                                    observer_rotational=(2, 8))  == "C"  # fmt: skip
    _, args, kw = calls.pop()
    assert args == (QuadrotorParams(mass=0.7),)
    assert kw == {
        "gamma": 0.5, "lam": 1.0, "observer_translational": (1.0, 4.0),
        "observer_rotational": (2.0, 8.0), "radius": 9.0,
    }  # fmt: skip
    command.synthesize_named("chadc", 0.5, gamma=0.5, lam=1.0, observer_translational=(None, None))
    assert calls.pop()[2]["observer_translational"] is None
    command.synthesize_named("chadc", 0.5, gamma=0.5, lam=1.0, observer_rotational=())
    assert calls.pop()[2]["observer_rotational"] is None
    assert command.synthesize_named("hinf-integral", 0.5, integral_weight=0.2, gamma_slack=0.3,
                                    decay=0.4) == "B"  # fmt: skip
    _, args, kw = calls.pop()
    assert args == (QuadrotorParams(),)
    assert kw == {"integral_weight": 0.2, "gamma_slack": 0.3, "decay": 0.4}


def test_budgets_by_hand(monkeypatch):
    from cadc.inner.synthesis.files import shipped_gains

    g = paper_gains()
    assert budgets.gain_budget(g) == float(np.max(np.abs(g.K))) == 154.0
    with pytest.raises(CadcError, match=r"duration: expected > 1.0 s, got 1.0"):
        budgets.noise_budget(g, duration=1.0)
    flown = []
    real = budgets.simulate
    monkeypatch.setattr(
        budgets, "simulate", lambda sc, gains: flown.append((sc, gains)) or real(sc, gains=gains)
    )
    b = shipped_gains("hinf-integral")
    budgets.noise_budget(b, QuadrotorParams(mass=0.55), duration=1.1, seed=8, sensors={})
    sc, passed = flown[-1]
    assert passed is b  # the gains under test fly, not the scenario's
    assert sc.inner.controller == "hinf-integral" and sc.seed == 8 and sc.duration == 1.1
    assert sc.name == "noise-budget-hover" and sc.inner.gains == "paper"
    assert sc.vehicle == QuadrotorParams(mass=0.55) and sc.sensors.position_noise == 0.0
    assert sc.wind is None and sc.disturbances == () and sc.plant.motors is None
    budgets.noise_budget(g, duration=1.1)
    sc, passed = flown[-1]
    assert passed is g
    assert sc.inner.controller == "chadc" and sc.seed == 0 and sc.vehicle == QuadrotorParams()
    assert sc.sensors.position_noise == budgets.DEFAULT_NOISE["position_noise"]
    assert sc.sensors.rate_noise_deg == budgets.DEFAULT_NOISE["rate_noise_deg"]
    np.testing.assert_array_equal(sc.initial_state()[:3], [0.0, 0.0, -5.0])


def test_a_trial_record_by_hand():
    t = Trial("hinf-integral", {"decay": 0.5}, 80.0, 4.5, 0.25, [0.25, math.inf, 0.5], "n", ["x"])
    assert t.record() == {
        "family": "hinf-integral",
        "design": {"decay": 0.5},
        "gain_budget": 80.0,
        "noise_budget_rad_s": 4.5,
        "median_tracking_rmse_m": 0.25,
        "completed": 2,
        "flown": 3,
        "note": "n",
        "not_completed": ["x"],
    }
    fresh = Trial("chadc", {})
    assert (fresh.median_rmse, fresh.note, fresh.rmses, fresh.not_completed) == (
        math.inf,
        "",
        [],
        [],
    )
    assert math.isnan(fresh.gain_budget) and math.isnan(fresh.noise_budget) and fresh.gains is None
    assert search.FAMILIES == ("chadc", "hinf-integral")


def test_a_failed_synthesis_is_reported_as_it_happens(plan, monkeypatch):
    def fails(*a):
        raise CadcError("LMIs infeasible " + "x" * 200)

    monkeypatch.setattr(search, "synthesize_design", fails)
    seen = []
    trials = search.tune("chadc", plan, flights=1, candidates=1, max_gain=1.0, progress=seen.append)
    assert (
        seen == trials
        and trials[0].note == "synthesis failed: " + ("LMIs infeasible " + "x" * 200)[:120]
    )


def _budget_by_hand(g, params, sensors, seed, duration):
    sc = Scenario.model_validate(
        {
            "name": "hand",
            "duration": duration,
            "seed": seed,
            "vehicle": params.model_dump(),
            "initial": {"position": [0.0, 0.0, -5.0]},
            "reference": {"kind": "step", "position": [0.0, 0.0, -5.0]},
            "inner": {"controller": "chadc", "gains": "paper"},
            "sensors": sensors,
        }
    )
    res = simulate(sc, gains=g)
    keep = res.t >= 1.0
    # a missing measurement (NaN): the true state in its place
    xs = np.where(np.isfinite(res.x_meas), res.x_meas, res.x)[keep]
    sq = [rotor_speeds_squared(pseudo_to_wrench(x, u, params), params) for x, u in
          zip(xs, res.u_cmd[keep], strict=True)]  # fmt: skip
    omega = np.sqrt(np.maximum(np.array(sq), 0.0))
    return math.sqrt(float(np.mean((omega - omega.mean(axis=0)) ** 2))), res


def test_the_noise_budget_with_dropouts_and_with_rotors_below_one_rad_s():
    g = paper_gains()
    sensors = {"position_noise": 0.02, "attitude_noise_deg": 0.3, "dropout_probability": 0.3}
    want, res = _budget_by_hand(g, QuadrotorParams(), sensors, 2, 1.3)
    assert not np.isfinite(res.x_meas).all()  # some measurements were dropped
    assert budgets.noise_budget(g, sensors=sensors, seed=2, duration=1.3) == pytest.approx(
        want, rel=1e-12
    )
    # the same vehicle with rotors 5e5 times stronger and slower: it hovers at 0.904 rad/s
    d, f = QuadrotorParams(), 5e5
    strong = QuadrotorParams(
        thrust_coefficient=d.thrust_coefficient * f,
        torque_coefficient=d.torque_coefficient * f,
        max_rotor_speed=d.max_rotor_speed / math.sqrt(f),
    )
    want, res = _budget_by_hand(g, strong, dict(budgets.DEFAULT_NOISE), 0, 1.3)
    assert res.ok and 0.0 < want < 0.1
    assert budgets.noise_budget(g, strong, duration=1.3) == pytest.approx(want, rel=1e-12)
