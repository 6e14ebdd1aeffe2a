"""The benchmarks run (quick mode) and every QP backend returns the same plan. No timings here."""

import json

from typer.testing import CliRunner

from cadc.bench.suite import bench_backends, run_all
from cadc.cli import app
from cadc.scenario import load_scenario


def test_backends_agree_on_the_replan_sequence():
    stats, _ = bench_backends(load_scenario("paper-step20"), repeats=1)
    assert "daqp" in stats
    for name, st in stats.items():
        assert st["max_plan_difference_m"] <= 1e-6, name


def test_quick_suite_has_the_documented_keys(tmp_path):
    res = run_all(quick=True)
    for key in ("machine", "mpc_replan_us", "mpc_replan_default_us", "inner_step_us",
                "closed_loop_realtime_factor", "scaling", "controller_update_us"):  # fmt: skip
        assert key in res
    assert {"median", "p99", "mean", "replan", "python"} <= set(res["controller_update_us"])
    assert set(res["machine"]) >= {"cpu", "cores"}
    assert {"median", "p99"} <= set(res["mpc_replan_us"]["daqp"])
    assert [row["control_points"] for row in res["scaling"]] == [10, 20, 40]
    assert "nmpc_ipopt_replan_us" in res or "nmpc_ipopt" in res["notes"]


def test_cli_bench_writes_json(tmp_path):
    path = tmp_path / "bench.json"
    res = CliRunner().invoke(app, ["bench", "--quick", "--json", str(path)])
    assert res.exit_code == 0, res.output
    assert "daqp" in json.loads(path.read_text())["mpc_replan_us"]
