"""What ``cadc run`` writes for a crane flight: ``metrics.json``, the log, the figure.

- ``metrics.json``: :func:`cadc.sim.crane.crane_metrics`' dictionary;
- ``log.parquet`` or ``log.csv``: a row per logged inner step, the columns of
  :func:`crane_log_columns` (SI units: m, rad, m/s, rad/s, m/s^2);
- ``crane.png``: the load's path against the plan and the reference, its error to the plan,
  the swing flown and planned against the limit, the wind on the load and its estimate.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
from matplotlib.figure import Figure

from cadc.errors import ConfigError
from cadc.report.plots import save
from cadc.sim.crane import CraneFlight

__all__ = ["crane_log_columns", "plot_crane", "write_crane_outputs"]

_STATES = ("x_trolley", "rope", "swing", "dx_trolley", "drope", "dswing")


def crane_log_columns() -> list[str]:
    """The log's columns, in order: ``t``, the state, its reference (``ref_`` + state), the
    input, the load's position, the plan's and the reference's, the wind and its estimate."""
    return [
        "t",
        *_STATES,
        *(f"ref_{s}" for s in _STATES),
        "a_trolley",
        "a_rope",
        "x_load",
        "y_load",
        "x_load_plan",
        "y_load_plan",
        "x_load_ref",
        "y_load_ref",
        "wind_accel",
        "wind_accel_hat",
    ]


def _table(flight: CraneFlight, every: int) -> pa.Table:
    r = flight.run
    blocks = [r.t[:, None], r.x, r.x_ref, r.u, r.outputs, r.sigma[:, :, 0], r.reference]
    data = np.hstack([*blocks, r.d, r.d_hat])[::every]
    return pa.table({name: data[:, i] for i, name in enumerate(crane_log_columns())})


def plot_crane(flight: CraneFlight) -> Figure:
    """The crane figure (four panels sharing the time axis)."""
    import matplotlib.pyplot as plt

    r, crane = flight.run, flight.crane
    limit = crane.params.max_swing_deg
    planned = np.degrees(np.arctan2(-r.sigma[:, 0, 2], r.sigma[:, 1, 2] + crane.params.gravity))
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8.0))
    ax = axes[0]
    ax.plot(r.t, r.reference[:, 0], color="0.35", ls="--", label="reference x")
    ax.plot(r.t, r.sigma[:, 0, 0], color="tab:green", label="plan x")
    ax.plot(r.t, r.outputs[:, 0], color="tab:blue", label="load x")
    ax.plot(r.t, r.sigma[:, 1, 0], color="tab:olive", label="plan y")
    ax.plot(r.t, r.outputs[:, 1], color="tab:orange", label="load y")
    ax.plot(r.t, r.reference[:, 1], color="0.35", ls=":", label="reference y")
    ax.set_ylabel("load position [m]")
    ax.legend(fontsize=7, ncol=3)
    axes[1].plot(r.t, 100 * (r.outputs[:, 0] - r.sigma[:, 0, 0]), label="x")
    axes[1].plot(r.t, 100 * (r.outputs[:, 1] - r.sigma[:, 1, 0]), label="y")
    axes[1].set_ylabel("load - plan [cm]")
    axes[1].legend(fontsize=7)
    axes[2].plot(r.t, np.degrees(r.x[:, 2]), color="tab:blue", label="flown")
    axes[2].plot(r.t, planned, color="tab:green", ls=":", label="plan")
    for sign in (1, -1):
        axes[2].axhline(sign * limit, color="tab:red", lw=0.8)
    axes[2].set_ylabel("swing [deg]")
    axes[2].legend(fontsize=7)
    axes[3].plot(r.t, r.d[:, 0], color="0.35", label="wind")
    axes[3].plot(r.t, r.d_hat[:, 0], color="tab:blue", label="estimate")
    axes[3].set_ylabel("wind / load mass [m/s²]")
    axes[3].set_xlabel("t [s]")
    axes[3].legend(fontsize=7)
    m = flight.metrics
    axes[0].set_title(
        f"{m['scenario']} ({m['controller']}): {m['status']}, RMSE {m['tracking_rmse_m']:.3f} m, "
        f"largest swing {m['max_swing_deg']:.2f}° (limit {limit:g}°)",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def write_crane_outputs(
    flight: CraneFlight,
    out: Path,
    *,
    log: str | None = "parquet",
    log_every: int = 1,
    figures: bool = True,
) -> list[Path]:
    """Write ``metrics.json``, ``log.<log>`` (None: no log) and ``crane.png`` into ``out``.

    Parameters
    ----------
    flight : CraneFlight
    out : Path — an existing folder
    log : {"parquet", "csv"} or None
    log_every : int — log every N-th inner step
    figures : bool — draw ``crane.png``
    """
    if log not in (None, "parquet", "csv"):
        raise ConfigError(f"log: expected 'parquet', 'csv' or none, got {log!r}")
    if log_every < 1:
        raise ConfigError(f"log_every must be >= 1, got {log_every}")
    paths = [out / "metrics.json"]
    paths[0].write_text(json.dumps(flight.metrics.to_dict(), indent=2) + "\n", encoding="utf-8")
    if log is not None:
        path = out / f"log.{log}"
        table = _table(flight, log_every)
        if log == "parquet":
            pq.write_table(table, path)
        else:
            pacsv.write_csv(table, path)
        paths.append(path)
    if figures:
        paths.append(save(plot_crane(flight), out / "crane.png"))
    return paths
