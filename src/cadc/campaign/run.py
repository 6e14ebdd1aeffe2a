"""Flying a campaign: flights in batches of about a second, in this process or on Dask workers.

The client (this process) samples nothing heavy: it synthesises the gains once per distinct
controller model (``[inner]`` with the controller, and ``[vehicle]``), ships them and the plan to
the workers, and hands out batches of flight numbers. A worker rebuilds each flight's scenario
from the plan (sampling is a pure function of the flight number), warms the compiled kernels
once, flies every controller on it and returns one row per controller. Each finished batch is
written at once as ``parts/part-FIRST-LAST.parquet`` (an atomic rename), so a crash, a Ctrl-C or a
killed worker loses only the batches in flight, and ``resume=True`` flies only the flights that
no part holds. :func:`collect` turns the parts into the campaign's table: one row per flight and
controller, sorted, with a fixed column order, the same whatever ran it.

Timing values (``wall_time_s``, ``realtime_factor``, ``mpc.solve_time_us.*``) are not
reproducible, so they are kept out of ``flights.parquet`` and written to ``timings.parquet``
(with ``row_s``, the wall time of the row's whole flight: scenario, MPC set-up, loop, metrics).
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import statistics
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from cadc.campaign.flight import (  # the campaign's per-flight API, re-exported
    Gains,
    fly_batch,
    fly_flight,
    gain_key,
    resolve_campaign_gains,
    warm_kernels,
)
from cadc.campaign.spec import CampaignPlan
from cadc.errors import CadcError, ConfigError
from cadc.sim.result import to_json

__all__ = [
    "TARGET_BATCH_S",
    "CampaignOutcome",
    "collect",
    "fly_batch",
    "fly_flight",
    "gain_key",
    "resolve_campaign_gains",
    "run_campaign",
    "write_table",
]

_SPAWN_ENV = "distributed.nanny.pre-spawn-environ"

#: how local workers start: "fork" (Linux: from this process, kernels loaded) or "spawn"
WORKER_START = "fork" if sys.platform.startswith("linux") else "spawn"
#: [s] the wall time a batch of flights aims at
TARGET_BATCH_S = 1.0
FIXED = ("flight", "controller", "seed")
PARTS = "parts"
MANIFEST = "campaign.json"


# -- tables --------------------------------------------------------------------------------------


def _columns(rows: Sequence[dict[str, Any]], plan: CampaignPlan) -> list[str]:
    keys: set[str] = set()
    for r in rows:
        keys.update(r)
    head = [*FIXED, *plan.vary_columns(), "status", "message"]
    rest = sorted(k for k in keys if k not in head)
    return [c for c in head if c in keys or c in FIXED] + rest


def _table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> pa.Table:
    return pa.table({c: pa.array([r.get(c) for r in rows]) for c in columns})


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _read_parts(folder: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for part in sorted((folder / PARTS).glob("part-*.parquet")):
        t = pq.read_table(part)
        rows += t.to_pylist()
    return rows


def write_table(rows: Sequence[dict[str, Any]], plan: CampaignPlan, out: Path) -> pa.Table:
    """``flights.parquet`` (reproducible columns) and ``timings.parquet`` of ``rows``."""
    order = {c: i for i, c in enumerate(plan.controllers)}
    rows = sorted(rows, key=lambda r: (r["flight"], order[r["controller"]]))
    cols = _columns(rows, plan)
    table = _table(rows, [c for c in cols if not c.startswith("timing.")])
    _write_atomic(table, out / "flights.parquet")
    timing = ["flight", "controller", *(c for c in cols if c.startswith("timing."))]
    _write_atomic(_table(rows, timing), out / "timings.parquet")
    return table


def collect(plan: CampaignPlan, out: Path) -> pa.Table:
    """The table of a finished campaign from its parts (every flight must be there)."""
    seen: set[tuple[int, str]] = set()
    rows = []
    for r in _read_parts(out):  # a batch re-flown after its first result was written: once
        if (r["flight"], r["controller"]) not in seen:
            seen.add((r["flight"], r["controller"]))
            rows.append(r)
    done = {r["flight"] for r in rows}
    missing = plan.flights - len(done & set(range(plan.flights)))
    if missing:
        raise CadcError(f"{out}: {missing} flights not flown yet; complete them with --resume")
    return write_table([r for r in rows if r["flight"] < plan.flights], plan, out)


# -- the driver ----------------------------------------------------------------------------------


@dataclass
class CampaignOutcome:
    """What :func:`run_campaign` did."""

    out: Path
    flights: int
    flown: int  # this call
    skipped: int  # found in parts (resume)
    workers: int
    wall_s: float
    flight_times_s: list[float] = field(default_factory=list)
    where: str = "serial"
    table: pa.Table | None = None
    lost: list[int] = field(default_factory=list)  # flights of batches whose worker died
    lost_message: str = ""


class _Batcher:
    """Hands out batches of pending flights, sized from the measured time of a flight."""

    def __init__(self, pending: list[int], workers: int, target_s: float) -> None:
        self.pending = list(pending)
        self.workers = workers
        self.target_s = target_s
        self.times: list[float] = []

    def record(self, times: Sequence[float]) -> None:
        self.times += list(times)

    def size(self) -> int:
        if not self.times:
            return 1  # the first batches measure a flight
        per = statistics.median(self.times[-200:])
        n = max(1, round(self.target_s / max(per, 1e-6)))
        # near the end, smaller batches keep every worker busy to the last flight
        share = max(1, len(self.pending) // (2 * self.workers))
        return min(n, share)

    def next(self) -> list[int] | None:
        if not self.pending:
            return None
        n = self.size()
        batch, self.pending = self.pending[:n], self.pending[n:]
        return batch


def _prepare_out(plan: CampaignPlan, out: Path, resume: bool) -> set[int]:
    out.mkdir(parents=True, exist_ok=True)
    (out / PARTS).mkdir(exist_ok=True)
    manifest = out / MANIFEST
    fp = json.loads(to_json(plan.fingerprint()))
    if manifest.exists():
        old = json.loads(manifest.read_text(encoding="utf-8"))
        started = any((out / PARTS).glob("part-*.parquet"))
        if not resume and not (old == fp and not started):  # nothing flown yet: start afresh
            raise ConfigError(
                f"--out {out}: holds a campaign already; pass --resume to complete it, "
                "or choose another --out"
            )
        if old != fp:
            raise ConfigError(
                f"--out {out}: holds another campaign (or other --flights); --resume needs the "
                "same campaign file and --flights"
            )
    else:
        manifest.write_text(to_json(fp) + "\n", encoding="utf-8")
    return {r["flight"] for r in _read_parts(out)} if resume else set()


def _write_part(batch: dict[str, Any], plan: CampaignPlan, out: Path) -> None:
    rows = batch["rows"]
    fl = batch["flights"]
    path = out / PARTS / f"part-{min(fl):06d}-{max(fl):06d}.parquet"
    _write_atomic(_table(rows, _columns(rows, plan)), path)


def run_campaign(
    plan: CampaignPlan,
    out: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    logs: bool = False,
    engine: str = "compiled",
    progress: Callable[[int, int], None] | None = None,
    max_batches: int | None = None,
    target_batch_s: float = TARGET_BATCH_S,
) -> CampaignOutcome:
    """Fly every flight of ``plan`` not yet in ``out``'s parts; collect the table when done.

    Parameters
    ----------
    plan : CampaignPlan — from :func:`~cadc.campaign.spec.load_campaign`
    out : path — the output folder (``parts/``, ``flights.parquet``, ``timings.parquet``)
    workers : int, optional — local worker processes (default: all cores); 1 flies in this
        process. Ignored with a scheduler (its workers are used).
    scheduler : str, optional — a Dask scheduler address ``tcp://host:port``; default
        ``$DASK_SCHEDULER_ADDRESS`` if set, else local.
    resume : bool — complete a campaign already started in ``out``
    logs : bool — per-flight logs in ``out/logs`` (on a cluster: a folder the workers share)
    progress : callable(done, total), optional — after each finished batch
    max_batches : int, optional — stop after this many batches (as if killed; for tests)
    engine : str — "compiled" (default) or "numpy", as :func:`cadc.simulate`
    target_batch_s : float — [s] the wall time a batch of flights aims at

    Returns
    -------
    CampaignOutcome — ``table`` set when every flight has been flown.

    Notes
    -----
    Local workers are forked (Linux, :data:`WORKER_START`) or spawned processes: a script that
    calls this must guard its entry point with ``if __name__ == "__main__":`` (as any
    ``multiprocessing`` program).
    """
    out = Path(out)
    scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected at least 1, got {workers}")
    done = _prepare_out(plan, out, resume)
    pending = [k for k in range(plan.flights) if k not in done]
    logs_dir = out / "logs" if logs else None
    if logs_dir is not None:
        logs_dir.mkdir(exist_ok=True)
    start = time.perf_counter()
    gains = resolve_campaign_gains(plan, pending) if pending else {}
    n_local = workers or os.cpu_count() or 1
    outcome = CampaignOutcome(out, plan.flights, 0, len(done), n_local, 0.0)
    total_done = len(done)
    if progress is not None:
        progress(total_done, plan.flights)
    batches = 0
    args = (plan, pending, gains, logs_dir, engine, scheduler, n_local, target_batch_s, outcome)
    for batch in _execute(*args) if pending else iter(()):
        _write_part(batch, plan, out)
        outcome.flight_times_s += batch["times"]
        outcome.flown += len(batch["flights"])
        total_done += len(batch["flights"])
        if progress is not None:
            progress(total_done, plan.flights)
        batches += 1
        if max_batches is not None and batches >= max_batches:
            break
    outcome.wall_s = time.perf_counter() - start
    if total_done >= plan.flights:
        outcome.table = collect(plan, out)
    return outcome


def _execute(
    plan: CampaignPlan,
    pending: list[int],
    gains: dict[str, Gains],
    logs: Path | None,
    engine: str,
    scheduler: str | None,
    workers: int,
    target_s: float,
    outcome: CampaignOutcome,
) -> Iterator[dict[str, Any]]:
    logs_s = str(logs) if logs is not None else None
    if scheduler is None and workers == 1:
        outcome.where = "serial (this process)"
        batcher = _Batcher(pending, 1, target_s)
        while (b := batcher.next()) is not None:
            res = fly_batch(plan, b, gains, logs_s, engine)
            batcher.record(res["times"])
            yield res
        return
    yield from _execute_dask(
        plan, pending, gains, logs_s, engine, scheduler, workers, target_s, outcome
    )


def _execute_dask(
    plan: CampaignPlan,
    pending: list[int],
    gains: dict[str, Gains],
    logs: str | None,
    engine: str,
    scheduler: str | None,
    workers: int,
    target_s: float,
    outcome: CampaignOutcome,
) -> Iterator[dict[str, Any]]:
    import dask
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        # Dask sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which turns off glibc's dynamic
        # mmap threshold: a flight's short-lived arrays then cost ~10 % more (measured, see
        # benchmarks/campaign.py). Our workers keep glibc's default; BLAS stays at one thread.
        # Where fork is safe (Linux), the workers are forked from this process once it has
        # loaded the compiled kernels, so a worker starts in a fraction of a second instead of
        # importing cadc and loading them anew (seconds, which a short campaign never repays).
        method = WORKER_START if WORKER_START in mp.get_all_start_methods() else "spawn"
        if method == "fork":
            warm_kernels(plan, gains, engine)
        config = {
            f"{_SPAWN_ENV}.MALLOC_TRIM_THRESHOLD_": None,
            "distributed.worker.multiprocessing-method": method,
        }
        with dask.config.set(config):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        client = Client(cluster)
        outcome.where = f"local Dask cluster, {workers} worker processes ({method}ed)"
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        client.wait_for_workers(1, timeout=60)
        workers = sum(w["nthreads"] for w in client.scheduler_info()["workers"].values())
        outcome.where = f"Dask cluster at {scheduler}, {workers} worker threads"
    outcome.workers = workers
    try:
        plan_f = client.scatter(plan, broadcast=True, hash=False)
        gains_f = client.scatter(gains, broadcast=True, hash=False)
        # Each worker warms the kernels in its first task (fly_batch), in its thread pool: not
        # with client.run, which blocks the worker's event loop, so that a first compile that
        # takes minutes on a loaded machine made the scheduler drop the silent workers.
        batcher = _Batcher(pending, workers, target_s)
        running = as_completed()
        depth = 2 * workers
        batches: dict[str, list[int]] = {}

        def submit() -> bool:
            b = batcher.next()
            if b is None:
                return False
            key = f"cadc-flights-{b[0]}-{uuid.uuid4().hex[:8]}"
            fut = client.submit(fly_batch, plan_f, b, gains_f, logs, engine, pure=False, key=key)
            batches[key] = b
            running.add(fut)
            return True

        for _ in range(depth):
            if not submit():
                break
        for fut in running:
            try:
                res = fut.result()
            except Exception as exc:  # a worker died (KilledWorker) or the task was lost
                lost = batches.pop(fut.key, [])
                outcome.lost += lost
                outcome.lost_message = f"{type(exc).__name__}: {exc}"
                submit()
                continue
            batches.pop(fut.key, None)
            batcher.record(res["times"])
            submit()
            yield res
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def flight_rows(plan: CampaignPlan, k: int, out: str | os.PathLike[str]) -> pa.Table:
    """``--flight K``: fly flight ``k`` alone here and write its rows as the campaign table."""
    out = Path(out)
    if (out / MANIFEST).exists():
        raise ConfigError(f"--out {out}: holds a whole campaign; give --flight another --out")
    plan.draw(k)  # checks the range
    gains = resolve_campaign_gains(plan, [k])
    warm_kernels(plan, gains, "compiled")
    rows = fly_flight(plan, k, gains)
    out.mkdir(parents=True, exist_ok=True)
    return write_table(rows, plan, out)
