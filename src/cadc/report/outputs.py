"""What ``cadc run`` writes by default for one flight: ``metrics.json``, the log, the figures.

``cadc run`` writes ``log.parquet`` while the flight runs (:class:`~cadc.sim.logfile.
ParquetStream`: a thread beside the compiled engine, on the second core), so that when the
flight ends the figures are what is left (matplotlib, which holds the GIL: about what the
flight itself costs). On Linux they are drawn on two cores: a child process, forked for the
purpose, starts on them at once, and this process, once it has written any log that was not
streamed (a CSV log, or a result handed in by a caller), joins in; the two take the figures one
at a time, costliest first, from a count they share, and end at about the same time. The
child shares the flight's memory with this process (copy-on-write: it reads the arrays and
writes none of them, and the objects that exist when it is forked are frozen out of its garbage
collections, so it does not touch their pages either): the memory it adds is that of its
figures alone.

Where there is no ``fork`` (Windows, macOS' default), or this process already runs other
threads (a fork copies only the calling thread, and their locks with it), a log still to be
written is written in a second thread while the figures are drawn in this one. The pixels and
the log are the same either way. A figure process that ends without a word (killed, for
instance) is logged, and its figures are then drawn here.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from cadc.errors import ConfigError
from cadc.sim.logfile import LOG_FORMATS, ParquetStream
from cadc.sim.result import SimulationResult
from cadc.world import WindSettings

#: at most this many samples per line in the PNG figures (~800 px wide): a stride of views
FIGURE_SAMPLES = 20000

_log = logging.getLogger("cadc")


def write_run_outputs(
    result: SimulationResult,
    out: Path,
    *,
    log: str | None = "parquet",
    log_every: int = 1,
    figures: bool = True,
    bound_deg: float = 45.0,
    wind: WindSettings | None = None,
    fork: bool | None = None,
    log_stream: ParquetStream | None = None,
) -> list[Path]:
    """Write ``metrics.json``, ``log.<log>`` (None: no log) and the figures into ``out``.

    Parameters
    ----------
    result : SimulationResult
    out : folder, which exists
    log : "parquet", "csv" or None; log_every : keep every N-th inner step of the log
    figures : draw the PNG figures (:func:`cadc.report.plots.run_figures`) from at most
        :data:`FIGURE_SAMPLES` samples per line
    bound_deg, wind : the scenario's ``mpc.max_tilt_deg`` and ``[wind]``, for the figures
    fork : draw the figures in a forked child process as well as in this one (None: where
        :func:`can_fork`; False: all of them here, with a log still to be written written
        meanwhile in a second thread)
    log_stream : the log, written while the flight ran (``simulate(log_stream=...)``): it is
        closed here, first, and ``log`` and ``log_every`` are not used

    Returns
    -------
    list of Path — the files written: ``metrics.json``, the figures, the log
    """
    out = Path(out)
    if log is not None and log not in LOG_FORMATS:  # before anything is drawn or written
        raise ConfigError(f"log format: expected one of {', '.join(LOG_FORMATS)}, got {log!r}")
    # its thread has ended when this returns: a fork copies only the thread that calls it
    streamed = log_stream.close() if log_stream is not None else None
    result.write_metrics(out / "metrics.json")
    paths = [out / "metrics.json"]

    def write_log() -> list[Path]:
        if streamed is not None:
            return [streamed]
        return [] if log is None else [result.write_log(out / f"log.{log}", log, log_every)]

    if not figures:
        return [*paths, *write_log()]
    view = result.decimated(max(1, len(result.t) // FIGURE_SAMPLES))
    if can_fork() if fork is None else fork:
        drawer = _FigureProcess(view, out, bound_deg, wind)
        try:
            log_path = write_log()
            mine = _draw(view, out, bound_deg, wind, drawer.take)
            theirs = drawer.result()
        finally:
            drawer.close()
        if theirs is None:  # the child ended without a word (the warning is logged)
            drawn = _draw(view, out, bound_deg, wind)
        else:
            names = _file_order(view, bound_deg, wind)
            drawn = sorted([*mine, *theirs], key=lambda path: names.index(path.name))
        return [*paths, *drawn, *log_path]
    if streamed is not None or log is None:
        return [*paths, *_draw(view, out, bound_deg, wind), *write_log()]
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="cadc-log") as pool:
        pending = pool.submit(result.write_log, out / f"log.{log}", log, log_every)
        paths += _draw(view, out, bound_deg, wind)
        paths.append(pending.result())  # re-raises what the log's writer raised
    return paths


def can_fork() -> bool:
    """Whether the figures may be drawn in a forked process: Linux, and no other thread runs."""
    return (
        sys.platform.startswith("linux")
        and "fork" in multiprocessing.get_all_start_methods()
        and threading.active_count() == 1
        and not multiprocessing.current_process().daemon  # a daemon may not start children
    )


def _draw(
    view: SimulationResult,
    out: Path,
    bound_deg: float,
    wind: WindSettings | None,
    take: Callable[[], int] | None = None,
) -> list[Path]:
    from cadc.report.plots import run_figures

    return run_figures(view, out, bound_deg, wind, take)


def _file_order(view: SimulationResult, bound_deg: float, wind: WindSettings | None) -> list[str]:
    from cadc.report.plots import run_figure_jobs

    return [name for name, _, _ in run_figure_jobs(view, bound_deg, wind)]


class _Tickets:
    """A count shared by this process and its figure process (0, 1, 2, ... one per call)."""

    #: [s] a holder of the count's lock that long has died: stop taking figures
    WAIT = 10.0

    def __init__(self, ctx: Any) -> None:
        self._count = ctx.Value("l", 0)

    def __call__(self) -> int:
        lock = self._count.get_lock()
        if not lock.acquire(timeout=self.WAIT):
            return sys.maxsize
        try:
            n = int(self._count.value)
            self._count.value = n + 1
        finally:
            lock.release()
        return n


def _child(
    conn: Connection,
    view: SimulationResult,
    out: Path,
    bound_deg: float,
    wind: WindSettings | None,
    take: _Tickets,
) -> None:
    """The figure process: draw, then send ``(True, paths)`` or ``(False, the exception)``."""
    message: tuple[bool, Any]
    try:
        message = (True, _draw(view, out, bound_deg, wind, take))
    except BaseException as exc:  # every failure goes back to the parent
        message = (False, exc)
    try:
        conn.send(message)
    except Exception:  # the exception would not pickle: its words go instead
        failure = message[1]
        words = f"drawing the figures failed: {type(failure).__name__}: {failure}"
        conn.send((False, RuntimeError(words)))
    finally:
        conn.close()


class _FigureProcess:
    """The figures of one flight, drawn in a forked child process (see the module's note)."""

    def __init__(
        self, view: SimulationResult, out: Path, bound_deg: float, wind: WindSettings | None
    ) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, send = ctx.Pipe(duplex=False)
        self.take = _Tickets(ctx)  # the figures' count, shared with the child
        gc.freeze()  # the child's collections leave the objects that exist now (and their pages)
        try:
            self._proc = ctx.Process(
                target=_child,
                args=(send, view, out, bound_deg, wind, self.take),
                name="cadc-figures",
                daemon=True,  # ends with this process, whatever happens to it
            )
            self._proc.start()
        finally:
            gc.unfreeze()
            send.close()

    def result(self) -> list[Path] | None:
        """The figures' paths; raises what the child raised; None if it ended without a word."""
        try:
            ok, payload = self._conn.recv()
        except EOFError:
            self._proc.join()
            _log.warning(
                "the figure process ended with exit code %s before it had drawn the figures; "
                "drawing them in this process",
                self._proc.exitcode,
            )
            return None
        self._proc.join()
        if not ok:
            raise payload
        return list(payload)

    def close(self) -> None:
        """Stop the child if it still runs (this process is leaving on an error)."""
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join()
        self._conn.close()
