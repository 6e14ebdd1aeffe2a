"""The command line (docs/reference/cli.md): outputs, exit codes, one-line errors, nothing
half-written."""

import json
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

import cadc
from cadc.cli import app
from cadc.sim.result import log_columns

runner = CliRunner()


def _cadc(*args):
    return subprocess.run(
        [sys.executable, "-c", "from cadc.cli import main; main()", *args],
        capture_output=True,
        text=True,
        check=False,
    )


def test_version_and_help():
    assert runner.invoke(app, ["--version"]).output.strip() == f"cadc {cadc.__version__}"
    for cmd in ([], ["run"], ["reproduce"], ["synth"], ["scenarios"]):
        res = runner.invoke(app, [*cmd, "--help"])
        assert res.exit_code == 0, cmd


def test_scenarios_lists_the_builtins():
    res = runner.invoke(app, ["scenarios"])
    scenarios, campaigns, sets = res.output.split("\n\n")
    assert campaigns.startswith("campaigns:\n") and sets.startswith("sets:\n")
    assert [line.split()[0] for line in sets.splitlines()[1:]] == ["training", "validation"]
    assert {"robustness-square", "train-turn", "validation-hop"} <= {
        line.split()[0] for line in campaigns.splitlines()[1:]
    }
    names = [line.split()[0] for line in scenarios.strip().splitlines()]
    assert names == [
        "crane-gusts",
        "crane-transfer",
        "gusty-hover",
        "paper-square",
        "paper-step20",
        "paper-step25",
        "smooth-step20",
        "smooth-step25",
        "windy-square",
    ]


@pytest.mark.slow
def test_run_writes_metrics_log_and_figures(tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", "paper-step20", "--out", str(out), "--log", "csv"])
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "paper-step20" and metrics["status"] == "completed"
    header = (out / "log.csv").read_text().splitlines()[0].split(",")
    assert header == log_columns()
    log = np.loadtxt(out / "log.csv", delimiter=",", skiprows=1)
    assert log.shape == (15000, len(header))
    assert {p.name for p in out.glob("*.png")} >= {"pitch.png", "position.png", "inputs.png"}


_REF = '[reference]\nkind = "step"\n'
_HEAD = 'name = "b"\nduration = 1.0\n'
BAD = {
    "unknown-key": (_HEAD + "speed = 3\n" + _REF + "position = [1, 0, 0]\n", "speed"),
    "two-vector": (_HEAD + _REF + "position = [1, 0]\n", "reference.position"),
    "negative-duration": (
        'name = "b"\nduration = -1.0\n' + _REF + "position = [1, 0, 0]\n",
        "duration",
    ),
    "negative-mass": (
        _HEAD + "[vehicle]\nmass = -1\n" + _REF + "position = [1, 0, 0]\n",
        "vehicle.mass",
    ),
    "nan": (_HEAD + _REF + "position = [nan, 0, 0]\n", "reference.position"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_exits_2_with_one_line_and_writes_nothing(tmp_path, case):
    text, culprit = BAD[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    out = tmp_path / "never"
    res = _cadc("run", str(path), "--out", str(out))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert culprit in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not out.exists()


def test_missing_file_and_bad_option(tmp_path):
    res = _cadc("run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "no scenario" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()
    res = _cadc("run", "paper-step20", "--controller", "pid")
    assert res.returncode == 2 and "Traceback" not in res.stderr


def test_error_text_is_printed_as_is(tmp_path):
    # square brackets in a message are text, not console markup: the hint must survive
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "s"\nduration = 1.0\n[reference]\nkind = "step"\nposition = [1.0, 0.0, 0.0]\n'
        '[mpc]\nsolver = "nosuchsolver"\n'
    )
    res = _cadc("run", str(path), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "pip install 'cadc[solvers]'" in res.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_run_time_failure_exits_1_after_writing(tmp_path):
    path = tmp_path / "weak.toml"
    path.write_text(
        'name = "weak"\nduration = 6.0\n[plant]\nmax_rotor_speed = 300.0\n'
        '[reference]\nkind = "step"\nposition = [0, 0, 0]\n'
    )
    out = tmp_path / "o"
    res = _cadc("run", str(path), "--out", str(out), "--no-figures")
    assert res.returncode == 1, res.stderr
    # rotors too weak to hover: the run says so (issue 14), not just "diverged"
    assert "beyond authority" in res.stderr and "Traceback" not in res.stderr
    assert json.loads((out / "metrics.json").read_text())["status"] == "beyond_authority"


def test_synth_prints_and_writes_gains(tmp_path):
    path = tmp_path / "gains.toml"
    res = runner.invoke(app, ["synth", "--mass", "1.0", "--out", str(path)])
    assert res.exit_code == 0, res.output
    assert "H" in res.output and "pole" in res.output.lower()
    from cadc.inner.synthesis import load_gains

    g = load_gains(path)
    assert g.K.shape == (4, 12)
    res = _cadc("synth", "--gamma", "-1")
    assert res.returncode == 2 and "gamma" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow
def test_reproduce_writes_the_figures_and_summary(tmp_path):
    out = tmp_path / "r"
    res = runner.invoke(app, ["reproduce", "--out", str(out), "--report"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    keys = {"step20", "step25", "smooth-step20", "smooth-step25", "square-chadc", "square-hinf"}
    keys |= {"square-chadc-cadc", "square-hinf-cadc"}  # cadc's own designs (issue 13)
    assert keys <= set(summary)
    for n in range(3, 11):
        assert (out / f"fig{n:02d}.png").stat().st_size > 10_000
    assert (out / "fig11.png").exists()  # the observer figure
    page = (out / "report.html").read_text()
    assert page.count('src="data:image/png;base64,') == 12 and "square-hinf" in page
    assert (out / "pareto.png").stat().st_size > 10_000
