"""What a long flight's outputs cost, against the flight itself (issue 16).

A circle flown for 600 s (1 kHz, defaults otherwise: 600 000 inner steps). In one process, after
a 1 s flight that loads the compiled kernels, the circle is flown twice, one flight after the
other: once with no output at all (the flight's own time), and once as ``cadc run`` flies it,
writing ``log.parquet`` while it flies (:class:`cadc.sim.logfile.ParquetStream`, a thread), then
the rest of its default outputs (metrics.json, the PNG figures) as it writes them
(:func:`cadc.report.outputs.write_run_outputs`: the figures shared by this process and a forked
one). What the outputs cost is the second flight's wall time, outputs included, less the first
flight's: the time they add to the run (``outputs_over_simulate``, which issue 16 bounds by 1);
its parts, the streamed flight's slowdown and the time after it, are reported too, as is the CPU
time of everything (this process's threads and its figure process). Then each output alone, one
after the other, the opt-in ones (log.csv, report.html, flight.mp4) one by one. The imports of
the output libraries (pyarrow, matplotlib) are timed apart, as the flight's are not counted.
Memory: the log's arrays in memory (all its columns; and the distinct bytes, where a column
shares another's array), the process's peak resident set plus the most its figure process held
alone (sampled; it shares the flight's pages with this one), and the peak of what the writers
allocated (tracemalloc for Python and numpy, Arrow's pool for Parquet). Last, ``cadc run``
itself in a child process, end to end, with the peak memory of it and its figure process
(:class:`_TreeSampler`): the figure issue 16 bounds. The in-process peak of the flight as
``cadc run`` flies it counts what the measurements before it left resident (matplotlib's and
Arrow's caches, malloc's free lists: 70-100 MB). Every size is in MB of 10^6 bytes (resident
sets too).

Then ``--pairs`` pairs of flights (without outputs, then as ``cadc run``), the median ratio of
which is reported (the machine is noisy; the first flight of a process, above, pays for the
first touch of its memory, and is left out). Against code from
before the stream (no ``ParquetStream``) the second flight writes no log and its outputs
(``write_run_outputs``, the log included) follow it, as ``cadc run`` then did.

    python benchmarks/outputs.py [--seconds 600] [--json FILE] [--skip-optin] [--pairs 5]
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

# as cadc.cli sets it (before pyarrow is imported): Arrow's allocator is malloc
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")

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


def _reset_peak() -> None:
    """Reset this process's resident high-water mark (VmHWM) to its resident set now (Linux)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def _peak_mb() -> float:
    """This process's resident high-water mark (VmHWM) [MB], since :func:`_reset_peak`."""
    return _kb("/proc/self/status", ("VmHWM",)) * 1024 / 1e6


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


def _as_cadc_run(sc, out: Path, fork: bool | None) -> dict[str, float]:
    """Fly ``sc`` as ``cadc run`` does and write its default outputs into ``out``: the wall
    time of the flight (log streamed) and of what follows it, and the CPU of both [s]."""
    import cadc
    from cadc.report.outputs import write_run_outputs
    from cadc.sim import logfile

    kw: dict[str, object] = {} if fork is None else {"fork": fork}
    stream = None
    if hasattr(logfile, "ParquetStream"):
        stream = logfile.ParquetStream(out / "log.parquet")
        kw["log_stream"] = stream
    children_cpu = _children_cpu()
    start, cpu = time.perf_counter(), time.process_time()
    r = cadc.simulate(sc, log_stream=stream) if stream is not None else cadc.simulate(sc)
    flown = time.perf_counter() - start
    write_run_outputs(r, out, bound_deg=sc.mpc.max_tilt_deg, **kw)
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu + _children_cpu() - children_cpu
    return {"flight_s": flown, "after_flight_s": wall - flown, "total_s": wall, "cpu_s": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="flight length [s]")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--skip-optin", action="store_true", help="only the default outputs")
    ap.add_argument(
        "--pairs", type=int, default=5, help="flights flown and written, for the median ratio"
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
    from cadc.report.outputs import FIGURE_SAMPLES
    from cadc.report.plots import run_figures

    t_imports = time.perf_counter() - start  # what `cadc run` imports for its default outputs

    res: dict[str, object] = {
        "scenario": sc.name, "steps": len(r.t), "status": r.status.value,
        "simulate_s": t_sim, "simulate_cpu_s": cpu_sim, "log_in_memory_mb": log_mb,
        "log_distinct_mb": _distinct_mb(r.log_blocks()),
        "output_library_imports_s": t_imports,
    }  # fmt: skip
    # as `cadc run` decides, before any sampler's thread starts (None: code from before the
    # figure process, for side-by-side runs of old and new code)
    fork = outputs.can_fork() if hasattr(outputs, "can_fork") else None
    res["figures_in_a_forked_process"] = fork
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        # each output alone, one after the other, from the flight just flown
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
        del r
        gc.collect()
        # the flight again, as `cadc run` flies it (log streamed) with its default outputs; its
        # peak is this process's from here on (the kernel's high-water mark, reset), plus the
        # most its figure process held alone (sampled)
        both = out / "default"
        both.mkdir()
        _reset_peak()
        with _TreeSampler(os.getpid()) as tree:
            run = _as_cadc_run(sc, both, fork)
        rss_default = _peak_mb() + tree.children_private_mb
        res["figure_process_private_mb_sampled"] = tree.children_private_mb
        res["as_cadc_run_s"] = run
        res["memory_mb"] = {
            "rss_after_imports_and_warmup": rss_before,
            "rss_peak_after_simulate": rss_sim,
            "rss_peak_of_the_flight_as_cadc_run_and_its_outputs": rss_default,
            "rss_peak_total": _maxrss_mb(),
        }
        res["rss_peak_over_log"] = rss_default / log_mb
        res["rss_growth_over_log"] = (rss_default - rss_before) / log_mb

        toml = out / "circle.toml"
        toml.write_text(text)
        res["cadc_run_end_to_end"] = _cadc_run(toml, out / "cli", log_mb)
    # the pairs (the machine is noisy): a flight alone, then one as `cadc run` flies it. The
    # first flight above is left out: the first touch of a process's memory costs it alone
    pairs = []
    for _ in range(args.pairs):
        gc.collect()
        start, cpu = time.perf_counter(), time.process_time()
        cadc.simulate(sc)
        plain = {"s": time.perf_counter() - start, "cpu_s": time.process_time() - cpu}
        gc.collect()
        with tempfile.TemporaryDirectory() as tmp:
            pairs.append((plain, _as_cadc_run(sc, Path(tmp), fork)))

    def per_pair(key: str, f) -> None:
        values = [f(a, b) for a, b in pairs]
        res[f"pairs_{key}"] = [round(v, 3) for v in values]
        res[f"median_{key}"] = statistics.median(values)

    per_pair("simulate_s", lambda a, b: a["s"])
    per_pair("as_cadc_run_flight_s", lambda a, b: b["flight_s"])
    per_pair("as_cadc_run_after_flight_s", lambda a, b: b["after_flight_s"])
    # what issue 16 bounds by 1: the time the outputs add to the flight, over the flight's
    per_pair("outputs_over_simulate", lambda a, b: (b["total_s"] - a["s"]) / a["s"])
    per_pair("streamed_flight_over_simulate", lambda a, b: b["flight_s"] / a["s"])
    per_pair("after_flight_over_simulate", lambda a, b: b["after_flight_s"] / a["s"])
    # the work: CPU of the outputs (both processes, all threads) over the flight's
    per_pair("outputs_over_simulate_cpu", lambda a, b: (b["cpu_s"] - a["cpu_s"]) / a["cpu_s"])
    dump(res)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
