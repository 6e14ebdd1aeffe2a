"""What a long flight's outputs cost, against the flight itself (issue 16).

A circle flown for 600 s (1 kHz, defaults otherwise: 600 000 inner steps). In one process: the
flight is simulated (after a 1 s flight that loads the compiled kernels), then the outputs that
``cadc run`` writes by default (metrics.json, log.parquet, the PNG figures) are written as it
writes them (:func:`cadc.report.outputs.write_run_outputs`: the log in a second thread while the
figures are drawn) and timed, wall and CPU (this process's, all threads), then each of them
again alone, then the opt-in ones (log.csv, report.html, flight.mp4) one by one. The imports of
the output libraries (pyarrow, matplotlib) are timed apart, as the flight's are not counted.
Memory: the log's arrays in memory (all its columns; and the distinct bytes, where a column
shares another's array), the process's peak resident set, and the peak of what the writers
allocated (tracemalloc for Python and numpy, Arrow's pool for Parquet). Last, ``cadc run``
itself in a child process, end to end, with the child's peak resident set. Every size is in
MB of 10^6 bytes (resident sets too).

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
    return resource.getrusage(who).ru_maxrss * 1024 / 1e6  # Linux: kB


def _timed(fn, *args, **kw) -> float:
    start = time.perf_counter()
    fn(*args, **kw)
    return time.perf_counter() - start


def _timed_cpu(fn, *args, **kw) -> tuple[float, float]:
    """(wall, CPU of this process, all its threads) [s] of one call."""
    start, cpu = time.perf_counter(), time.process_time()
    fn(*args, **kw)
    return time.perf_counter() - start, time.process_time() - cpu


def _distinct_mb(arrays) -> float:
    """MB the arrays hold, each memory block counted once (a view of another counts nothing)."""
    seen: dict[int, int] = {}
    for a in arrays:
        base = a
        while isinstance(base.base, type(a)):
            base = base.base
        seen[id(base)] = base.nbytes
    return sum(seen.values()) / 1e6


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
    from cadc.scenario import Scenario

    header(f"outputs of a {args.seconds:g} s circle")
    text = CIRCLE.format(seconds=args.seconds)
    sc = Scenario.validate_raw(tomllib.loads(text))
    warm = Scenario.validate_raw(tomllib.loads(CIRCLE.format(seconds=1.0)))
    cadc.simulate(warm)
    rss_before = _maxrss_mb()

    start, cpu = time.perf_counter(), time.process_time()
    r = cadc.simulate(sc)
    t_sim, cpu_sim = time.perf_counter() - start, time.process_time() - cpu
    log_mb = sum(b.nbytes for b in r.log_blocks()) / 1e6
    rss_sim = _maxrss_mb()

    start = time.perf_counter()
    import pyarrow.parquet  # noqa: F401

    from cadc.report.outputs import FIGURE_SAMPLES, write_run_outputs
    from cadc.report.plots import run_figures

    t_imports = time.perf_counter() - start  # what `cadc run` imports for its default outputs

    res: dict[str, object] = {
        "scenario": sc.name, "steps": len(r.t), "status": r.status.value,
        "simulate_s": t_sim, "simulate_cpu_s": cpu_sim, "log_in_memory_mb": log_mb,
        "log_distinct_mb": _distinct_mb(r.log_blocks()),
        "output_library_imports_s": t_imports,
    }  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        # as `cadc run` writes them: metrics.json, log.parquet in a second thread, the figures
        both = out / "default"
        both.mkdir()
        t_default, cpu_default = _timed_cpu(
            write_run_outputs, r, both, log="parquet", bound_deg=sc.mpc.max_tilt_deg
        )
        rss_default = _maxrss_mb()
        res["default_outputs_total_s"] = t_default
        res["default_outputs_cpu_s"] = cpu_default
        res["outputs_over_simulate"] = t_default / t_sim
        res["outputs_over_simulate_cpu"] = cpu_default / cpu_sim
        # each alone, one after the other
        default = {
            "metrics.json": _timed(r.write_metrics, out / "metrics.json"),
            "log.parquet": _timed(r.write_log, out / "log.parquet"),
            # figures as `cadc run` draws them: at most FIGURE_SAMPLES samples per line (views)
            "figures": _timed(run_figures, r.decimated(max(1, len(r.t) // FIGURE_SAMPLES)), out,
                              sc.mpc.max_tilt_deg),
        }  # fmt: skip
        res["default_outputs_alone_s"] = default
        res["default_outputs_alone_sum_s"] = sum(default.values())
        res["log_parquet_over_simulate"] = default["log.parquet"] / t_sim
        res["parquet_mb_on_disk"] = (out / "log.parquet").stat().st_size / 1e6
        res["figures_kb_on_disk"] = sum(p.stat().st_size for p in out.glob("*.png")) / 1e3
        if not args.skip_optin:
            from cadc.report.animate import write_animation
            from cadc.report.html import scenario_to_toml, write_flight_report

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
            "peak_rss_mb": int(hwm[0]) * 1024 / 1e6 if hwm else None,
            "peak_rss_over_log": int(hwm[0]) * 1024 / 1e6 / log_mb if hwm else None,
            "simulate_s": json.loads(metrics.read_text())["wall_time_s"]
            if proc.returncode == 0
            else None,
        }
    dump(res)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
