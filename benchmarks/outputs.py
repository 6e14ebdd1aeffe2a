"""What a long flight's outputs cost, against the flight itself (issue 16).

A circle flown for 600 s (1 kHz, defaults otherwise: 600 000 inner steps). In one process: the
flight is simulated (after a 1 s flight that loads the compiled kernels), then the outputs that
``cadc run`` writes by default (metrics.json, log.parquet, the PNG figures) are written as it
writes them (:func:`cadc.report.outputs.write_run_outputs`: the figures in a forked process
while this one writes the log, or the log in a second thread where it cannot fork) and timed,
wall and CPU (this process's, all threads, and the figure process's), then each of them again
alone, then the opt-in ones (log.csv, report.html, flight.mp4) one by one. The imports of the
output libraries (pyarrow, matplotlib) are timed apart, as the flight's are not counted.
Memory: the log's arrays in memory (all its columns; and the distinct bytes, where a column
shares another's array), the process's peak resident set plus the most its figure process held
alone (sampled; it shares the flight's pages with this one), and the peak of what the writers
allocated (tracemalloc for Python and numpy, Arrow's pool for Parquet). Last, ``cadc run``
itself in a child process, end to end, with the peak memory of it and its figure process
(:class:`_TreeSampler`). Every size is in MB of 10^6 bytes (resident sets too).

The ratio of the outputs' time to the flight's is measured again on ``--pairs`` - 1 new
flights (each flown, then its outputs written), and the median of all pairs is reported.

    python benchmarks/outputs.py [--seconds 600] [--json FILE] [--skip-optin] [--pairs 3]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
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


def _children_cpu() -> float:
    """CPU [s] of this process's children that have ended and been waited for."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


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


def _kb(path: str, keys: tuple[str, ...]) -> int:
    """Sum of the ``key: N kB`` lines of a /proc file whose key is one of ``keys`` (0: gone)."""
    try:
        with open(path) as f:
            return sum(int(ln.split()[1]) for ln in f if ln.split(":")[0] in keys)
    except (OSError, ValueError, IndexError):
        return 0


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


class _TreeSampler:
    """Samples, every 10 ms in a thread, the resident set of process ``pid`` plus the memory
    private to each of its children (smaps_rollup: the pages they alone hold; the pages they
    share with it are in its resident set already), and keeps the largest of each: the tree's
    physical memory. ``cadc run`` forks a process to draw the figures (:mod:`cadc.report.outputs`),
    which shares the flight's pages with it."""

    def __init__(self, pid: int) -> None:
        self.pid, self._tree_kb, self._private_kb = pid, 0, 0
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._done.is_set():
            rss = _kb(f"/proc/{self.pid}/status", ("VmRSS",))
            private = sum(
                _kb(f"/proc/{c}/smaps_rollup", ("Private_Clean", "Private_Dirty"))
                for c in _children(self.pid)
            )
            self._tree_kb = max(self._tree_kb, rss + private)
            self._private_kb = max(self._private_kb, private)
            self._done.wait(0.01)

    def __enter__(self) -> _TreeSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()

    @property
    def tree_mb(self) -> float:
        return self._tree_kb * 1024 / 1e6

    @property
    def children_private_mb(self) -> float:
        return self._private_kb * 1024 / 1e6


def _cadc_run(toml: Path, out: Path, log_mb: float) -> dict[str, object]:
    """``cadc run`` in a child process, end to end, with the memory of it and its children.

    The child reports its own peak (VmHWM at exit; RUSAGE_CHILDREN would count this process's
    pages, which a forked child starts with). ``cadc run`` forks a process to draw the figures
    (:mod:`cadc.report.outputs`), which shares the flight's pages with it: a thread here samples,
    every 10 ms, the resident set of ``cadc run`` plus the memory private to each of its
    children (smaps_rollup: pages they alone hold, shared pages being in the parent's set
    already), and keeps the largest sum: the physical memory of the whole tree.
    """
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
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", child, "run", str(toml), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    with _TreeSampler(proc.pid) as peak:
        _, stderr = proc.communicate()
    wall = time.perf_counter() - start
    hwm = [ln.split()[1] for ln in stderr.splitlines() if ln.startswith("VmHWM_kB")]
    hwm_mb = int(hwm[0]) * 1024 / 1e6 if hwm else None
    metrics = out / "metrics.json"
    return {
        "s": wall,
        "exit": proc.returncode,
        "peak_rss_mb": hwm_mb,
        "peak_rss_over_log": hwm_mb / log_mb if hwm_mb else None,
        "children_peak_private_mb_sampled": peak.children_private_mb,
        "tree_peak_mb_sampled": peak.tree_mb,
        # what the issue bounds: the parent's own peak plus what its children held alone
        "peak_tree_mb": (hwm_mb or 0.0) + peak.children_private_mb,
        "peak_tree_over_log": ((hwm_mb or 0.0) + peak.children_private_mb) / log_mb,
        "simulate_s": json.loads(metrics.read_text())["wall_time_s"]
        if proc.returncode == 0
        else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="flight length [s]")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--skip-optin", action="store_true", help="only the default outputs")
    ap.add_argument(
        "--pairs", type=int, default=3, help="flights flown and written, for the median ratio"
    )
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

    from cadc.report import outputs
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
        # as `cadc run` decides, before the sampler's thread starts (None: code from before
        # the figure process, for side-by-side runs of old and new code)
        fork = outputs.can_fork() if hasattr(outputs, "can_fork") else None
        kw = {} if fork is None else {"fork": fork}
        children_cpu = _children_cpu()
        with _TreeSampler(os.getpid()) as tree:
            t_default, cpu_default = _timed_cpu(
                write_run_outputs, r, both, log="parquet", bound_deg=sc.mpc.max_tilt_deg, **kw
            )
        cpu_default += _children_cpu() - children_cpu  # the figure process's, once it ended
        # this process's peak, plus the most its figure process held alone (sampled)
        rss_default = _maxrss_mb() + tree.children_private_mb
        res["figures_in_a_forked_process"] = fork
        res["figure_process_private_mb_sampled"] = tree.children_private_mb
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
        res["cadc_run_end_to_end"] = _cadc_run(toml, out / "cli", log_mb)
    # the ratio again, on new flights (the machine is noisy): each flight, then its outputs
    pairs = [(t_sim, t_default)]
    for _ in range(1, args.pairs):
        del r
        gc.collect()
        start = time.perf_counter()
        r = cadc.simulate(sc)
        flown = time.perf_counter() - start
        with tempfile.TemporaryDirectory() as tmp:
            written = _timed(write_run_outputs, r, Path(tmp), bound_deg=sc.mpc.max_tilt_deg)
        pairs.append((flown, written))
    res["pairs_simulate_s"] = [round(a, 3) for a, _ in pairs]
    res["pairs_outputs_s"] = [round(b, 3) for _, b in pairs]
    res["pairs_outputs_over_simulate"] = [round(b / a, 3) for a, b in pairs]
    res["median_outputs_over_simulate"] = statistics.median(b / a for a, b in pairs)
    dump(res)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
