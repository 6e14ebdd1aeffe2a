"""The benchmarks run (quick mode) and every QP backend returns the same plan. No timings here."""

import json

import pytest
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
    paths = res["replan_paths_us"]
    assert paths["in_loop"]["n"] > 0 and paths["controller_update"]["n"] > 0
    assert paths["controller_over_loop"] == pytest.approx(
        paths["controller_update"]["median"] / paths["in_loop"]["median"]
    )


def test_the_daqp_replan_splits_into_daqps_own_solve_and_the_rest():
    from cadc.outer.daqp_c import c_interface_available

    if not c_interface_available():
        pytest.skip("DAQP's C interface is not in use: no fused re-plan to split")
    stats, _ = bench_backends(load_scenario("paper-step20"), repeats=10)
    daqp = stats["daqp"]
    own, rest = daqp["daqp_solve"], daqp["overhead"]
    assert own["n"] == rest["n"] == daqp["n"]
    assert 0.0 < own["median"] < daqp["median"]  # DAQP's clock inside the re-plan's
    assert 0.0 < rest["median"] < daqp["median"]
    assert "daqp_solve" not in stats.get("daqp_python", {})  # off the fused path: not read


def test_compare_reads_the_medians_and_ratios_of_a_bench_document():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "compare.py"
    spec = importlib.util.spec_from_file_location("compare", path)
    assert spec is not None and spec.loader is not None
    compare = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(compare)
    doc = {
        "machine": {"cores": 2},
        "quick": True,
        "inner_step_us": {"median": 0.9, "p99": 2.0, "n": 300, "python": {"median": 30.0}},
        "ratios": {"qpoases_over_daqp": 17.0},
        "closed_loop_realtime_factor": 700.0,
    }
    assert compare.leaves(doc) == {
        "inner_step_us.median": 0.9,
        "inner_step_us.python.median": 30.0,
        "ratios.qpoases_over_daqp": 17.0,
        "closed_loop_realtime_factor": 700.0,
    }


def test_cli_bench_writes_json(tmp_path):
    path = tmp_path / "bench.json"
    res = CliRunner().invoke(app, ["bench", "--quick", "--json", str(path)])
    assert res.exit_code == 0, res.output
    assert "daqp" in json.loads(path.read_text())["mpc_replan_us"]
