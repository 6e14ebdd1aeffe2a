"""Mutation testing of cadc's maths, one module at a time, each with its own fast unit tests.

Usage (from the repository root, in an environment with ``pip install -e '.[test]'``)::

    python tools/mutation.py                 # every module in MODULES, one after the other
    python tools/mutation.py metrics bspline # some of them
    python tools/mutation.py --list          # what would run
    python tools/mutation.py --survivors metrics  # the last run's survivors, with diffs

Each module runs mutmut in its own scratch copy of the repository (``.mutation/<name>/``,
git-ignored) at the lowest CPU priority (``nice -n 19``), so runs of different modules never
share state and the working tree is never touched. The score is
``killed / (total - equivalent)``; mutants listed as equivalent in ``docs/mutation.md`` (a line
``- `mutant_name`: reason``) are taken out of the total. A timeout counts as killed (the mutant
made the tests hang), and so does a segfault (the tests crashed on it); "no tests" and
"suspicious" count as survivors.

Edit MODULES when modules move: the paths are relative to ``src/``.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: name -> (files to mutate, relative to src/; the fast unit tests that cover them; mutant-name
#: patterns to run, empty for all). mutmut names a mutant ``<module>.x_<function>__mutmut_<n>``
#: (methods: ``<module>.xǁ<Class>ǁ<method>__mutmut_<n>``); a pattern picks the pure maths out of
#: a large module whose other functions need slow tests (the LMI solves, the MPC's set-up).
MODULES: dict[str, tuple[list[str], list[str], list[str]]] = {
    "bspline": (["cadc/flat/bspline.py"], ["tests/test_bspline.py"], []),
    "flatness": (["cadc/flat/flatness.py"], ["tests/test_flatness.py"], []),
    "plan": (["cadc/flat/plan.py"], ["tests/test_plan.py"], []),
    "qp-rows": (["cadc/outer/rows.py"], ["tests/test_rows.py", "tests/test_mpc.py"], []),
    "norms": (
        ["cadc/inner/synthesis/norms.py"],
        [
            "tests/test_norms.py",
            "tests/test_synthesis.py",
            "tests/test_validation_paths.py",
            "-k",
            "hinf or feedthrough",
        ],
        [],
    ),
    "synthesis": (
        [
            "cadc/inner/synthesis/model.py",
            "cadc/inner/synthesis/gains.py",
            "cadc/inner/synthesis/lmi.py",
            "cadc/inner/synthesis/baseline.py",
            "cadc/inner/synthesis/sdp.py",
        ],
        ["tests/test_synthesis_maths.py"],
        [
            "cadc.inner.synthesis.model.*",
            "cadc.inner.synthesis.gains.*",
            "cadc.inner.synthesis.lmi.x_chadc_lmi__mutmut_*",
            "cadc.inner.synthesis.sdp.x_linear_chadc_lmi__mutmut_*",
            "cadc.inner.synthesis.sdp.x_region_lmis__mutmut_*",
            "cadc.inner.synthesis.sdp.x_effort_lmi__mutmut_*",
            "cadc.inner.synthesis.sdp.x_solve_sdp__mutmut_*",
            "cadc.inner.synthesis.sdp.x_other_solver__mutmut_*",
            "cadc.inner.synthesis.lmi.x__observer_text__mutmut_*",
            "cadc.inner.synthesis.lmi.x__check_chadc__mutmut_*",
            "cadc.inner.synthesis.lmi.x_synthesize_chadc__mutmut_*",
            "cadc.inner.synthesis.baseline.x_synthesize_integral_hinf__mutmut_*",
            "cadc.inner.synthesis.baseline.x__with_source__mutmut_*",
        ],
    ),
    "models": (
        ["cadc/models/*.py"],
        ["tests/test_models.py", "tests/test_wind.py", "tests/test_plant_blocks.py"],
        [],
    ),
    "metrics": (["cadc/sim/metrics.py"], ["tests/test_metrics.py"], []),
    "outer": (
        [
            "cadc/outer/build.py",
            "cadc/outer/spline.py",
            "cadc/outer/recovery.py",
            "cadc/outer/qp.py",
        ],
        [
            "tests/test_outer_qp.py",
            "tests/test_rows.py",
            "tests/test_mpc.py",
            "tests/test_feasibility.py",
            "tests/test_qp_backends.py",
            "-m",
            "not slow",
            "-k",
            "not injected_qp_failures",
        ],
        [
            "cadc.outer.build.*",
            "cadc.outer.spline.*",
            "cadc.outer.recovery.*",
            "cadc.outer.qp.xǁQpsolversBackendǁsolve__mutmut_*",
        ],
    ),
    # the wiring: what connects the maths (campaigns, the design search, the flight's world,
    # the embeddable controller, the log files, the run's outputs)
    "campaign-summary": (
        ["cadc/campaign/summary.py"],
        ["tests/test_campaign_rules.py", "tests/test_campaign_files.py"],
        [],
    ),
    "campaign-spec": (
        ["cadc/campaign/spec.py"],
        ["tests/test_campaign_rules.py", "tests/test_campaign_files.py"],
        [],
    ),
    # (the runner with fakes for the flights, the gains and Dask's distributed;
    # tests/test_campaign.py flies real campaigns, too slowly for mutmut)
    "campaign-run": (
        ["cadc/campaign/run.py", "cadc/campaign/flight.py"],
        ["tests/test_campaign_wiring.py"],
        [],
    ),
    # the design search (Optuna) and where its tasks run, with the tests that neither fly nor
    # solve LMIs; its commands, flights and spaces, the budgets (their tests fly hovers) and the
    # contest apart
    "tune": (
        ["cadc/tune/search.py", "cadc/tune/pool.py"],
        [
            "tests/test_tune_wiring.py",
            "tests/test_tune_search.py",
            "tests/test_tune_parallel.py",
            "tests/test_tune_budgets.py",
            "-m",
            "not slow",
            "-k",
            "not noise_budget and not budgets_by_hand and not se3_gain_budget",
        ],
        [],
    ),
    # (the same tests, and those of tests/test_tune.py that neither fly nor measure a budget:
    # its `cadc tune` refusals and shipped designs; its budget tests compile the engine)
    "tune-command": (
        ["cadc/tune/command.py", "cadc/tune/flights.py", "cadc/tune/space.py"],
        [
            "tests/test_tune_wiring.py",
            "tests/test_tune_search.py",
            "tests/test_tune_budgets.py",
            "tests/test_tune.py",
            "tests/test_tune_command.py",
            "-m",
            "not slow",
            "-k",
            "not noise_budget and not budgets_by_hand and not se3_gain_budget"
            " and not shipped_chadc_passes_no_more_sensor_noise",
        ],
        [],
    ),
    "tune-budgets": (
        ["cadc/tune/budgets.py"],
        ["tests/test_tune_budgets.py", "tests/test_tune.py", "-m", "not slow"],
        [],
    ),
    "tune-contest": (["cadc/tune/contest.py"], ["tests/test_contest_wiring.py"], []),
    "setup": (
        ["cadc/sim/setup.py"],
        # (not the test that runs the CLI in a fresh process: it imports the installed cadc)
        [
            "tests/test_world_wiring.py",
            "tests/test_campaign_rules.py",
            "tests/test_world.py",
            "-k",
            "not fresh_process",
        ],
        [
            "cadc.sim.setup.x_build_plant__mutmut_*",
            "cadc.sim.setup.x_disturbance_event_times__mutmut_*",
            "cadc.sim.setup.x_build_world__mutmut_*",
            "cadc.sim.setup.x_empty_world__mutmut_*",
            "cadc.sim.setup.x_hover_rotor_speeds__mutmut_*",
        ],
    ),
    # the verdict's half of setup.py: the required rotor thrusts and the divergence verdict
    # (their compiled rows, required_row_nb, are checked against them in the tests)
    "setup-verdict": (
        ["cadc/sim/setup.py"],
        ["tests/test_verdicts.py"],
        [
            "cadc.sim.setup.xǁPlanHistoryǁ*",
            "cadc.sim.setup.x_required_rotor_thrusts__mutmut_*",
            "cadc.sim.setup.x__rotor_range__mutmut_*",
            "cadc.sim.setup.x__checked__mutmut_*",
            "cadc.sim.setup.x__bounds__mutmut_*",
            "cadc.sim.setup.x__required_compiled__mutmut_*",
            "cadc.sim.setup.x_divergence_verdict__mutmut_*",
        ],
    ),
    # (not the flights against simulate() of tests/test_controller.py: on a cold numba cache
    # they take minutes; tests/test_controller_wiring.py checks every command against the
    # blocks stepped by hand)
    "controller": (
        ["cadc/controller.py"],
        [
            "tests/test_controller_wiring.py",
            "tests/test_controller.py",
            "-m",
            "not slow",
            "-k",
            "not flight_equals_simulate and not simulators_measurements",
        ],
        [],
    ),
    "logfile": (
        ["cadc/sim/logfile.py"],
        # made-up logs and a stream driven by hand: the flights of tests/test_log_stream.py
        # block in close() on a mutant that leaves the writer waiting, until mutmut's
        # wall-clock limit (15 times the tests' time); tests/test_outputs.py draws figures
        ["tests/test_logfile.py"],
        [],
    ),
    # (the wiring with a spy for the figures; tests/test_outputs.py draws them, too slowly)
    "outputs": (["cadc/report/outputs.py"], ["tests/test_outputs_wiring.py"], []),
    # the crane's scenario files, its flight's wiring and outputs, and the dispatch of
    # scenario.py by `system`; not the figure (plot_crane: its colours, labels and layout are
    # drawn, not computed; its numbers are the metrics' and the run's arrays), nor the tests
    # that fly `cadc run` (seconds each; the wiring's tests fake the flight or the figure)
    "crane-scenario": (
        [
            "cadc/crane_scenario.py",
            "cadc/sim/crane.py",
            "cadc/report/crane.py",
            "cadc/scenario.py",
        ],
        ["tests/test_crane_scenario.py", "-k", "not cadc_run"],
        [
            "cadc.crane_scenario.*",
            "cadc.sim.crane.*",
            "cadc.report.crane.x_crane_log_columns__mutmut_*",
            "cadc.report.crane.x__table__mutmut_*",
            "cadc.report.crane.x_write_crane_outputs__mutmut_*",
            "cadc.scenario.x__read_raw__mutmut_*",
            "cadc.scenario.x_load_scenario__mutmut_*",
            "cadc.scenario.x__quadrotor__mutmut_*",
            "cadc.scenario.x_load_any_scenario__mutmut_*",
        ],
    ),
}

#: a segfault is the tests crashing on the mutant (a compiled kernel reading a buffer the mutant
#: sized wrongly): caught, as a timeout is
KILLED = {"killed", "timeout", "caught by type check", "segfault"}
EQUIVALENT_LINE = re.compile(r"^\s*[-*]\s*`([^`]+)`\s*:")


def equivalents() -> set[str]:
    """Mutant names declared equivalent in docs/mutation.md."""
    doc = ROOT / "docs" / "mutation.md"
    if not doc.exists():
        return set()
    names = set()
    for line in doc.read_text(encoding="utf-8").splitlines():
        m = EQUIVALENT_LINE.match(line)
        if m:
            names.add(m.group(1))
    return names


def scratch(name: str) -> Path:
    return ROOT / ".mutation" / name


def prepare(name: str, files: list[str], tests: list[str]) -> Path:
    work = scratch(name)
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    shutil.copytree(ROOT / "src", work / "src", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "tests", work / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    config = f"""
        [tool.pytest.ini_options]
        testpaths = ["tests"]
        markers = ["slow: closed-loop runs that take more than a few seconds"]

        [tool.mutmut]
        source_paths = ["src"]
        only_mutate = {json.dumps(["src/" + f for f in files])}
        pytest_add_cli_args = ["-q", "-p", "no:cacheprovider", "-p", "no:cov"]
        pytest_add_cli_args_test_selection = {json.dumps(tests)}
    """
    (work / "pyproject.toml").write_text(textwrap.dedent(config), encoding="utf-8")
    return work


def results(work: Path, patterns: list[str]) -> dict[str, str]:
    out = subprocess.run(
        ["mutmut", "results", "--all", "true"], cwd=work, capture_output=True, text=True
    ).stdout
    status = {}
    for line in out.splitlines():
        if ":" in line:
            mutant, _, st = line.strip().rpartition(":")
            mutant = mutant.strip()
            if not patterns or any(fnmatch.fnmatchcase(mutant, p) for p in patterns):
                status[mutant] = st.strip()
    return status


def summarise(name: str, status: dict[str, str], equiv: set[str]) -> dict[str, object]:
    total = len(status)
    killed = sum(1 for s in status.values() if s in KILLED)
    eq = sorted(m for m, s in status.items() if m in equiv and s not in KILLED)
    survivors = sorted(m for m, s in status.items() if s not in KILLED and m not in equiv)
    denom = total - len(eq)
    return {
        "module": name,
        "total": total,
        "killed": killed,
        "equivalent": len(eq),
        "survived": len(survivors),
        "score": killed / denom if denom else None,
        "survivors": survivors,
    }


def run(name: str, max_children: int) -> dict[str, object]:
    files, tests, patterns = MODULES[name]
    missing = [f for f in files if not list((ROOT / "src").glob(f))]
    missing += [t for t in tests if t.startswith("tests/") and not (ROOT / t).exists()]
    if missing:
        raise SystemExit(f"{name}: no such file(s) {missing}; edit MODULES in {__file__}")
    work = prepare(name, files, tests)
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONDONTWRITEBYTECODE": "1"}
    env["CADC_HYPOTHESIS_PROFILE"] = "mutation"
    cmd = ["nice", "-n", "19", "mutmut", "run", "--max-children", str(max_children), *patterns]
    print(f"== {name}: {' '.join(cmd)} in {work}", flush=True)
    # its own session, so its own scheduler autogroup: on Linux with autogroups, nice orders
    # processes only within a group, so the group itself is niced too (where the kernel allows)
    child = subprocess.Popen(cmd, cwd=work, env=env, start_new_session=True)
    with contextlib.suppress(OSError):
        Path(f"/proc/{child.pid}/autogroup").write_text("19\n", encoding="ascii")
    child.wait()
    summary = summarise(name, results(work, patterns), equivalents())
    (work / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def show_survivors(name: str) -> None:
    work = scratch(name)
    summary = json.loads((work / "summary.json").read_text(encoding="utf-8"))
    for mutant in summary["survivors"]:
        subprocess.run(["mutmut", "show", mutant], cwd=work, check=False)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("modules", nargs="*", help=f"some of {', '.join(MODULES)} (default: all)")
    ap.add_argument("--list", action="store_true", help="print the modules and their tests")
    ap.add_argument("--survivors", action="store_true", help="show the last run's survivors")
    ap.add_argument("--max-children", type=int, default=1, help="parallel test processes")
    args = ap.parse_args(argv)
    names = args.modules or list(MODULES)
    unknown = [n for n in names if n not in MODULES]
    if unknown:
        ap.error(f"unknown module(s) {unknown}; choose from {list(MODULES)}")
    if args.list:
        for n in names:
            files, tests, patterns = MODULES[n]
            only = f"  (only {' '.join(patterns)})" if patterns else ""
            print(f"{n:10s} {' '.join(files)}  <-  {' '.join(tests)}{only}")
        return 0
    if args.survivors:
        for n in names:
            show_survivors(n)
        return 0
    rows = [run(n, args.max_children) for n in names]
    print(f"\n{'module':10s} {'total':>6s} {'killed':>6s} {'equiv':>6s} {'surv':>6s} score")
    for r in rows:
        score = "n/a" if r["score"] is None else f"{100 * float(r['score']):.1f} %"  # type: ignore[arg-type]
        print(
            f"{r['module']!s:10s} {r['total']:>6} {r['killed']:>6} {r['equivalent']:>6} "
            f"{r['survived']:>6} {score}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
