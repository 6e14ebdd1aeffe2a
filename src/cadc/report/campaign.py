"""A campaign's figures (PNG, matplotlib) and its self-contained ``report.html`` (plotly).

Used by the command line only; the library does not import it.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

__all__ = ["write_figures", "write_report"]

SCATTER_METRICS = ("tracking_rmse_m", "attitude_max_deg.pitch", "rotor_saturation_fraction")


def _data(table: pa.Table) -> dict[str, list[Any]]:
    return table.to_pydict()


def _vary_columns(data: dict[str, list[Any]]) -> list[str]:
    return [c for c in data if c.startswith("vary.") and _numeric(data[c])]


def _numeric(col: list[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in col if v is not None)


def _by(data: dict[str, list[Any]], controller: str, col: str, ok_only: bool = True) -> np.ndarray:
    return np.array(
        [
            np.nan if v is None else v
            for v, c, s in zip(data.get(col, []), data["controller"], data["status"], strict=True)
            if c == controller and (s == "completed" or not ok_only)
        ],
        dtype=float,
    )


def write_figures(table: pa.Table, controllers: list[str], folder: Path) -> list[Path]:
    """``cdf_tracking_rmse.png``, ``metrics_vs_parameters.png``, ``failures.png`` in ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = _data(table)
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in controllers:
        v = np.sort(_by(data, c, "tracking_rmse_m"))
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=c)
    ax.set_xlabel("tracking RMSE [m]")
    ax.set_ylabel("fraction of completed flights")
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(folder / "cdf_tracking_rmse.png")
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    params = _vary_columns(data)
    metrics = [m for m in SCATTER_METRICS if m in data]
    if params and metrics:
        fig, axes = plt.subplots(
            len(metrics),
            len(params),
            figsize=(2.6 * len(params), 2.2 * len(metrics)),
            squeeze=False,
            sharey="row",
        )
        for i, m in enumerate(metrics):
            for j, p in enumerate(params):
                a = axes[i][j]
                for c in controllers:
                    a.plot(_by(data, c, p), _by(data, c, m), ".", ms=2, alpha=0.5, label=c)
                if i == len(metrics) - 1:
                    a.set_xlabel(p.removeprefix("vary."), fontsize=7)
                if j == 0:
                    a.set_ylabel(m, fontsize=7)
                a.tick_params(labelsize=6)
        axes[0][0].legend(fontsize=6)
        paths.append(folder / "metrics_vs_parameters.png")
        fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)

    if params:
        fig, axes = plt.subplots(1, len(params), figsize=(2.6 * len(params), 2.4), squeeze=False)
        for j, p in enumerate(params):
            a = axes[0][j]
            for y, c in enumerate(controllers):
                x_all = _by(data, c, p, ok_only=False)
                status = [
                    s for s, cc in zip(data["status"], data["controller"], strict=True) if cc == c
                ]
                bad = np.array([s != "completed" for s in status], dtype=bool)
                a.plot(x_all[~bad], np.full((~bad).sum(), y), "|", color="0.7", ms=8)
                a.plot(x_all[bad], np.full(bad.sum(), y), "x", color="C3", ms=6)
            a.set_yticks(range(len(controllers)), controllers, fontsize=6)
            a.set_xlabel(p.removeprefix("vary."), fontsize=7)
            a.tick_params(labelsize=6)
        fig.suptitle("flights that did not complete (x) against each sampled parameter", fontsize=8)
        paths.append(folder / "failures.png")
        fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)
    return paths


def write_report(
    table: pa.Table, summary: dict[str, Any], controllers: list[str], title: str, path: Path
) -> Path:
    """``report.html``: the verdict first, then the summary and the interactive figures."""
    import plotly.graph_objects as go
    import plotly.io as pio
    from plotly.subplots import make_subplots

    data = _data(table)
    figs = []
    cdf = go.Figure()
    for c in controllers:
        v = np.sort(_by(data, c, "tracking_rmse_m"))
        cdf.add_trace(
            go.Scatter(
                x=v,
                y=np.arange(1, v.size + 1) / max(v.size, 1),
                mode="lines",
                line_shape="hv",
                name=c,
            )
        )
    cdf.update_layout(
        title="CDF of tracking RMSE (completed flights)",
        xaxis_title="tracking RMSE [m]",
        yaxis_title="fraction",
    )
    figs.append(cdf)
    params = _vary_columns(data)
    metrics = [m for m in SCATTER_METRICS if m in data]
    if params and metrics:
        grid = make_subplots(
            rows=len(metrics),
            cols=len(params),
            shared_yaxes=True,
            column_titles=[p.removeprefix("vary.") for p in params],
            row_titles=metrics,
        )
        for i, m in enumerate(metrics):
            for j, p in enumerate(params):
                for c in controllers:
                    grid.add_trace(
                        go.Scattergl(
                            x=_by(data, c, p),
                            y=_by(data, c, m),
                            mode="markers",
                            marker={"size": 3},
                            name=c,
                            legendgroup=c,
                            showlegend=(i == 0 and j == 0),
                        ),
                        row=i + 1,
                        col=j + 1,
                    )
        grid.update_layout(
            title="each metric against each sampled parameter",
            height=260 * len(metrics),
            width=max(900, 230 * len(params)),
        )
        figs.append(grid)
        fail = make_subplots(
            rows=1, cols=len(params), column_titles=[p.removeprefix("vary.") for p in params]
        )
        for j, p in enumerate(params):
            for c in controllers:
                rows = [i for i, cc in enumerate(data["controller"]) if cc == c]
                bad = [i for i in rows if data["status"][i] != "completed"]
                fail.add_trace(
                    go.Scatter(
                        x=[data[p][i] for i in bad],
                        y=[c] * len(bad),
                        mode="markers",
                        marker={"symbol": "x", "color": "crimson"},
                        text=[f"flight {data['flight'][i]}: {data['message'][i]}" for i in bad],
                        showlegend=False,
                    ),
                    row=1,
                    col=j + 1,
                )
        n_bad = sum(s != "completed" for s in data["status"])
        fail.update_layout(
            title=f"where the failures are ({n_bad} rows did not complete)",
            height=300,
            width=max(900, 230 * len(params)),
        )
        figs.append(fail)
    parts = [pio.to_html(f, include_plotlyjs=(i == 0), full_html=False) for i, f in enumerate(figs)]
    body = (
        f"<h1>{html.escape(title)}</h1>\n<p class='verdict'><b>{html.escape(summary['verdict'])}"
        f"</b></p>\n<h2>Summary</h2>\n<pre>{html.escape(json.dumps(summary, indent=2))}</pre>\n"
        + "\n".join(parts)
    )
    path.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title></head><body>{body}</body></html>\n",
        encoding="utf-8",
    )
    return path
