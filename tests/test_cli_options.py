"""Command-line options and exits not driven elsewhere: ``run --report --animate``, ``tune``'s
outputs and its exit 1, ``campaign --flight``, a campaign whose workers were lost or that was
interrupted. The library calls behind ``tune`` and ``campaign`` are replaced where the test is
about the command line only."""

from __future__ import annotations

import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import tomli_w
from typer.testing import CliRunner

from cadc import campaign as campaign_pkg
from cadc import load_scenario
from cadc.campaign.run import MANIFEST, CampaignOutcome
from cadc.cli import app
from cadc.errors import ConfigError
from cadc.tune import command as tune_command

runner = CliRunner()

CAMPAIGN = """
name = "tiny"
flights = 3
seed = 3
controllers = ["chadc"]

[scenario]
extends = "paper-step20"
duration = 0.3

[[vary]]
key = "plant.mass"
mode = "scale"
distribution = "uniform"
low = 0.9
high = 1.1
"""


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(CAMPAIGN, encoding="utf-8")
    return path


def test_run_writes_the_report_and_a_gif(tmp_path):
    raw = load_scenario("paper-step20").model_dump(mode="json", exclude_none=True)
    raw["duration"] = 0.3
    path = tmp_path / "s.toml"
    with path.open("wb") as f:
        tomli_w.dump(raw, f)
    out = tmp_path / "o"
    res = runner.invoke(
        app,
        ["run", str(path), "--no-figures", "--log", "none", "--report", "--animate",
         "--animate-format", "gif", "--animate-seconds", "0.4", "--animate-fps", "5",
         "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["flight.gif", "metrics.json", "report.html"]
    assert (out / "flight.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "paper-step20" in page and "position_rmse_m" in page


def test_tune_passes_its_options_and_exits_1_without_a_design(tmp_path, monkeypatch):
    passed = []
    found = [True]

    def fake(opts, *, command, echo):
        passed.append((opts, command))
        echo("searching")
        return {}, found[0]

    monkeypatch.setattr(tune_command, "run_tune", fake)
    args = ["tune", "-c", "se3", "-c", "chadc", "--campaign", "train-hover",
            "--campaign", "training", "--trials", "3", "--batch", "2",
            "--storage", "sqlite:///x.db", "--workers", "2", "--no-prune",
            "--max-noise", "17.5", "--out", str(tmp_path)]  # fmt: skip
    # the command line is recorded as the shell gave it (sys.argv), not as pytest was started
    monkeypatch.setattr(sys, "argv", ["/usr/bin/cadc", *args])
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    opts, cmd = passed[-1]
    assert [str(c) for c in opts["controller"]] == ["se3", "chadc"]
    assert opts["campaign"] == ["train-hover", "training"] and opts["validate"] == ["validation"]
    assert (opts["trials"], opts["batch"], opts["workers"], opts["prune"]) == (3, 2, 2, False)
    assert opts["storage"] == "sqlite:///x.db" and opts["max_noise"] == 17.5
    assert opts["out"] == tmp_path and opts["seed"] is None and opts["flights"] == 2
    assert cmd == " ".join(["cadc", *args]) and "searching" in res.output
    found[0] = False
    res = runner.invoke(app, ["tune", "--out", str(tmp_path)])
    assert res.exit_code == 1 and "found no design within the budgets" in res.output


def test_tune_rejects_a_negative_validation_count(tmp_path):
    opts = {"controller": ["chadc"], "validate_flights": -1}
    with pytest.raises(ConfigError, match="--validate-flights: expected >= 0, got -1"):
        tune_command.run_tune(opts, command="t")
    with pytest.raises(ConfigError, match=r"--controller: expected one of .*, got 'pid'"):
        tune_command.run_tune({"controller": ["pid"]}, command="t")


def test_campaign_flight_k_writes_its_rows_only(tiny, tmp_path):
    out = tmp_path / "one"
    res = runner.invoke(app, ["campaign", str(tiny), "--flight", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "flight 2: rows written to" in res.output
    d = pq.read_table(out / "flights.parquet").to_pydict()
    assert d["flight"] == [2] and d["controller"] == ["chadc"] and d["status"] == ["completed"]
    assert 0.9 <= d["vary.plant.mass"][0] <= 1.1  # the draw: a scale of the base mass
    assert not (out / "summary.json").exists()
    res = runner.invoke(app, ["campaign", str(tiny), "--flight", "3", "--out", str(out)])
    assert res.exit_code == 2 and "--flight 3: expected 0 <= K < 3" in res.output


def test_campaign_flight_k_refuses_a_whole_campaigns_folder(tiny, tmp_path):
    (tmp_path / MANIFEST).write_text("{}")
    res = runner.invoke(app, ["campaign", str(tiny), "--flight", "0", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "holds a whole campaign; give --flight another --out" in res.output


def test_campaign_with_lost_workers_exits_1(tiny, tmp_path, monkeypatch):
    def lost(plan, out, **kw):
        return CampaignOutcome(Path(out), plan.flights, 1, 0, 2, 0.1, lost=[1, 2],
                               lost_message="worker killed")  # fmt: skip

    monkeypatch.setattr(campaign_pkg, "run_campaign", lost)
    res = runner.invoke(app, ["campaign", str(tiny), "--out", str(tmp_path / "c")])
    assert res.exit_code == 1
    assert "2 flights lost with their workers (worker killed)" in res.output
    assert "run again with --resume" in res.output
    assert not (tmp_path / "c" / "summary.json").exists()


def test_interrupted_campaign_exits_130_and_says_resume(tiny, tmp_path, monkeypatch):
    def interrupted(plan, out, **kw):
        kw["progress"](1, plan.flights)
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign_pkg, "run_campaign", interrupted)
    res = runner.invoke(app, ["campaign", str(tiny), "--out", str(tmp_path / "c")])
    assert res.exit_code == 130
    assert "interrupted" in res.output and "--resume" in res.output
