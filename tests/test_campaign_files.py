"""Campaign files and summaries without flying: each validation error's message, key paths,
relative scenario paths, and ``summarize`` / ``verdict`` against hand-computed tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from cadc.campaign import load_campaign, summarize
from cadc.campaign.spec import builtin_campaigns, parse_key
from cadc.errors import ConfigError

HEAD = 'name = "c"\nscenario = "paper-step20"\nflights = 3\n'


def _uniform(key: str, extra: str = "low = 0.4\nhigh = 0.6\n") -> str:
    return f'[[vary]]\nkey = "{key}"\ndistribution = "uniform"\n{extra}'


def _load(tmp_path: Path, body: str, head: str = HEAD, **kw):
    path = tmp_path / "c.toml"
    path.write_text(head + body, encoding="utf-8")
    return load_campaign(path, **kw)


ERRORS = {
    "missing-parameter": (_uniform("plant.mass", "low = 0.4\n"), "uniform needs high"),
    "extra-parameter": (
        _uniform("plant.mass", "low = 0.4\nhigh = 0.6\nmean = 0.5\n"),
        "uniform takes no mean (vary key 'plant.mass')",
    ),
    "empty-choice": (
        '[[vary]]\nkey = "plant.mass"\ndistribution = "choice"\nvalues = []\n',
        "choice needs at least one value",
    ),
    "scale-a-word": (
        '[[vary]]\nkey = "plant.mass"\ndistribution = "choice"\nmode = "scale"\n'
        'values = [1.0, "big"]\n',
        'mode = "scale" needs numeric values',
    ),
    "low-above-high": (_uniform("plant.mass", "low = 0.6\nhigh = 0.4\n"), "low must be below high"),
    "zero-std": (
        '[[vary]]\nkey = "plant.mass"\ndistribution = "normal"\nmean = 0.5\nstd = 0.0\n',
        "normal needs std > 0",
    ),
    "ragged-lists": (
        _uniform("plant.inertia", "low = [1e-3, 1e-3, 1e-3]\nhigh = [1e-2, 1e-2]\n"),
        "parameter lists of different lengths",
    ),
    "same-controller-twice": ("", "controllers: each at most once"),
    "key-twice": (_uniform("plant.mass") + _uniform("plant.mass"), "'plant.mass' is varied twice"),
    "empty-part": (_uniform("plant..mass"), "expected dotted scenario keys"),
    "below-a-value": (_uniform("duration.x"), "'duration.x' goes below a value"),
    "per-flight-key": (_uniform("seed", "low = 1\nhigh = 5\n"), "the campaign sets it per flight"),
    "a-table": (_uniform("mpc"), "'mpc' is a table; vary one of its keys: mpc."),
    "not-numeric": (
        _uniform("reference.kind"), 'its base value is \'step\'; use distribution = "choice"'
    ),
    "scale-nothing": (
        '[[vary]]\nkey = "wind"\ndistribution = "choice"\nmode = "scale"\nvalues = [1.0, 2.0]\n',
        "'wind': no base value to scale; use mode = set",
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(ERRORS))
def test_bad_vary_entries_are_one_clear_error(tmp_path, case):
    body, message = ERRORS[case]
    head = HEAD
    if case == "same-controller-twice":
        head += 'controllers = ["chadc", "chadc"]\n'
    with pytest.raises(ConfigError) as info:
        _load(tmp_path, body, head)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_parse_key_accepts_both_index_forms():
    assert parse_key("disturbances[2].force") == ("disturbances", 2, "force")
    assert parse_key(" disturbances.2.force ") == ("disturbances", 2, "force")
    with pytest.raises(ConfigError, match="expected dotted scenario keys"):
        parse_key("  ")


def test_flights_override_and_flight_index_are_checked(tmp_path):
    with pytest.raises(ConfigError, match="--flights: expected a positive number of flights"):
        _load(tmp_path, "", flights=0)
    plan = _load(tmp_path, "")
    with pytest.raises(ConfigError, match=r"--flight 3: expected 0 <= K < 3"):
        plan.draw(3)
    with pytest.raises(ConfigError, match="--flight -1"):
        plan.draw(-1)


def test_unreadable_file_and_invalid_inline_scenario(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(HEAD.encode() + b'description = "caf\xe9"\n')
    with pytest.raises(ConfigError, match="cannot read the file"):
        load_campaign(path)
    head = 'name = "c"\nflights = 2\n[scenario]\nextends = "paper-step20"\nduration = -1.0\n'
    with pytest.raises(ConfigError) as info:
        _load(tmp_path, "", head)
    assert "scenario: scenario.duration" in str(info.value)


def test_a_scenario_path_is_relative_to_the_campaign_file(tmp_path):
    sub = tmp_path / "study"
    sub.mkdir()
    (sub / "base.toml").write_text(
        'name = "base"\nduration = 2.5\n[reference]\nkind = "step"\nposition = [1.0, 0.0, 0.0]\n',
        encoding="utf-8",
    )
    (sub / "c.toml").write_text(
        'name = "c"\nscenario = "base.toml"\nflights = 2\n' + _uniform("plant.mass"),
        encoding="utf-8",
    )
    plan = load_campaign(sub / "c.toml")  # resolved beside c.toml, not in the working folder
    sc = plan.scenario(plan.draw(1))
    assert sc.duration == 2.5 and sc.name == "base#1"
    assert 0.4 <= sc.plant.mass <= 0.6 and sc.seed == plan.draw(1).seed


def test_builtin_campaigns_are_listed_with_their_descriptions():
    items = builtin_campaigns()
    assert {"robustness-square", "robustness-square-ideal"} <= set(items)
    assert all(isinstance(d, str) and d for d in items.values())


# -- summarize and verdict on hand-made tables ------------------------------------------------


def _table(rows):
    """rows: (flight, controller, status, tracking_rmse_m)."""
    f, c, s, r = zip(*rows, strict=True)
    return pa.table(
        {"flight": list(f), "controller": list(c), "status": list(s), "tracking_rmse_m": list(r)}
    )


C2 = ["chadc", "hinf-integral"]


def test_summary_of_a_mixed_campaign_by_hand():
    table = _table([
        (0, "chadc", "completed", 0.1), (0, "hinf-integral", "completed", 0.2),
        (1, "chadc", "completed", 0.2), (1, "hinf-integral", "completed", 0.1),
        (2, "chadc", "diverged", None), (2, "hinf-integral", "completed", 0.3),
        (3, "chadc", "diverged", None), (3, "hinf-integral", "error", None),
    ])  # fmt: skip
    doc = summarize(table, C2, seed=5)
    assert doc["flights"] == 4
    assert doc["controllers"]["chadc"]["status"] == {"completed": 2, "diverged": 2}
    q = doc["controllers"]["hinf-integral"]["metrics"]["tracking_rmse_m"]
    assert q["p50"] == pytest.approx(0.2) and q["max"] == pytest.approx(0.3)
    assert "position_rmse_m" not in doc["controllers"]["chadc"]["metrics"]  # no such column
    p = doc["pairs"]["chadc vs hinf-integral"]
    # flight 3 (neither completed) is left out; chadc wins flight 0 only
    assert p["paired_flights"] == 3 and p["both_completed"] == 2
    assert p["win_rate"] == pytest.approx(1 / 3)
    assert p["median_ratio_tracking_rmse"] == pytest.approx(np.median([0.5, 2.0]))
    lo, hi = p["median_ratio_ci95"]
    assert 0.5 <= lo <= hi <= 2.0
    assert doc["verdict"] == (
        "The integral H∞ baseline tracked better than CHADC in 67 % of 3 paired flights, "
        f"median tracking-RMSE ratio chadc/hinf-integral 1.25 [{lo:.2f}, {hi:.2f}]; "
        "not completed: chadc 2, hinf-integral 1."
    )
    assert summarize(table, C2, seed=5) == doc  # the bootstrap is seeded


def test_summary_when_one_or_no_controller_completes():
    one = summarize(
        _table([(0, "chadc", "completed", 0.25), (0, "hinf-integral", "diverged", None)]), C2, 0
    )
    p = one["pairs"]["chadc vs hinf-integral"]
    assert p["win_rate"] == 1.0 and p["median_ratio_tracking_rmse"] is None
    assert p["median_ratio_ci95"] == [None, None]
    assert one["verdict"] == (
        "CHADC tracked better than the integral H∞ baseline in 100 % of 1 paired flights; "
        "not completed: chadc 0, hinf-integral 1."
    )
    none = summarize(
        _table([(0, "chadc", "error", None), (0, "hinf-integral", "diverged", None)]), C2, 0
    )
    q = none["controllers"]["chadc"]["metrics"]["tracking_rmse_m"]
    assert q == {"p50": None, "p90": None, "p99": None, "max": None}
    assert none["pairs"]["chadc vs hinf-integral"]["win_rate_ci95"] == [None, None]
    assert none["verdict"] == "No flight of 1 completed with either chadc or hinf-integral."


def test_verdict_of_a_single_controller():
    table = _table([(0, "chadc", "completed", 0.1), (1, "chadc", "completed", 0.3),
                    (2, "chadc", "diverged", None)])  # fmt: skip
    doc = summarize(table, ["chadc"], 0)
    assert doc["pairs"] == {}
    assert doc["verdict"] == "CHADC completed 2 of 3 flights, median tracking RMSE 0.200 m."
    bad = summarize(_table([(0, "hinf-integral", "error", None)]), ["hinf-integral"], 0)
    assert bad["verdict"] == "the integral H∞ baseline completed 0 of 1 flights."


# -- the driver's checks and a flight's failures, without flying -----------------------------


def test_output_folder_of_another_campaign_and_unflown_parts(tmp_path):
    from cadc.campaign import run as campaign_run
    from cadc.errors import CadcError

    a = _load(tmp_path, _uniform("plant.mass"))
    b = _load(tmp_path, _uniform("plant.mass"), flights=5)
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="--workers: expected at least 1, got 0"):
        campaign_run.run_campaign(a, out, workers=0)
    assert campaign_run._prepare_out(a, out, resume=False) == set()  # writes the manifest
    with pytest.raises(ConfigError, match="holds another campaign \\(or other --flights\\)"):
        campaign_run._prepare_out(b, out, resume=True)
    with pytest.raises(CadcError, match="3 flights not flown yet; complete them with --resume"):
        campaign_run.collect(a, out)


def test_a_draw_the_scenario_rejects_and_a_failed_synthesis_are_rows(tmp_path, monkeypatch):
    from cadc.campaign import flight as campaign_run
    from cadc.campaign.spec import CampaignPlan
    from cadc.errors import SynthesisError

    head = HEAD.replace("flights = 3", "flights = 2") + 'controllers = ["hinf-integral"]\n'
    plan = _load(tmp_path, '[[vary]]\nkey = "vehicle.mass"\ndistribution = "choice"\n'
                           "values = [0.5]\n", head)  # fmt: skip
    real = CampaignPlan.scenario

    def rejects_flight_1(self, flight):
        if flight.flight == 1:
            raise ConfigError("invalid Scenario: plant.mass: too heavy")
        return real(self, flight)

    def no_gains(inner, vehicle):
        raise SynthesisError("LMIs infeasible")

    monkeypatch.setattr(CampaignPlan, "scenario", rejects_flight_1)
    monkeypatch.setattr(campaign_run, "resolve_gains", no_gains)
    gains = campaign_run.resolve_campaign_gains(plan, [0, 1])
    assert list(gains.values()) == ["SynthesisError: LMIs infeasible"]  # one model, solved once
    (row0,) = campaign_run.fly_flight(plan, 0, gains)
    assert row0["status"] == "error" and row0["flight"] == 0
    assert row0["message"] == "CadcError: gains: SynthesisError: LMIs infeasible"
    (row1,) = campaign_run.fly_flight(plan, 1, gains)
    assert row1["status"] == "error" and row1["vary.vehicle.mass"] == 0.5
    assert row1["message"] == "CadcError: ConfigError: invalid Scenario: plant.mass: too heavy"


def test_campaign_figures_and_report_without_sampled_parameters(tmp_path):
    from cadc.report.campaign import write_figures, write_report

    # nothing varied, and one controller never completed: one CDF, no parameter figures
    table = _table([
        (0, "chadc", "completed", 0.1), (0, "hinf-integral", "diverged", None),
        (1, "chadc", "completed", 0.3), (1, "hinf-integral", "diverged", None),
    ])  # fmt: skip
    paths = write_figures(table, C2, tmp_path)
    assert [p.name for p in paths] == ["cdf_tracking_rmse.png"] and paths[0].stat().st_size > 0
    doc = summarize(table, C2, 0)
    page = write_report(table, doc, C2, "no <vary>", tmp_path / "report.html").read_text()
    assert "<title>no &lt;vary&gt;</title>" in page
    assert "CHADC tracked better than the integral H∞ baseline in 100 % of 2" in page
    assert "each metric against each sampled parameter" not in page
    assert "where the failures are" not in page
