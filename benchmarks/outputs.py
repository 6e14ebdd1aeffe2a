"""What a long flight's outputs cost, against the flight itself (issue 16).

A circle flown for 600 s (1 kHz, defaults otherwise: 600 000 inner steps). In one process: the
flight is simulated (after a 1 s flight that loads the compiled kernels), then the outputs that
``cadc run`` writes by default (metrics.json, log.parquet, the PNG figures) are written and timed,
then the opt-in ones (log.csv, report.html, flight.mp4) one by one. Memory: the log's arrays in
memory, the process's peak resident set, and the peak of what the writers allocated (tracemalloc
for Python and numpy, Arrow's pool for Parquet). Last, ``cadc run`` itself in a child process,
end to end, with the child's peak resident set.

    python benchmarks/outputs.py [--seconds 600] [--json FILE] [--skip-optin]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from _common import dump, header

CIRCLE = """
name = "circle-{seconds:g}s"
description = "benchmark: a 10 m circle at 5 m up, 20 s a turn, {seconds:g} s"
duration = {seconds}
[initial]
position = [10.0, 0.0, -5.0]
[reference]
kind = "circle"
center = [0.0, 0.0, -5.0]
radius = 10.0
period = 20.0
"""


def _maxrss_mb(who: int = resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0  # Linux: kB


def _timed(fn, *args, **kw) -> float:
    start = time.perf_counter()
    fn(*args, **kw)
    return time.perf_counter() - start


def _peak_alloc_mb(fn, *args, **kw) -> float:
    """Peak bytes one call allocated [MB]: tracemalloc (Python, numpy) + Arrow's pool."""
    import pyarrow as pa

    pool = pa.default_memory_pool()
    arrow0 = pool.bytes_allocated()
    tracemalloc.start()
    fn(*args, **kw)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return (peak + max(0, pool.max_memory() - arrow0)) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="flight length [s]")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--skip-optin", action="store_true", help="only the default outputs")
    args = ap.parse_args()

    import tomllib

    import cadc
    from cadc.report.animate import write_animation
    from cadc.report.html import scenario_to_toml, write_flight_report
    from cadc.report.plots import run_figures
    from cadc.scenario import Scenario

    header(f"outputs of a {args.seconds:g} s circle")
    text = CIRCLE.format(seconds=args.seconds)
    sc = Scenario.validate_raw(tomllib.loads(text))
    warm = Scenario.validate_raw(tomllib.loads(CIRCLE.format(seconds=1.0)))
    cadc.simulate(warm)
    rss_before = _maxrss_mb()

    start = time.perf_counter()
    r = cadc.simulate(sc)
    t_sim = time.perf_counter() - start
    log_mb = sum(b.nbytes for b in r.log_blocks()) / 1e6
    rss_sim = _maxrss_mb()

    res: dict[str, object] = {
        "scenario": sc.name, "steps": len(r.t), "status": r.status.value,
        "simulate_s": t_sim, "log_in_memory_mb": log_mb,
    }  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        default = {
            "metrics.json": _timed(r.write_metrics, out / "metrics.json"),
            "log.parquet": _timed(r.write_log, out / "log.parquet"),
            # figures as `cadc run` draws them: at most ~20000 samples per line (views)
            "figures": _timed(run_figures, r.decimated(max(1, len(r.t) // 20000)), out,
                              sc.mpc.max_tilt_deg),
        }  # fmt: skip
        t_default = sum(default.values())
        res["default_outputs_s"] = default
        res["default_outputs_total_s"] = t_default
        res["outputs_over_simulate"] = t_default / t_sim
        res["log_parquet_over_simulate"] = default["log.parquet"] / t_sim
        res["parquet_mb_on_disk"] = (out / "log.parquet").stat().st_size / 1e6
        rss_default = _maxrss_mb()
        if not args.skip_optin:
            res["optin_outputs_s"] = {
                "log.csv": _timed(r.write_log, out / "log.csv"),
                "report.html": _timed(write_flight_report, r, out / "report.html",
                                      scenario_to_toml(sc), sc.mpc.max_tilt_deg),
                "flight.mp4 (20 s, 20 fps)": _timed(write_animation, r, out / "flight.mp4"),
            }  # fmt: skip
            res["csv_mb_on_disk"] = (out / "log.csv").stat().st_size / 1e6
            res["report_mb_on_disk"] = (out / "report.html").stat().st_size / 1e6
        # what the log writers allocate on top of the flight (a second, traced pass)
        res["writer_peak_alloc_mb"] = {
            "log.parquet": _peak_alloc_mb(r.write_log, out / "log2.parquet"),
            "log.csv": _peak_alloc_mb(r.write_log, out / "log2.csv"),
        }
        res["memory_mb"] = {
            "rss_after_imports_and_warmup": rss_before,
            "rss_peak_after_simulate": rss_sim,
            "rss_peak_after_default_outputs": rss_default,
            "rss_peak_total": _maxrss_mb(),
        }
        res["rss_peak_over_log"] = rss_default / log_mb
        res["rss_growth_over_log"] = (rss_default - rss_before) / log_mb

        toml = out / "circle.toml"
        toml.write_text(text)
        start = time.perf_counter()
        # the child reports its own peak (VmHWM): RUSAGE_CHILDREN would count this process's
        # pages, which a forked child starts with
        child = (
            "import atexit, sys\n"
            "def hwm():\n"
            "    for line in open('/proc/self/status'):\n"
            "        if line.startswith('VmHWM'):\n"
            "            sys.stderr.write('\\nVmHWM_kB ' + line.split()[1] + '\\n')\n"
            "atexit.register(hwm)\n"
            "from cadc.cli import main\n"
            "main()\n"
        )
        proc = subprocess.run(
            [sys.executable, "-c", child, "run", str(toml), "--out", str(out / "cli")],
            capture_output=True, text=True, check=False, env={**os.environ, "MPLBACKEND": "Agg"},
        )  # fmt: skip
        wall = time.perf_counter() - start
        hwm = [ln.split()[1] for ln in proc.stderr.splitlines() if ln.startswith("VmHWM_kB")]
        metrics = out / "cli" / "metrics.json"
        res["cadc_run_end_to_end"] = {
            "s": wall,
            "exit": proc.returncode,
            "peak_rss_mb": int(hwm[0]) / 1024 if hwm else None,
            "simulate_s": json.loads(metrics.read_text())["wall_time_s"]
            if proc.returncode == 0
            else None,
        }
    dump(res)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
