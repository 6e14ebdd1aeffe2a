"""Where a search's tasks run: in this process, on local worker processes, or on a Dask cluster.

The search hands out tasks (a design's budgets, a round of flights) and takes their results one
at a time, in whatever order they finish; the results themselves never depend on where a task
ran, so a search gives the same designs with any number of workers.
"""

from __future__ import annotations

import logging
import os
from collections import deque
from collections.abc import Callable
from typing import Any

from cadc.errors import ConfigError

_SPAWN_ENV = "distributed.nanny.pre-spawn-environ"


class Pool:
    """Tasks in this process, one after the other (``workers = 1``): each runs when submitted."""

    where = "this process"
    workers = 1

    def __init__(self) -> None:
        self._done: deque[tuple[int, bool, Any]] = deque()
        self._next = 0

    def share(self, obj: Any) -> Any:
        """``obj`` as the tasks receive it (on a cluster: sent to every worker once)."""
        return obj

    def submit(self, fn: Callable[..., Any], *args: Any) -> int:
        """Run ``fn(*args)``; returns the task's id."""
        tid = self._next
        self._next += 1
        try:
            self._done.append((tid, True, fn(*args)))
        except Exception as exc:  # handed to the search, which records it
            self._done.append((tid, False, exc))
        return tid

    def next(self) -> tuple[int, bool, Any]:
        """A finished task: ``(id, ok, result or the exception it raised)``."""
        return self._done.popleft()

    def cancel(self, tid: int) -> None:
        """Forget task ``tid``: it is not handed back by :meth:`next`."""
        self._done = deque(d for d in self._done if d[0] != tid)

    def close(self) -> None:
        """Release the workers."""


class DaskPool(Pool):
    """Tasks on a Dask cluster: a local one of ``workers`` processes, or ``scheduler``'s."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        super().__init__()
        import dask
        from distributed import Client, LocalCluster

        self._cluster = None
        if scheduler is None:
            # as the campaign engine's workers: glibc's default malloc trim, one BLAS thread
            with dask.config.set({f"{_SPAWN_ENV}.MALLOC_TRIM_THRESHOLD_": None}):
                self._cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            self._client = Client(self._cluster)
            self.where = f"a local Dask cluster of {workers} worker processes"
        else:
            try:
                self._client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            self._client.wait_for_workers(1, timeout=60)
            info = self._client.scheduler_info()["workers"].values()
            workers = sum(w["nthreads"] for w in info)
            self.where = f"the Dask cluster at {scheduler}, {workers} worker threads"
        self.workers = workers
        self._futures: dict[Any, int] = {}
        # each task goes to a worker with a free thread, so that none waits behind a long task
        # while another worker idles (the scheduler may still move it: a loose restriction)
        info = self._client.scheduler_info()["workers"]
        self._threads = {a: int(w["nthreads"]) for a, w in info.items()}
        self._on: dict[Any, str] = {}

    def share(self, obj: Any) -> Any:
        return self._client.scatter(obj, broadcast=True, hash=False)

    def submit(self, fn: Callable[..., Any], *args: Any) -> int:
        tid = self._next
        self._next += 1
        busy = list(self._on.values())
        free = {a: n - busy.count(a) for a, n in self._threads.items()}
        where = max(free, key=free.__getitem__, default=None)
        pin: dict[str, Any] = {}
        if where is not None and free[where] > 0:
            pin = {"workers": [where], "allow_other_workers": True}
        fut = self._client.submit(fn, *args, pure=False, key=f"cadc-tune-{tid}", **pin)
        self._futures[fut] = tid
        if pin:
            self._on[fut] = pin["workers"][0]
        return tid

    def next(self) -> tuple[int, bool, Any]:
        from distributed import wait

        done = wait(list(self._futures), return_when="FIRST_COMPLETED").done
        fut = min(done, key=lambda f: self._futures[f])
        tid = self._futures.pop(fut)
        self._on.pop(fut, None)
        try:
            return tid, True, fut.result()
        except Exception as exc:  # the task raised, or its worker died
            return tid, False, exc

    def cancel(self, tid: int) -> None:
        for fut, t in list(self._futures.items()):
            if t == tid:
                del self._futures[fut]
                self._on.pop(fut, None)
                fut.cancel()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def open_pool(workers: int | None = None, scheduler: str | None = None) -> Pool:
    """This process (``workers = 1``, no scheduler), local worker processes (``workers``; all
    cores by default) or a Dask cluster (``scheduler``, else ``$DASK_SCHEDULER_ADDRESS``)."""
    scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected at least 1, got {workers}")
    n = workers or os.cpu_count() or 1
    if scheduler is None and n == 1:
        return Pool()
    return DaskPool(n, scheduler)
