"""Command-line paths: options of ``run``, output-folder errors, ``reproduce`` exiting 1."""

from __future__ import annotations

import importlib
import json

import pytest
import tomli_w
from typer.testing import CliRunner

from cadc import load_scenario
from cadc.cli import app
from cadc.scenario import Scenario
from cadc.sim import simulate

runner = CliRunner()


def _short(tmp_path, name="paper-square", duration=0.5, **changes):
    raw = load_scenario(name).model_dump(mode="json", exclude_none=True)
    raw["duration"] = duration
    raw.update(changes)
    path = tmp_path / f"{name}-short.toml"
    with path.open("wb") as f:
        tomli_w.dump(raw, f)
    return path


def test_run_hinf_integral_without_csv_and_figures(tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(
        app,
        ["run", str(_short(tmp_path)), "--controller", "hinf-integral", "--no-csv",
         "--no-figures", "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == "hinf-integral" and m["status"] == "completed"
    assert m["engine"] == "compiled"
    assert "(hinf-integral): completed" in res.output


def test_run_with_the_python_engine(tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(
        app,
        ["run", str(_short(tmp_path, duration=0.1)), "--engine", "python", "--no-figures",
         "--log", "csv", "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["engine"] in ("python", "numpy") and m["controller"] == "chadc"  # an alias
    assert (out / "log.csv").read_text().count("\n") == 1 + 100


def test_out_is_a_file(tmp_path):
    target = tmp_path / "taken"
    target.write_text("mine")
    res = runner.invoke(app, ["run", str(_short(tmp_path, duration=0.1)), "--no-figures",
                              "--out", str(target)])  # fmt: skip
    assert res.exit_code == 2
    assert "exists and is not a folder" in res.output and "Traceback" not in res.output
    assert target.read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".taken")] == []


def test_out_holds_a_folder_where_a_file_goes(tmp_path):
    out = tmp_path / "o"
    (out / "metrics.json").mkdir(parents=True)
    res = runner.invoke(app, ["run", str(_short(tmp_path, duration=0.1)), "--no-figures",
                              "--out", str(out)])  # fmt: skip
    assert res.exit_code == 2
    assert "metrics.json is a folder there; remove it" in res.output
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]  # nothing else moved in
    assert not any(p.name.startswith(".o-") for p in tmp_path.iterdir())  # staging removed


def test_out_cannot_be_created(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = runner.invoke(app, ["run", str(_short(tmp_path, duration=0.1)), "--no-figures",
                              "--out", str(blocker / "sub")])  # fmt: skip
    assert res.exit_code == 2 and "Traceback" not in res.output


def test_diverged_run_exits_1_after_writing(tmp_path):
    plant = load_scenario("paper-step20").plant.model_dump(mode="json", exclude_none=True)
    plant["max_rotor_speed"] = 300.0  # cannot hover
    path = _short(tmp_path, "paper-step20", duration=3.0, plant=plant)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(path), "--no-figures", "--out", str(out)])
    assert res.exit_code == 1
    # rotors too weak to hover: said plainly (issue 14), not just "diverged"
    assert "beyond authority" in res.output
    assert json.loads((out / "metrics.json").read_text())["status"] == "beyond_authority"


@pytest.mark.slow
def test_reproduce_exits_1_when_a_run_does_not_complete(tmp_path, monkeypatch):
    reproduce = None
    for name in ("cadc.reproduce", "cadc.report.reproduce"):
        try:
            reproduce = importlib.import_module(name)
            break
        except ImportError:
            continue
    assert reproduce is not None

    def short_studies(on_run=None, engine="compiled"):
        out = {}
        for key, (name, controller) in reproduce.RUNS.items():
            raw = load_scenario(name).model_dump()
            raw["duration"] = 0.3
            if key == "square-hinf":
                raw["duration"] = 3.0
                raw["plant"]["max_rotor_speed"] = 300.0  # this one does not complete
            out[key] = simulate(Scenario.model_validate(raw), controller=controller)
            if on_run is not None:
                on_run(key, 1.0)
        return out

    monkeypatch.setattr(reproduce, "run_studies", short_studies)
    out = tmp_path / "r"
    res = runner.invoke(app, ["reproduce", "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert "runs that did not complete: square-hinf" in res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["square-hinf"]["status"] == "beyond_authority"  # rotors too weak
    assert summary["step20"]["status"] == "completed"
    assert len(list(out.glob("fig*.png"))) == 11


@pytest.mark.parametrize("bad", [["--engine", "fortran"], ["--controller", "pid"]])
def test_bad_choices_exit_2(tmp_path, bad):
    res = runner.invoke(app, ["run", "paper-step20", *bad, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert not (tmp_path / "o").exists()
