"""``cadc contest`` on a tiny real search (two trials per family, one flight per training
campaign): its numbers against an independent computation over its flights table, the training
flights re-flown to the search's own scores, the Pareto fronts against brute force, the figures'
titles and labels, and the refusals."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cadc.cli import app
from cadc.errors import ConfigError
from cadc.report import contest as report
from cadc.tune import contest
from cadc.tune.command import run_tune

runner = CliRunner()
FAMILIES = ["chadc", "hinf-integral", "se3"]


@pytest.fixture(scope="module")
def search(tmp_path_factory):
    """A finished search of the three families and its contest, written by the command line."""
    folder = tmp_path_factory.mktemp("search")
    opts = {
        "controller": FAMILIES, "campaign": ["train-hover", "train-step"], "flights": 1,
        "seed": None, "trials": 2, "batch": 2, "search_seed": 0, "sampler": "tpe",
        "prune": True, "max_gain": 1000.0, "max_noise": None, "validate": ["validation-hop",
        "validation-climb"], "validate_flights": 0, "storage": None, "study": "t",
        "workers": 1, "scheduler": None, "out": folder,
    }  # fmt: skip
    record, found = run_tune(opts, command="cadc tune (test)", echo=lambda s: None)
    assert found
    out = folder / "contest"
    args = ["--validate-flights", "3", "--robustness-flights", "2", "--workers", "1"]
    res = runner.invoke(app, ["contest", str(folder), *args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "contest.json").read_text())
    table = pq.read_table(out / "contest-flights.parquet").to_pylist()
    return {"folder": folder, "out": out, "record": record, "doc": doc, "rows": table,
            "output": res.output}  # fmt: skip


def _rmse(rows, family, **where):
    return np.array([
        r["tracking_rmse_m"] if r["status"] == "completed" else np.inf
        for r in rows
        if r["controller"] == family and all(r[k] == v for k, v in where.items())
    ])  # fmt: skip


def test_every_flight_is_flown_by_every_family_on_the_same_flights(search):
    rows, doc = search["rows"], search["doc"]
    assert [(f["set"], f["campaign"], f["flights"]) for f in doc["flown"]] == [
        ("training", "train-hover", 1), ("training", "train-step", 1),
        ("validation", "validation-hop", 3), ("validation", "validation-climb", 3),
        ("robustness", "robustness-square", 2),
    ]  # fmt: skip
    keys = {f: [(r["campaign"], r["flight"]) for r in rows if r["controller"] == f]
            for f in FAMILIES}  # fmt: skip
    assert keys["chadc"] == keys["hinf-integral"] == keys["se3"]
    assert len(keys["chadc"]) == 1 + 1 + 3 + 3 + 2


def test_training_flights_reflown_give_the_search_scores(search):
    for f in FAMILIES:
        e = search["doc"]["families"][f]
        best = search["record"]["families"][f]["best"]
        assert e["chosen"]["trial"] == best["trial"]
        assert e["training_median_m"] == best["median_tracking_rmse_m"]
        assert e["training_reflown_median_m"] == pytest.approx(e["training_median_m"], rel=1e-9)


def test_scores_tables_and_generalisation_match_numpy_over_the_flights(search):
    rows, doc = search["rows"], search["doc"]
    for f in FAMILIES:
        e = doc["families"][f]
        val = _rmse(rows, f, set="validation")
        assert val.size == 6
        assert e["validation_median_m"] == pytest.approx(float(np.median(val)), rel=1e-12)
        assert e["validation_completed"] == int(np.isfinite(val).sum())
        ratio = float(np.median(val)) / e["training_median_m"]
        assert e["generalisation_ratio"] == pytest.approx(ratio, rel=1e-12)
        assert doc["targets"]["generalisation"][f] == (ratio <= 1.25)
        rob = _rmse(rows, f, set="robustness")
        assert e["robustness_median_m"] == pytest.approx(float(np.median(rob)), rel=1e-12)
    assert len(doc["manoeuvres"]) == 5
    for m in doc["manoeuvres"]:
        for f in FAMILIES:
            v = _rmse(rows, f, set=m["set"], campaign=m["campaign"])
            c = m["families"][f]
            assert c["flown"] == v.size == m["flights"]
            assert c["completed"] == int(np.isfinite(v).sum())
            assert c["median_tracking_rmse_m"] == pytest.approx(float(np.median(v)), rel=1e-12)


@pytest.mark.parametrize("label,where", [("validation", "validation"),
                                         ("robustness-square", "robustness")])  # fmt: skip
def test_paired_verdicts_match_numpy_over_the_flights(search, label, where):
    rows, v = search["rows"], search["doc"]["verdicts"][label]
    assert set(v["pairs"]) == {"hinf-integral", "se3"}
    a = _rmse(rows, "chadc", set=where)
    for opp, p in v["pairs"].items():
        b = _rmse(rows, opp, set=where)
        keep = np.isfinite(a) | np.isfinite(b)
        sa, sb = a[keep], b[keep]
        assert p["paired_flights"] == sa.size
        wins = np.where(sa < sb, 1.0, np.where(sa == sb, 0.5, 0.0))
        assert p["win_rate"] == pytest.approx(float(wins.mean()), abs=1e-12)
        both = np.isfinite(sa) & np.isfinite(sb)
        if both.any():
            r = float(np.median(sa[both] / sb[both]))
            assert p["median_ratio_tracking_rmse"] == pytest.approx(r, rel=1e-12)
            lo, hi = p["median_ratio_ci95"]
            assert lo <= hi
        lo, hi = p["win_rate_ci95"]
        assert 0.0 <= lo <= hi <= 1.0
        if where == "robustness":  # one campaign: its manoeuvre's pair is the same numbers
            m = search["doc"]["manoeuvres"][-1]["pairs"][opp]
            assert m["win_rate"] == p["win_rate"]
            assert m["median_ratio_tracking_rmse"] == p["median_ratio_tracking_rmse"]
        met = search["doc"]["targets"]["verdicts"][f"{label}: chadc vs {opp}"]
        assert met["win_rate"] == (p["win_rate"] >= 0.7)


def test_pareto_points_and_fronts_against_brute_force(search):
    for f in FAMILIES:
        e = search["doc"]["families"][f]
        done = [
            t
            for t in search["record"]["families"][f]["trials"]
            if t["state"] == "complete" and math.isfinite(t["median_tracking_rmse_m"])
        ]
        assert sorted(p["trial"] for p in e["points"]) == sorted(t["trial"] for t in done)
        for key, front in (("gain_budget", "gain_front"), ("noise_budget_rad_s", "noise_front")):
            pts = e["points"]
            nd = [p["trial"] for p in pts if not any(
                q[key] <= p[key] and q["median_tracking_rmse_m"] <= p["median_tracking_rmse_m"]
                and (q[key], q["median_tracking_rmse_m"]) != (p[key], p["median_tracking_rmse_m"])
                for q in pts)]  # fmt: skip
            assert sorted(e[front]) == sorted(nd)
            assert e["chosen"]["trial"] in e[front]


def test_pareto_front_rule():
    x = [3.0, 1.0, 2.0, 2.0, 4.0, 1.0]
    y = [1.0, 5.0, 2.0, 3.0, 0.5, 5.0]
    assert contest.pareto_front(x, y) == [1, 2, 0, 4]  # increasing x; the first of equals kept
    assert contest.pareto_front([], []) == []


def test_figures_have_titles_and_axis_labels(search):
    out = search["out"]
    figs = report.figures(search["doc"])
    assert set(figs) == {f"pareto-{f}.png" for f in FAMILIES} | {"pareto-fronts.png",
                                                                "generalisation.png"}  # fmt: skip
    for name, fig in figs.items():
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        for ax in fig.axes:
            assert ax.get_title() and ax.get_xlabel() and ax.get_ylabel(), name
        if name.startswith("pareto"):
            assert fig._suptitle is not None and fig._suptitle.get_text(), name


def test_summary_page_and_console(search):
    md = (search["out"] / "contest.md").read_text()
    for head in ("## Chosen designs", "## Per manoeuvre", "## Paired verdicts", "## Figures"):
        assert head in md
    assert md.count("| validation | validation-") == 4  # the scores, the pairs
    assert "robustness-square" in md and "figures/pareto-chadc.png" in md
    assert "validation: chadc vs hinf-integral: win rate" in search["output"]


def test_trials_from_record_json_when_the_storage_is_gone(search, tmp_path):
    folder = tmp_path / "moved"
    shutil.copytree(search["folder"], folder, ignore=shutil.ignore_patterns("tune.db", "contest"))
    _, trials, source = contest.load_search(folder)
    assert source == "record.json"
    _, again, url = contest.load_search(search["folder"])
    assert url.startswith("sqlite:///")
    for f in FAMILIES:
        assert [t.slot for t in trials[f]] == [t.slot for t in again[f]]
        assert trials[f][0].design == again[f][0].design


def test_refusals(tmp_path, search):
    res = runner.invoke(app, ["contest", str(tmp_path)])
    assert res.exit_code == 2
    assert "record.json" in res.output
    with pytest.raises(ConfigError, match="expected >= 0"):
        contest.measure_contest(search["folder"], validate_flights=-1)
    with pytest.raises(ConfigError, match="robustness-square has 1000 flights"):
        contest.measure_contest(search["folder"], validate_flights=1, robustness_flights=1001)


def test_targets_need_every_verdict_and_the_generalisation():
    pair = {"win_rate": 0.8, "win_rate_ci95": [0.75, 0.85], "median_ratio_tracking_rmse": 0.7,
            "median_ratio_ci95": [0.65, 0.82]}  # fmt: skip
    doc = {
        "verdicts": {"validation": {"pairs": {"se3": pair}}},
        "families": {"chadc": {"generalisation_ratio": 1.2}},
    }
    t = contest.targets(doc)
    assert t["verdicts"]["validation: chadc vs se3"] == {
        "win_rate": True, "median_ratio": True, "met": True, "met_by_interval": False
    }  # fmt: skip
    assert t["all_met"]
    doc["families"]["chadc"]["generalisation_ratio"] = 1.3
    assert not contest.targets(doc)["all_met"]
