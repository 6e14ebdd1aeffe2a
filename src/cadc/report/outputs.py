"""What ``cadc run`` writes by default for one flight: ``metrics.json``, the log, the figures.

The log is written in a second thread while the figures are drawn in this one. Writing a
Parquet log is numpy's column copies and Arrow's encoding, compression and file writes, which
all run without the GIL, so on two cores the log costs little more than the figures' time;
a CSV log (Python's string formatting) gains nothing from it, and loses nothing.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from cadc.sim.result import SimulationResult
from cadc.world import WindSettings

#: at most this many samples per line in the PNG figures (~800 px wide): a stride of views
FIGURE_SAMPLES = 20000


def write_run_outputs(
    result: SimulationResult,
    out: Path,
    *,
    log: str | None = "parquet",
    log_every: int = 1,
    figures: bool = True,
    bound_deg: float = 45.0,
    wind: WindSettings | None = None,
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

    Returns
    -------
    list of Path — the files written
    """
    out = Path(out)
    result.write_metrics(out / "metrics.json")
    paths = [out / "metrics.json"]
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="cadc-log") as pool:
        pending = (
            pool.submit(result.write_log, out / f"log.{log}", log, log_every)
            if log is not None
            else None
        )
        if figures:
            from cadc.report.plots import run_figures

            view = result.decimated(max(1, len(result.t) // FIGURE_SAMPLES))
            paths += run_figures(view, out, bound_deg, wind)
        if pending is not None:
            paths.append(pending.result())  # re-raises what the log's writer raised
    return paths
