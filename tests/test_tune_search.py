"""The design search's rules, checked with fake tasks (no LMIs, no flights) unless a test says so:
the order of the trials, the same designs from the same seed and storage, a killed search that
resumes without losing a finished trial, pruning, the same flights for every family, budget
violations recorded, the scoring and naming of flights that did not complete, and the record
written when nothing completes."""

from __future__ import annotations

import json
import math
import os
import socket
from types import SimpleNamespace

import numpy as np
import optuna
import pytest
from typer.testing import CliRunner

from cadc.cli import app
from cadc.errors import CadcError, ConfigError
from cadc.inner.synthesis import paper_gains
from cadc.sim.result import SimStatus
from cadc.tune import flights, search, space
from cadc.tune.flights import fly_task, for_family, load_set, rounds
from cadc.tune.search import tune

runner = CliRunner()


@pytest.fixture(scope="module")
def plans():
    return load_set(["train-hover", "train-step"])


def _score(design):
    """A smooth score of a design: its squared distance from the space's centre, in the log."""
    sp = space.SPACES[design["family"]]
    return 0.1 + sum(
        (math.log(design.get(k, lo)) - 0.5 * math.log(lo * hi)) ** 2 for k, (lo, hi) in sp.items()
    )


def _fake(monkeypatch, gain=None, noise=None, error=None, score=None):
    """Fake tasks; each trial's gains are ``{"slot": call number, **design}``."""
    calls = {"prepare": [], "fly": []}

    def prepare(family, design, params, max_gain, sensors):
        slot = len(calls["prepare"])
        calls["prepare"].append((family, dict(design)))
        if error is not None and slot in error:
            return {"error": error[slot]}
        g = {"slot": slot, "family": family, **design}
        return {
            "gains": g,
            "gain_budget": _or(gain, slot, 10.0),
            "noise_budget": _or(noise, slot, 1.0),
        }

    def fly(handle, gains, fl, engine):
        calls["fly"].append((handle[0].controllers[0], gains["slot"], list(fl)))
        if score is not None:
            return [score(gains, c, k) for c, k in fl]
        return [(_score(gains), "") for _ in fl]

    monkeypatch.setattr(search, "prepare_task", prepare)
    monkeypatch.setattr(search, "fly_task", fly)
    monkeypatch.setattr(search, "synthesize_design", lambda f, d, p, g: ("gains", d))
    return calls


def _or(f, slot, default):
    v = f(slot) if f is not None else None
    return default if v is None else v


def _kw(**over):
    kw = {"flights": 2, "trials": 14, "batch": 4, "max_gain": 154.0, "seed": 3}
    return kw | over


def _designs(trials):
    return {t.slot: t.design for t in trials}


# -- the order of the trials ---------------------------------------------------------------------


def test_trials_come_best_first_ties_by_the_smaller_gain(plans, monkeypatch):
    scores = {0: 0.3, 1: 0.1, 2: 0.2, 3: math.inf, 4: 0.1}
    gains = {0: 10.0, 1: 50.0, 2: 20.0, 3: 5.0, 4: 30.0}
    _fake(monkeypatch, gain=gains.get, score=lambda g, c, k: (scores[g["slot"]], ""))
    got = tune("chadc", plans, **_kw(trials=5, batch=5))
    assert [t.slot for t in got] == [4, 1, 2, 0, 3]  # 0.1 (gain 30) before 0.1 (gain 50)
    assert [t.median_rmse for t in got] == [0.1, 0.1, 0.2, 0.3, math.inf]
    assert got[0].gains is not None and all(t.gains is None for t in got[1:])
    first = next(t for t in got if t.slot == 0)
    assert first.design == space.default_designs("chadc")[0]  # the shipped design first


# -- the same seed, the same designs; resuming ---------------------------------------------------


def test_the_same_seed_and_storage_give_the_same_designs(plans, tmp_path, monkeypatch):
    calls = _fake(monkeypatch)
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        url = f"sqlite:///{tmp_path / name}.db"
        runs[name] = tune("chadc", plans, **_kw(seed=seed), storage=url)
    a, b, c = (_designs(runs[n]) for n in "abc")
    assert len(a) == 14 and a == b
    assert [t.median_rmse for t in runs["a"]] == [t.median_rmse for t in runs["b"]]
    assert a[0] == c[0] and all(a[s] != c[s] for s in range(1, 14))  # another seed
    # past the random start-up, TPE models the space: designs near the centre (smaller scores)
    assert search.TPE_STARTUP < 14
    n = len(calls["prepare"])
    again = tune("chadc", plans, **_kw(), storage=f"sqlite:///{tmp_path / 'a'}.db")
    assert len(calls["prepare"]) == n and _designs(again) == a  # nothing flown again


def test_a_killed_search_resumes_and_loses_no_finished_trial(plans, tmp_path, monkeypatch):
    _fake(monkeypatch)
    url = f"sqlite:///{tmp_path / 'k'}.db"
    seen = []

    def killer(t):
        seen.append(t.record())
        if len(seen) == 6:  # halfway through the second batch
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tune("chadc", plans, **_kw(), storage=url, progress=killer)
    study = optuna.load_study(study_name="cadc-tune-chadc", storage=url)
    states = [t.state for t in study.get_trials()]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 6
    assert states.count(optuna.trial.TrialState.RUNNING) == 2  # the rest of the batch
    assert study.user_attrs["driver"] is None  # released on the way out
    resumed = tune("chadc", plans, **_kw(), storage=url)
    assert sorted(t.slot for t in resumed) == list(range(14))
    by_slot = {t.slot: t.record() for t in resumed}
    for r in seen:  # every trial that finished before the kill, unchanged
        assert by_slot[r["trial"]] == r
    trials = optuna.load_study(study_name="cadc-tune-chadc", storage=url).get_trials()
    failed = [t for t in trials if t.state == optuna.trial.TrialState.FAIL]
    reruns = [t for t in trials if "rerun_of" in t.user_attrs]
    assert len(failed) == 2 and sorted(t.user_attrs["rerun_of"] for t in reruns) == sorted(
        t.number for t in failed
    )
    assert all(r.params == trials[r.user_attrs["rerun_of"]].params for r in reruns)
    # and the resumed search is the search that was never stopped
    whole = tune("chadc", plans, **_kw(), storage=f"sqlite:///{tmp_path / 'w'}.db")
    assert _designs(whole) == _designs(resumed)


def test_a_study_resumes_only_with_its_own_settings_and_one_search_at_a_time(
    plans, tmp_path, monkeypatch
):
    _fake(monkeypatch)
    url = f"sqlite:///{tmp_path / 's'}.db"
    tune("se3", plans, **_kw(trials=2), storage=url)
    with pytest.raises(ConfigError, match=r"other flights, max_gain; give the same options"):
        tune("se3", plans, **_kw(trials=2, flights=1, max_gain=100.0), storage=url)
    tune("se3", plans, **_kw(trials=3), storage=url)  # more trials: the search goes on
    tune("se3", plans, **_kw(trials=2), storage=url, study="other")  # another study
    study = optuna.load_study(study_name="cadc-tune-se3", storage=url)
    study.set_user_attr("driver", {"host": socket.gethostname(), "pid": os.getppid()})
    with pytest.raises(ConfigError, match=rf"process {os.getppid()} on this host is searching"):
        tune("se3", plans, **_kw(trials=3), storage=url)
    study.set_user_attr("driver", {"host": socket.gethostname(), "pid": 2**22 + 12345})
    assert len(tune("se3", plans, **_kw(trials=3), storage=url)) == 3  # a dead one's: taken over


# -- pruning, the same flights for every family, budgets ------------------------------------------


def test_pruning_prunes_a_hopeless_trial_after_its_first_round(plans, monkeypatch):
    def score(g, c, k):
        return (0.1 if g["slot"] < 6 else 1.0 + k, "")

    calls = _fake(monkeypatch, score=score)
    got = {t.slot: t for t in tune("chadc", plans, **_kw(trials=12, batch=6, flights=3))}
    assert all(got[s].state == "complete" for s in range(6))  # nothing before them to compare
    for s in range(6, 12):
        assert got[s].state == "pruned" and got[s].median_rmse == math.inf
        assert got[s].note == "pruned after 2 of 6 flights (running median 1.0000 m)"
        assert len(got[s].rmses) == 2
    flown = [sl for _, sl, _ in calls["fly"]]
    assert all(flown.count(s) == 3 for s in range(6)) and all(
        flown.count(s) == 1 for s in range(6, 12)
    )
    calls["fly"].clear()
    calls["prepare"].clear()
    kept = tune("chadc", plans, **_kw(trials=12, batch=6, flights=3), prune=False)
    assert all(t.state == "complete" for t in kept)


def test_every_family_gets_the_same_trials_and_the_same_flights(plans, monkeypatch):
    calls = _fake(monkeypatch)
    for family in space.FAMILIES:
        got = tune(family, plans, **_kw(trials=5, batch=5, flights=3))
        assert len(got) == 5 and all(len(t.rmses) == 6 for t in got)
    want = rounds(plans, 3)
    assert want == [[(0, 0), (1, 0)], [(0, 1), (1, 1)], [(0, 2), (1, 2)]]
    per = {}
    for family, slot, fl in calls["fly"]:
        per.setdefault(family, {}).setdefault(slot % 5, []).append(fl)
    assert set(per) == set(space.FAMILIES)
    for family in space.FAMILIES:
        assert list(per[family].values()) == [want] * 5, family


def test_budget_violations_and_failed_syntheses_are_recorded_and_never_fly(plans, monkeypatch):
    calls = _fake(
        monkeypatch,
        gain={1: 154.0 * (1 + 1e-8), 4: 154.0 * (1 + 1e-10)}.get,
        noise={2: 2.5, 5: 2.0}.get,
        error={3: "synthesis failed: LMIs infeasible"},
    )
    got = {t.slot: t for t in tune("chadc", plans, **_kw(trials=6, batch=6), max_noise=2.0)}
    assert got[1].note == "over the gain budget (154.0 > 154)" and got[1].state == "pruned"
    assert got[2].note == "over the noise budget (2.50 > 2 rad/s)"
    assert got[3].note == "synthesis failed: LMIs infeasible" and math.isnan(got[3].gain_budget)
    assert {t.slot for t in got.values() if t.state == "complete"} == {0, 4, 5}  # 1e-9 of slack
    assert {sl for _, sl, _ in calls["fly"]} == {0, 4, 5}
    assert all(got[s].median_rmse == math.inf and got[s].rmses == [] for s in (1, 2, 3))


def test_an_over_budget_trial_is_infeasible_for_the_sampler(plans, tmp_path, monkeypatch):
    _fake(monkeypatch, gain={1: 308.0}.get, error={2: "synthesis failed: x"})
    url = f"sqlite:///{tmp_path / 'c'}.db"
    tune("hinf-integral", plans, **_kw(trials=3, batch=3), storage=url, max_noise=4.0)
    t = {
        x.user_attrs["slot"]: x
        for x in optuna.load_study(study_name="cadc-tune-hinf-integral", storage=url).trials
    }
    assert t[0].constraints == {"gain": 10.0 / 154.0 - 1.0, "noise": 1.0 / 4.0 - 1.0}
    assert t[1].constraints["gain"] == pytest.approx(1.0) and t[2].constraints == {"synthesis": 1.0}
    assert t[1].state == optuna.trial.TrialState.PRUNED
    assert t[1].user_attrs["record"]["note"] == "over the gain budget (308.0 > 154)"
    # the baseline's default designs: its shipped one, then the equal-budget one
    assert t[0].user_attrs["design"] == space.default_designs("hinf-integral")[0]
    assert t[1].user_attrs["design"] == space.BUDGET_RADIUS


def test_the_design_task_records_a_failed_synthesis(monkeypatch):
    def fails(*a):
        raise CadcError("LMIs infeasible " + "x" * 200)

    monkeypatch.setattr(flights, "synthesize_design", fails)
    got = flights.prepare_task("chadc", {}, None, 154.0, None)
    assert got == {"error": "synthesis failed: " + ("LMIs infeasible " + "x" * 200)[:120]}


# -- the scoring of flights that did not complete ------------------------------------------------


def test_a_flight_that_did_not_complete_scores_inf_and_says_why(plans, monkeypatch):
    from cadc.campaign import flight as run

    outcomes = [
        (SimStatus.COMPLETED, 0.25),
        (SimStatus.DIVERGED, 0.5),  # a finite RMSE until it diverged: not a score
        CadcError("gains: LMIs infeasible"),
        (SimStatus.COMPLETED, math.nan),
        (SimStatus.BEYOND_AUTHORITY, 3.0),
    ]
    seen = []

    def fake(sc, gains=None, engine="compiled", **kw):
        k = int(sc.name.rsplit("#", 1)[1])
        seen.append((k, sc.inner.controller, gains))
        o = outcomes[k]
        if isinstance(o, Exception):
            raise o
        status, rmse = o
        msg = "completed" if status is SimStatus.COMPLETED else f"{status.value} at t = 1.000 s"
        metrics = {"tracking_rmse_m": rmse}
        return SimpleNamespace(status=status, message=msg, metrics=metrics, ok=True)

    monkeypatch.setattr(run, "_WARMED", {"compiled"})
    monkeypatch.setattr(run, "simulate", fake)
    g = paper_gains()
    own = for_family(plans, "hinf-integral")
    got = fly_task(own, g, [(0, k) for k in range(5)], "compiled")
    assert [x for x, _ in got] == [0.25, math.inf, math.inf, math.inf, math.inf]
    assert seen == [(k, "hinf-integral", g) for k in (0, 1, 2, 3, 4)]  # the trial's gains fly
    assert [n for _, n in got] == [
        "",
        "train-hover flight 1: diverged: diverged at t = 1.000 s",
        "train-hover flight 2: error: CadcError: gains: LMIs infeasible",
        "train-hover flight 3: completed with a non-finite tracking RMSE (nan)",
        "train-hover flight 4: beyond_authority: beyond_authority at t = 1.000 s",
    ]


def test_a_trial_records_why_it_scored_inf(plans, monkeypatch):
    def score(g, c, k):
        return (math.inf, f"flight {c}/{k}: diverged") if (c, k) == (1, 0) else (0.2, "")

    _fake(monkeypatch, score=score)
    t = tune("chadc", plans, **_kw(trials=1, batch=1, flights=2))[0]
    assert t.rmses == [0.2, math.inf, 0.2, 0.2] and t.median_rmse == 0.2
    r = t.record()
    assert r["not_completed"] == ["flight 1/0: diverged"] and r["state"] == "complete"
    assert r["note"] == "1 of 4 flights not completed" and r["completed"] == 3 and r["flown"] == 4


def test_the_cli_writes_its_record_even_when_no_design_completes(tmp_path, monkeypatch):
    _fake(monkeypatch, gain=lambda s: 1e6)
    res = runner.invoke(app, ["tune", "-c", "chadc", "-c", "se3", "--campaign", "train-hover",
                              "--flights", "1", "--trials", "2", "--workers", "1",
                              "--out", str(tmp_path)])  # fmt: skip
    assert res.exit_code == 1, res.output
    assert "found no design within the budgets" in res.output
    assert "over the gain budget (1000000.0 > 154)" in res.output  # in the progress lines too
    doc = json.loads((tmp_path / "record.json").read_text())
    assert set(doc["families"]) == {"chadc", "se3"}
    for fam in doc["families"].values():
        assert fam["best"]["median_tracking_rmse_m"] == math.inf and fam["pruned"] == 2
        assert [t["note"] for t in fam["trials"]] == ["over the gain budget (1000000.0 > 154)"] * 2
    assert not (tmp_path / "chadc.toml").exists() and (tmp_path / "tune.db").exists()


# -- arguments -----------------------------------------------------------------------------------


def test_the_search_arguments_are_checked(plans):
    for kw, match in [
        ({"trials": 0}, "^flights and trials: expected positive numbers$"),
        ({"flights": 0}, "^flights and trials: expected positive numbers$"),
        ({"max_gain": 0.0}, r"^max_gain: expected > 0, got 0\.0$"),
        ({"max_gain": math.nan}, r"^max_gain: expected > 0, got nan$"),
        ({"batch": 0}, "^--batch: expected at least 1, got 0$"),
        (
            {"sampler": "grid"},
            r"^--sampler: expected one of \['tpe', 'random', 'cmaes'\], got 'grid'$",
        ),
        ({"flights": 201}, "^--flights 201: train-hover has 200 flights; ask for fewer$"),
    ]:
        with pytest.raises(ConfigError, match=match):
            tune("chadc", plans, **_kw(**kw))
    # the least of each that is accepted: one flight, one trial, a batch of one, any gain > 0
    for max_gain in (0.5, 1e-300):
        assert search._check("chadc", 1, 1, max_gain, 1, "random") is None
    with pytest.raises(ConfigError, match="family: expected one of"):
        tune("pid", plans, **_kw())
    with pytest.raises(ConfigError, match="train-step is named twice"):
        load_set(["training", "train-step"])
    assert [p.campaign.seed for p in load_set(["train-hover", "train-step"], seed=7)] == [7, 8]
    assert flights.expand_sets(["validation"]) == list(flights.SETS["validation"])


def test_designs_are_drawn_from_each_space_in_order_log_uniformly():
    asked = []

    def suggest(name, lo, hi):
        asked.append((name, lo, hi))
        return hi if name == "decay" else lo

    for family, sp in space.SPACES.items():
        asked.clear()
        d = space.draw_design(family, suggest)
        assert asked == [(k, lo, hi) for k, (lo, hi) in sp.items()]
        want = {k: hi if k == "decay" else lo for k, (lo, hi) in sp.items()}
        if family == "hinf-integral":  # a radius below twice the decay is raised
            assert (d["decay"], want["radius"], d["radius"]) == (2.0, 2.5, 5.0)
            want["radius"] = 5.0
        assert d == want
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(0))
    t = study.ask()
    space.draw_design("se3", lambda k, lo, hi: t.suggest_float(k, lo, hi, log=True))
    assert all(d.log for d in t.distributions.values())
    with pytest.raises(ConfigError, match="family: expected one of"):
        space.space("pid")


@pytest.mark.slow
def test_two_workers_give_the_results_of_one(tmp_path):
    plans = load_set(["train-hover", "train-turn"])
    got = {}
    for w in (1, 2):
        trials = tune("se3", plans, flights=1, trials=4, batch=2, max_gain=154.0, workers=w,
                      storage=f"sqlite:///{tmp_path / str(w)}.db")  # fmt: skip
        got[w] = [t.record() for t in trials]
    assert got[1] == got[2] and any(np.isfinite(r["median_tracking_rmse_m"]) for r in got[1])


def test_the_validation_flies_every_campaign_and_an_se3_design_is_an_inner_table(
    tmp_path, monkeypatch
):
    import tomllib

    from cadc.scenario import load_scenario
    from cadc.tune import command
    from cadc.tune.pool import Pool

    val = load_set(["validation"])
    flown = []

    def fly(handle, gains, fl, engine):
        flown.append(list(fl))
        assert handle[0].controllers == ["se3"] and gains == "G"
        return [(0.1 * (c + 1), "") if k < 2 else (math.inf, f"{c}/{k}: diverged") for c, k in fl]

    monkeypatch.setattr(command, "fly_task", fly)
    got = command.validate("se3", val, 3, "G", Pool())
    assert flown == rounds(val, 3)
    assert (
        got["flown"] == 12
        and got["completed"] == 8
        and got["median_tracking_rmse_m"] == pytest.approx(0.35)
    )
    assert got["per_campaign_median_m"] == pytest.approx(
        {p.campaign.name: 0.1 * (c + 1) for c, p in enumerate(val)}
    )
    assert got["not_completed"] == [f"{c}/2: diverged" for c in range(4)]
    d = space.default_designs("se3")[0] | {"kp_xy": 3.0}
    path = command.write_design(tmp_path / "se3.toml", space.se3_gains(d), "cadc tune -c se3")
    table = tomllib.loads(path.read_text())
    assert path.read_text().startswith("# cadc tune -c se3\n")
    sc = load_scenario("windy-square").model_copy(
        update={"inner": load_scenario("windy-square").inner.model_validate(table["inner"])}
    )
    assert sc.inner.controller == "se3" and sc.inner.se3.kp == (3.0, 3.0, d["kp_z"])
