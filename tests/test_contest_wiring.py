"""``cadc contest``'s parts without a flight: a search read back (its studies, or its record when
the storage is gone), the contest's campaigns, its tasks and flights table (the flights faked),
its numbers against an independent computation on a table made by hand, the targets, and
``measure_contest``'s wiring. tests/test_contest.py flies a real, tiny contest."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import optuna
import pyarrow as pa
import pytest

from cadc.campaign import load_campaign, summarize
from cadc.campaign.run import gain_key
from cadc.campaigns import SETS
from cadc.errors import ConfigError
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.tune import contest
from cadc.tune.contest import COLUMNS, Flown
from cadc.tune.pool import Pool
from cadc.tune.search import Trial

FAMILIES = ["chadc", "hinf-integral", "se3"]


def _trial(fam, slot, rmse, gain, noise=1.0, state="complete"):
    return Trial(
        fam, {"x": float(slot)}, gain, noise, rmse, [], f"n{slot}", [], slot=slot, state=state
    )


def _record(storage, families=("se3", "chadc"), trials=None):
    trials = trials or {
        f: [
            _trial(f, 0, 0.3, 20.0),
            _trial(f, 1, 0.2, math.nan),
            _trial(f, 2, 0.2, 10.0),
            _trial(f, 3, math.inf, 5.0, state="pruned"),
            _trial(f, 4, 0.01, 1.0),
        ]
        for f in families
    }
    return {
        "command": "cadc tune (t)",
        "storage": storage,
        "study": "t",
        "training": {
            "campaigns": [{"name": "train-hover", "seed": 5}, {"name": "train-step", "seed": 6}],
            "sources": ["train-hover", "train-step"],
            "flights_per_campaign": 2,
        },
        "validation": {
            "campaigns": [{"name": "validation-hop", "seed": 201}],
            "sources": ["validation-hop"],
            "flights_per_campaign": 0,
        },
        "budgets": {"max_gain": 154.0, "max_noise_rad_s": None},
        "search": {"trials": 4, "batch": 2},
        "families": {f: {"trials": [t.record() for t in ts]} for f, ts in trials.items()},
    }


def _write(folder, record, study_trials=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "record.json").write_text(json.dumps(record))
    if study_trials is not None:
        url = f"sqlite:///{folder / 'tune.db'}"
        for fam, ts in study_trials.items():
            st = optuna.create_study(storage=url, study_name=f"{record['study']}-{fam}")
            for t in ts:
                ot = st.ask()
                ot.set_user_attr("record", t.record())
                ot.set_user_attr("rmses", [t.median_rmse])
                st.tell(ot, state=optuna.trial.TrialState.PRUNED)
    return folder


# -- a search read back ---------------------------------------------------------------------------


def test_a_search_is_read_from_its_studies_in_its_own_folder_else_from_its_record(tmp_path):
    with pytest.raises(ConfigError, match=r"^.*: no record.json; give the --out folder of a cadc"):
        contest.load_search(tmp_path)
    rec = _record("sqlite:////moved/away/tune.db")
    study = {
        "se3": [_trial("se3", 7, 0.5, 3.0), _trial("se3", 2, 0.1, 9.0), _trial("se3", 3, 0.2, 1.0)],
        "chadc": [_trial("chadc", 1, 0.4, 1.0)],
    }
    folder = _write(tmp_path / "a", rec, study)
    record, trials, source = contest.load_search(folder)
    assert json.dumps(record) == json.dumps(rec)
    assert source == f"sqlite:///{(folder / 'tune.db').resolve()}"
    assert list(trials) == ["se3", "chadc"]
    assert [t.slot for t in trials["se3"]] == [2, 3]  # from the study: slots below 4, best first
    assert {t.family for t in trials["se3"]} == {"se3"} and trials["chadc"][0].family == "chadc"
    assert [t.slot for t in trials["chadc"]] == [1]
    # the storage gone: the record's trials, every one, best first (a missing gain last)
    (folder / "tune.db").unlink()
    _, trials, source = contest.load_search(folder)
    assert source == "record.json" and not (folder / "tune.db").exists()  # not created by a look
    for fam in ("se3", "chadc"):
        got = trials[fam]
        assert [t.slot for t in got] == [4, 2, 1, 0, 3]
        assert all(t.family == fam for t in got)
        assert got[0].record() == _trial(fam, 4, 0.01, 1.0).record()
        assert got[-1].state == "pruned" and got[-1].median_rmse == math.inf
        assert type(got[-1].median_rmse) is float
    # a study that is not there, or a storage that cannot be read: the record's trials too
    _write(tmp_path / "b", rec, {"se3": study["se3"]})
    _, trials, source = contest.load_search(tmp_path / "b")
    assert source == "record.json" and [t.slot for t in trials["chadc"]] == [4, 2, 1, 0, 3]
    _, trials, source = contest.load_search(tmp_path / "b", storage="redis://x")
    assert source == "record.json" and [t.slot for t in trials["se3"]] == [4, 2, 1, 0, 3]
    # a storage given is read
    url = f"sqlite:///{tmp_path / 'a2'}.db"
    _write(tmp_path / "a2", _record("sqlite:////x/tune.db"), study)
    (tmp_path / "a2" / "tune.db").rename(tmp_path / "a2.db")
    _, trials, source = contest.load_search(tmp_path / "a2", storage=url)
    assert source == url and [t.slot for t in trials["se3"]] == [2, 3]


def test_a_search_keeps_its_recorded_storage_unless_it_kept_its_studies_in_its_folder(tmp_path):
    f = tmp_path / "f"
    mine = f"sqlite:///{(f / 'tune.db').resolve()}"
    assert contest._storage(f, "sqlite:////old/place/tune.db") == mine
    for url in (
        "sqlite:////old/place/other.db",
        "sqlite:////old/place/mytune.db",
        "postgresql://host/tune.db",
        "sqlite:////old/tune.db/x",
    ):
        assert contest._storage(f, url) == url
    assert contest._nan_inf(math.nan) == math.inf and contest._nan_inf(2.0) == 2.0


# -- the contest's campaigns ---------------------------------------------------------------------


def test_the_contest_flies_the_search_s_training_flights_its_validation_and_robustness():
    rec = _record("sqlite:////x/tune.db")
    flown = contest.contest_plans(rec, FAMILIES, 3, 2)
    got = [(f.set, f.plan.campaign.name, f.plan.campaign.seed, f.flights) for f in flown]
    assert got == [
        ("training", "train-hover", 5, 2),
        ("training", "train-step", 6, 2),
        ("validation", "validation-hop", 201, 3),
        ("robustness", "robustness-square", 2026, 2),
    ]
    assert all(f.plan.controllers == FAMILIES for f in flown)
    two = ["se3", "chadc"]  # the families given, in their order, on every campaign
    assert all(f.plan.controllers == two for f in contest.contest_plans(rec, two, 1, 1))
    assert [f.set for f in contest.contest_plans(rec, ["se3"], 0, 0)] == ["training"] * 2
    assert [f.set for f in contest.contest_plans(rec, ["se3"], 1, 0)][-1] == "validation"
    assert [f.set for f in contest.contest_plans(rec, ["se3"], 0, 1)][-1] == "robustness"
    # the validation set recorded without its campaigns: the built-in set, with its seeds
    rec["validation"] = {"campaigns": [], "flights_per_campaign": 0}
    val = [f for f in contest.contest_plans(rec, ["se3"], 1, 0) if f.set == "validation"]
    assert [f.plan.campaign.name for f in val] == list(SETS["validation"])
    assert [f.plan.campaign.seed for f in val] == [
        load_campaign(n).campaign.seed for n in SETS["validation"]
    ]
    # a record without sources: the campaigns by name
    rec["validation"] = {"campaigns": [{"name": "validation-climb", "seed": 9}]}
    (val,) = [f for f in contest.contest_plans(rec, ["se3"], 1, 0) if f.set == "validation"]
    assert (val.plan.campaign.name, val.plan.campaign.seed) == ("validation-climb", 9)
    assert contest._source({"campaigns": [{"name": "a"}], "sources": []}, 0) == "a"
    assert contest._source({"campaigns": [{"name": "a"}], "sources": ["f.toml"]}, 0) == "f.toml"


def test_the_contest_refuses_a_training_campaign_as_validation_too_many_flights_a_varied_model(
    monkeypatch,
):
    rec = _record("sqlite:////x/tune.db")
    rec["validation"]["campaigns"] = [{"name": "validation-hop", "seed": 6}]
    rec["validation"]["sources"] = ["train-step"]
    with pytest.raises(
        ConfigError,
        match=r"^train-step with seed 6 is a training campaign of "
        r"this search; it cannot validate it$",
    ):
        contest.contest_plans(rec, FAMILIES, 1, 0)
    assert contest.contest_plans(rec, FAMILIES, 0, 0)  # not flown: not checked
    rec = _record("sqlite:////x/tune.db")
    with pytest.raises(ConfigError, match=r"^validation-hop has 200 flights; ask for at most "):
        contest.contest_plans(rec, FAMILIES, 201, 0)
    assert contest.contest_plans(rec, FAMILIES, 200, 1000)[-1].flights == 1000
    with pytest.raises(ConfigError, match=r"^robustness-square has 1000 flights"):
        contest.contest_plans(rec, FAMILIES, 1, 1001)
    real = contest.load_campaign
    for key in ("vehicle", "inner"):

        def varied(name, key=key):
            p = real(name)
            return dataclasses.replace(p, vary=[*p.vary, SimpleNamespace(path=(key, "mass"))])

        monkeypatch.setattr(contest, "load_campaign", varied)
        with pytest.raises(
            ConfigError,
            match=r"^train-hover varies the controller's model or "
            r"\[inner\]: the contest flies one design",
        ):
            contest.contest_plans(rec, FAMILIES, 0, 0)


# -- the flights ---------------------------------------------------------------------------------


def test_a_contest_task_flies_its_flights_with_every_family_and_keeps_the_contest_columns(
    monkeypatch,
):
    seen = []
    rows = [
        {
            "flight": 3,
            "controller": "se3",
            "status": "completed",
            "message": "m",
            "tracking_rmse_m": 0.2,
            "other": 1,
            "campaign": "c",
        }
    ]
    monkeypatch.setattr(contest, "fly_batch", lambda *a: seen.append(a) or {"rows": rows})
    got = contest.contest_task("P", {"k": "g"}, [3], "python")
    assert seen == [("P", [3], {"k": "g"}, None, "python")]
    assert got == [
        {
            "flight": 3,
            "controller": "se3",
            "status": "completed",
            "message": "m",
            "tracking_rmse_m": 0.2,
        }
    ]
    assert COLUMNS[2:] == ("flight", "controller", "status", "message", "tracking_rmse_m")


class _SharePool(Pool):
    def __init__(self):
        super().__init__()
        self.shared = []

    def share(self, obj):
        self.shared.append(obj)
        return ("handle", len(self.shared) - 1)


def test_fly_contest_cuts_tasks_to_two_minutes_of_flight_and_orders_the_rows(monkeypatch):
    hover, rob = load_campaign("train-hover"), load_campaign("robustness-square")
    flown = [Flown("training", hover, 3), Flown("robustness", rob, 5)]
    designs = {"se3": "G3", "chadc": "G1"}
    tasks = []

    def task(handle, keys, ks, engine):
        tasks.append((handle, keys, list(ks), engine))
        # the rows in no particular order: the table sorts them by flight, then family
        return [
            {
                "flight": k,
                "controller": fam,
                "status": "completed" if k != 1 else "diverged",
                "message": f"{fam} {k}",
                "tracking_rmse_m": 0.1 * k + (fam == "se3"),
            }
            for k in reversed(ks)
            for fam in ("chadc", "se3")
        ]

    monkeypatch.setattr(contest, "contest_task", task)
    pool = _SharePool()
    progress = []
    table = contest.fly_contest(
        flown, designs, pool, "python", lambda d, t: progress.append((d, t))
    )
    assert pool.shared == [hover, rob]
    assert [(t[0], t[2], t[3]) for t in tasks] == [
        (("handle", 0), [0, 1, 2], "python"),  # 5 s flights: 24 to a task
        (("handle", 1), [0, 1], "python"),
        (("handle", 1), [2, 3], "python"),  # 45 s: 2
        (("handle", 1), [4], "python"),
    ]
    for (_, keys, _, _), f in zip(tasks, [hover, rob, rob, rob], strict=True):
        base = Scenario(**f.base_raw)
        assert keys == {
            gain_key(base.with_controller("se3")): "G3",
            gain_key(base.with_controller("chadc")): "G1",
        }
    assert progress == [(3, 8), (5, 8), (7, 8), (8, 8)]
    assert table.column_names == list(COLUMNS)
    d = table.to_pydict()
    assert d["set"] == ["training"] * 6 + ["robustness"] * 10
    assert d["campaign"] == ["train-hover"] * 6 + ["robustness-square"] * 10
    assert d["flight"] == [0, 0, 1, 1, 2, 2, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    assert d["controller"] == ["se3", "chadc"] * 8  # the designs' order
    assert d["message"][:2] == ["se3 0", "chadc 0"] and d["status"][2] == "diverged"
    assert contest.TASK_SIM_S == 120.0
    # a task that failed stops the contest with its error
    err = RuntimeError("worker died")

    def fails(*a):
        raise err

    monkeypatch.setattr(contest, "contest_task", fails)
    with pytest.raises(RuntimeError, match="worker died"):
        contest.fly_contest(flown, designs, Pool())
    # a flight longer than two minutes: one a task
    long = dataclasses.replace(rob, base_raw=rob.base_raw | {"duration": 130.0})
    tasks.clear()
    monkeypatch.setattr(contest, "contest_task", task)
    contest.fly_contest([Flown("robustness", long, 2)], designs, Pool())
    assert [t[2] for t in tasks] == [[0], [1]] and tasks[0][3] == "compiled"
    # never more than two minutes a task: 9 flights of a hair over 40/3 s fly 120 s and 1e-14
    hair = dataclasses.replace(hover, base_raw=hover.base_raw | {"duration": 120 / 9})
    assert 9 * Fraction(120 / 9) > 120  # exactly, though 9 * (120 / 9) rounds to 120.0
    tasks.clear()
    contest.fly_contest([Flown("training", hair, 9)], designs, Pool())
    assert [t[2] for t in tasks] == [list(range(8)), [8]]


# -- the numbers ----------------------------------------------------------------------------------


def _row(s, c, k, fam, rmse, status="completed"):
    return {
        "set": s,
        "campaign": c,
        "flight": k,
        "controller": fam,
        "status": status,
        "message": "",
        "tracking_rmse_m": rmse,
    }


def _table(rows):
    return pa.table({c: pa.array([r[c] for r in rows]) for c in COLUMNS})


def test_scores_are_the_rows_of_a_family_where_asked_inf_unless_completed():
    t = _table(
        [
            _row("training", "a", 0, "se3", 0.5),
            _row("training", "a", 1, "se3", 0.7, "diverged"),
            _row("training", "a", 2, "se3", None),
            _row("training", "b", 0, "se3", 0.2),
            _row("validation", "a", 0, "se3", 0.9),
            _row("training", "a", 0, "chadc", 0.1),
        ]
    )
    np.testing.assert_array_equal(
        contest.scores(t, "se3", {"set": "training", "campaign": "a"}), [0.5, math.inf, math.inf]
    )
    np.testing.assert_array_equal(contest.scores(t, "se3", {}), [0.5, np.inf, np.inf, 0.2, 0.9])
    np.testing.assert_array_equal(contest.scores(t, "chadc", {"set": "training"}), [0.1])
    assert contest.scores(t, "pid", {}).size == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no flights: nan, without numpy's empty-slice warning
        assert math.isnan(contest._median(np.array([])))
    assert contest._median(np.array([3.0, 1])) == 2


def _contest(families=("chadc", "hinf-integral", "se3")):
    hover, step = load_campaign("train-hover"), load_campaign("train-step")
    val = [load_campaign(n) for n in ("validation-hop", "validation-climb")]
    rob = load_campaign("robustness-square")
    flown = [
        Flown("training", hover, 2),
        Flown("training", step, 2),
        Flown("validation", val[0], 20),  # enough flights for the bootstrap to see their order
        Flown("validation", val[1], 20),
        Flown("robustness", rob, 4),
    ]
    rng = np.random.default_rng(5)
    rows = []
    for f in flown:
        for k in range(f.flights):
            for j, fam in enumerate(families):
                rmse = float(rng.uniform(0.1, 1.0)) * (1 + j)
                status = "diverged" if (k + j) % 3 == 2 else "completed"
                rows.append(_row(f.set, f.plan.campaign.name, k, fam, rmse, status))
    trials = {
        fam: [
            _trial(fam, 2, 0.2, 30.0),
            _trial(fam, 0, 0.3, 10.0),
            _trial(fam, 1, 0.4, 5.0, noise=0.5),
            _trial(fam, 3, 0.5, 20.0, noise=0.1),
            _trial(fam, 4, math.inf, 1.0, state="pruned"),
            _trial(fam, 5, 0.6, 50.0, state="pruned"),
        ]
        for fam in families
    }
    return flown, rows, trials


def _front(pts, key):
    return sorted(
        p.slot
        for p in pts
        if not any(
            getattr(q, key) <= getattr(p, key)
            and q.median_rmse <= p.median_rmse
            and (getattr(q, key), q.median_rmse) != (getattr(p, key), p.median_rmse)
            for q in pts
        )
    )


def test_the_contest_s_numbers_against_numpy_and_summarize_on_a_table_made_by_hand():
    flown, rows, trials = _contest()
    doc = contest.contest_numbers(flown, _table(rows), trials, {"max_gain": 154.0})
    assert doc["budgets"] == {"max_gain": 154.0}

    def rm(fam, **where):
        return np.array(
            [
                r["tracking_rmse_m"] if r["status"] == "completed" else np.inf
                for r in rows
                if r["controller"] == fam and all(r[k] == v for k, v in where.items())
            ]
        )

    for fam in FAMILIES:
        e, ts = doc["families"][fam], trials[fam]
        assert (e["trials"], e["complete"], e["pruned"], e["failed"]) == (6, 4, 2, 0)
        pts = sorted((t for t in ts if t.state == "complete"), key=lambda t: t.slot)
        assert e["points"] == [
            {
                "trial": t.slot,
                "gain_budget": t.gain_budget,
                "noise_budget_rad_s": t.noise_budget,
                "median_tracking_rmse_m": t.median_rmse,
            }
            for t in pts
        ]
        assert sorted(e["gain_front"]) == _front(pts, "gain_budget") == [0, 1, 2]
        assert sorted(e["noise_front"]) == _front(pts, "noise_budget") == [1, 2, 3]
        assert e["gain_front"] == [1, 0, 2]  # by increasing budget
        assert e["chosen"] == ts[0].record() and e["training_median_m"] == 0.2
        tr, val, rob = rm(fam, set="training"), rm(fam, set="validation"), rm(fam, set="robustness")
        assert e["training_reflown_median_m"] == float(np.median(tr))
        assert e["validation_median_m"] == float(np.median(val))
        assert e["validation_completed"] == int(np.isfinite(val).sum()) < val.size == 40
        assert e["validation_flown"] == 40 and e["robustness_median_m"] == float(np.median(rob))
        assert e["generalisation_ratio"] == float(np.median(val)) / 0.2
    assert [(m["set"], m["campaign"], m["seed"], m["flights"]) for m in doc["manoeuvres"]] == [
        (f.set, f.plan.campaign.name, f.plan.campaign.seed, f.flights) for f in flown
    ]
    for m, f in zip(doc["manoeuvres"], flown, strict=True):
        for fam in FAMILIES:
            v = rm(fam, set=f.set, campaign=f.plan.campaign.name)
            assert m["families"][fam] == {
                "median_tracking_rmse_m": float(np.median(v)),
                "completed": int(np.isfinite(v).sum()),
                "flown": f.flights,
            }
        # the pairs of one campaign: summarize over its rows, seeded by its campaign
        mine = [r for r in rows if (r["set"], r["campaign"]) == (f.set, f.plan.campaign.name)]
        want = summarize(_table(mine), FAMILIES, f.plan.campaign.seed)["pairs"]
        assert m["pairs"] == {o: want[f"chadc vs {o}"] for o in FAMILIES[1:]}
    # the verdicts: the set's campaigns pooled, each flight numbered apart, the first seed's
    for s, label in (("validation", "validation"), ("robustness", "robustness-square")):
        mine = [r for r in rows if r["set"] == s]
        names = list(dict.fromkeys(r["campaign"] for r in mine))
        pooled = [
            r | {"flight": 1_000_000 * names.index(r["campaign"]) + r["flight"]} for r in mine
        ]
        seed = next(f.plan.campaign.seed for f in flown if f.set == s)
        want = summarize(_table(pooled), FAMILIES, seed)["pairs"]
        v = doc["verdicts"][label]
        assert v["bootstrap_seed"] == seed and v["pairs"] == {
            o: want[f"chadc vs {o}"] for o in FAMILIES[1:]
        }
        assert v["pairs"]["se3"]["paired_flights"] == len(mine) // 3
    # the flights in their campaigns' order, and the first campaign's seed, matter
    mine = [r for r in rows if r["set"] == "validation"]
    v = doc["verdicts"]["validation"]["pairs"]
    for flight, seed in ((lambda i, k: 1_000_000 * i - k, 201), (lambda i, k: i / 1e6 + k, 201),
                         (lambda i, k: 1_000_000 * i + k, 202)):  # fmt: skip
        other = [r | {"flight": flight(r["campaign"] != "validation-hop", r["flight"])}
                 for r in mine]  # fmt: skip
        want = summarize(_table(other), FAMILIES, seed)["pairs"]
        assert v != {o: want[f"chadc vs {o}"] for o in FAMILIES[1:]}
    assert doc["targets"] == contest.targets(doc | {"targets": None})


def test_the_numbers_of_a_contest_without_chadc_or_a_completed_design_or_robustness():
    flown, rows, trials = _contest(("se3", "hinf-integral"))
    rows = [r for r in rows if r["set"] != "robustness"]
    trials["se3"] = [_trial("se3", 0, math.inf, 1.0, state="pruned")]
    doc = contest.contest_numbers(flown[:4], _table(rows), trials, {})
    assert doc["verdicts"] == {} and "pairs" not in doc["manoeuvres"][0]
    e = doc["families"]["se3"]
    assert e["chosen"] is None and math.isnan(e["training_median_m"])
    assert math.isnan(e["generalisation_ratio"]) and e["points"] == [] and e["gain_front"] == []
    assert math.isnan(e["robustness_median_m"])  # none flown here
    assert doc["targets"]["generalisation"]["se3"] is False
    flown, rows, trials = _contest(("chadc",))
    doc = contest.contest_numbers(flown, _table(rows), trials, {})
    assert doc["verdicts"] == {} and doc["targets"]["all_met"] is False
    flown, rows, trials = _contest(("chadc", "se3"))
    doc = contest.contest_numbers(flown[:4], _table(rows), trials, {})
    assert list(doc["verdicts"]) == ["validation"]  # no robustness flights: no verdict
    doc = contest.contest_numbers(flown[:2] + flown[4:], _table(rows), trials, {})
    assert list(doc["verdicts"]) == ["robustness-square"]  # nor validation ones
    trials["chadc"] = []
    doc = contest.contest_numbers(flown[:4], _table(rows), trials, {})
    assert doc["families"]["chadc"]["chosen"] is None and doc["families"]["chadc"]["trials"] == 0


def _pair(win, lo, ratio, hi):
    return {
        "win_rate": win,
        "win_rate_ci95": [lo, 0.99],
        "median_ratio_tracking_rmse": ratio,
        "median_ratio_ci95": [0.1, hi],
    }


def test_the_targets_at_their_thresholds_and_with_missing_estimates():
    assert contest.TARGETS == {"win_rate": 0.7, "median_ratio": 0.8, "generalisation": 1.25}
    doc = {
        "verdicts": {
            "validation": {
                "pairs": {
                    "se3": _pair(0.7, 0.7, 0.8, 0.8),
                    "hinf-integral": _pair(None, None, None, None),
                }
            },
            "robustness-square": {"pairs": {"se3": _pair(0.69, 0.71, 0.81, 0.79)}},
        },
        "families": {
            "chadc": {"generalisation_ratio": 1.25},
            "se3": {"generalisation_ratio": math.nan},
        },
    }
    t = contest.targets(doc)
    assert t["thresholds"] == contest.TARGETS and t["thresholds"] is not contest.TARGETS
    assert t["verdicts"] == {
        "validation: chadc vs se3": {
            "win_rate": True,
            "median_ratio": True,
            "met": True,
            "met_by_interval": True,
        },
        "validation: chadc vs hinf-integral": {
            "win_rate": False,
            "median_ratio": False,
            "met": False,
            "met_by_interval": False,
        },
        "robustness-square: chadc vs se3": {
            "win_rate": False,
            "median_ratio": False,
            "met": False,
            "met_by_interval": True,
        },
    }
    assert t["generalisation"] == {"chadc": True, "se3": False} and t["all_met"] is False
    for win, ratio, lo, hi, met, by in (
        (0.7, None, 0.7, 0.8, False, True),
        (None, 0.8, 0.7, 0.8, False, True),
        (0.8, 0.7, None, 0.8, True, False),
        (0.8, 0.7, 0.7, None, True, False),
    ):
        t = contest.targets(
            {
                "verdicts": {"v": {"pairs": {"x": _pair(win, lo, ratio, hi)}}},
                "families": {"chadc": {"generalisation_ratio": 1.0}},
            }
        )
        assert t["verdicts"]["v: chadc vs x"]["met"] is met
        assert t["verdicts"]["v: chadc vs x"]["met_by_interval"] is by
        assert t["all_met"] is met
    over = contest.targets({"verdicts": {}, "families": {"se3": {"generalisation_ratio": 1.3}}})
    assert over["generalisation"] == {"se3": False}
    no = contest.targets({"verdicts": {}, "families": {"chadc": {"generalisation_ratio": 1.0}}})
    assert no["all_met"] is False and no["generalisation"] == {"chadc": True}


# -- measure_contest -----------------------------------------------------------------------------


def test_measure_contest_flies_each_family_s_best_design_and_records_what_it_flew(
    tmp_path, monkeypatch
):
    rec = _record("sqlite:////x/tune.db", families=("se3", "hinf-integral", "chadc"))
    folder = _write(tmp_path / "s", rec)
    synth, flew, pools = [], [], []
    monkeypatch.setattr(contest, "synthesize_design", lambda *a: synth.append(a) or f"G-{a[0]}")

    def fly(flown, designs, pool, engine):
        flew.append((flown, designs, pool, engine))
        rows = [
            _row(f.set, f.plan.campaign.name, k, fam, 0.1 * (k + 1), "completed")
            for f in flown
            for k in range(f.flights)
            for fam in designs
        ]
        return _table(rows)

    class Spy(Pool):
        closed = 0

        def close(self):
            Spy.closed += 1

    monkeypatch.setattr(contest, "fly_contest", fly)
    monkeypatch.setattr(
        contest, "open_pool", lambda w, s: pools.append((w, s, Spy())) or pools[-1][2]
    )
    lines = []
    doc, table = contest.measure_contest(
        folder,
        validate_flights=2,
        robustness_flights=1,
        workers=3,
        scheduler="tcp://s:1",
        engine="python",
        echo=lines.append,
    )
    assert [s[0] for s in synth] == FAMILIES  # CHADC first, then the families' order
    assert all(s[1] == {"x": 4.0} and s[2] == QuadrotorParams() and s[3] == 154.0 for s in synth)
    (flown, designs, pool, engine) = flew[0]
    assert pool is pools[0][2]
    pools[0] = pools[0][:2]
    assert designs == {f: f"G-{f}" for f in FAMILIES} and list(designs) == FAMILIES
    assert engine == "python" and pools == [(3, "tcp://s:1")] and Spy.closed == 1
    assert [(f.set, f.flights) for f in flown] == [
        ("training", 2),
        ("training", 2),
        ("validation", 2),
        ("robustness", 1),
    ]
    assert all(f.plan.controllers == FAMILIES for f in flown)
    assert lines == ["flying 7 flights x 3 designs on this process"]
    assert table.num_rows == 21 and list(doc["families"]) == FAMILIES
    assert doc["budgets"] == rec["budgets"]
    assert doc["search"] == {
        "folder": str(folder),
        "command": "cadc tune (t)",
        "storage": "sqlite:////x/tune.db",
        "study": "t",
        "trials_from": "record.json",
        "search": rec["search"],
    }
    assert doc["flown"] == [
        {"set": "training", "campaign": "train-hover", "seed": 5, "flights": 2},
        {"set": "training", "campaign": "train-step", "seed": 6, "flights": 2},
        {"set": "validation", "campaign": "validation-hop", "seed": 201, "flights": 2},
        {"set": "robustness", "campaign": "robustness-square", "seed": 2026, "flights": 1},
    ]
    assert doc["where"] == "this process" and 0.0 <= doc["wall_time_s"] < 60.0
    assert doc["families"]["chadc"]["chosen"]["trial"] == 4
    # defaults: 100 validation and 200 robustness flights, the compiled engine, all cores
    flew.clear()
    pools.clear()
    contest.measure_contest(folder, echo=lines.append)
    assert [f.flights for f in flew[0][0]] == [2, 2, 100, 200] and flew[0][3] == "compiled"
    assert [p[:2] for p in pools] == [(None, None)] and lines[
        -1
    ] == "flying 304 flights x 3 designs on this process"
    # a pool that failed is closed too
    monkeypatch.setattr(contest, "fly_contest", lambda *a: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        contest.measure_contest(folder, validate_flights=0, robustness_flights=0, echo=print)
    assert Spy.closed == 3


def test_measure_contest_reads_the_storage_given_and_flies_chadc_first_then_the_families_order(
    tmp_path, monkeypatch
):
    fams = ("hinf-integral", "chadc", "se3")
    rec = _record("sqlite:////x/tune.db", families=fams)
    folder = _write(tmp_path / "s", rec)
    elsewhere = _write(tmp_path / "e", rec, {f: [_trial(f, 1, 0.3, 2.0)] for f in fams})
    url = f"sqlite:///{elsewhere / 'tune.db'}"
    flew = []
    monkeypatch.setattr(contest, "synthesize_design", lambda *a: "G")
    monkeypatch.setattr(contest, "fly_contest", lambda f, d, p, e: flew.append(list(d)) or _table(
        [_row(x.set, x.plan.campaign.name, k, fam, 0.1, "completed") for x in f
         for k in range(x.flights) for fam in d]))  # fmt: skip
    doc, _ = contest.measure_contest(folder, validate_flights=0, robustness_flights=0,
                                     storage=url, workers=1, echo=lambda s: None)  # fmt: skip
    assert doc["search"]["trials_from"] == url and doc["families"]["se3"]["chosen"]["trial"] == 1
    assert flew == [["chadc", "hinf-integral", "se3"]]
    monkeypatch.setattr(contest, "FAMILIES", ("se3", "hinf-integral", "chadc"))
    contest.measure_contest(folder, validate_flights=0, robustness_flights=0, workers=1,
                            echo=lambda s: None)  # fmt: skip
    assert flew[-1] == ["chadc", "se3", "hinf-integral"]  # CHADC, then FAMILIES' order


def test_measure_contest_refuses_negative_flights_and_a_family_without_a_design(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(contest, "synthesize_design", lambda *a: "G")
    for kw in ({"validate_flights": -1}, {"robustness_flights": -1}):
        with pytest.raises(
            ConfigError,
            match=r"^--validate-flights, --robustness-flights: "
            r"expected >= 0$",
        ):
            contest.measure_contest(tmp_path, **kw)
    trials = {
        "chadc": [_trial("chadc", 0, 0.2, 1.0)],
        "se3": [_trial("se3", 0, math.inf, 1.0, state="pruned")],
    }
    folder = _write(tmp_path / "s", _record("sqlite:////x/tune.db", trials=trials))
    with pytest.raises(ConfigError, match=r"^.*/s: se3 has no completed trial; its search found"):
        contest.measure_contest(folder, validate_flights=0, robustness_flights=0)
    trials["se3"] = []
    folder = _write(tmp_path / "t", _record("sqlite:////x/tune.db", trials=trials))
    with pytest.raises(ConfigError, match=r"se3 has no completed trial"):
        contest.measure_contest(folder, validate_flights=0, robustness_flights=0)


def test_the_pareto_front_keeps_the_first_of_equal_points_by_increasing_budget():
    x = [3.0, 1.0, 2.0, 2.0, 4.0, 1.0]
    y = [1.0, 5.0, 2.0, 3.0, 0.5, 5.0]
    assert contest.pareto_front(x, y) == [1, 2, 0, 4]
    assert contest.pareto_front([1.0, 1.0], [2.0, 1.0]) == [1]  # the same budget: the better
    assert contest.pareto_front([2.0], [math.inf]) == []  # nothing scored: no front
    assert contest.pareto_front([], []) == []


def test_a_record_is_read_as_utf8_and_keeps_each_trial_s_flights_that_did_not_complete(
    tmp_path, monkeypatch
):
    import pathlib

    t = _trial("se3", 0, 0.2, 1.0)
    t.note, t.not_completed = "vérifié", ["train-hover flight 3: diverged: à t = 1 s"]
    rec = _record("sqlite:////x/tune.db", trials={"se3": [t]})
    folder = tmp_path / "u"
    folder.mkdir()
    (folder / "record.json").write_bytes(json.dumps(rec, ensure_ascii=False).encode())
    real_open = pathlib.Path.open

    def locale_open(self, mode="r", buffering=-1, encoding=None, *args, **kw):
        if "b" not in mode and encoding in (None, "locale"):  # a Latin-1 locale's codec
            encoding = "latin-1"
        return real_open(self, mode, buffering, encoding, *args, **kw)

    monkeypatch.setattr(pathlib.Path, "open", locale_open)
    _, trials, source = contest.load_search(folder)
    (got,) = trials["se3"]
    assert source == "record.json" and got.note == "vérifié"
    assert got.not_completed == ["train-hover flight 3: diverged: à t = 1 s"]
