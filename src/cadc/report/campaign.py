"""A campaign's figures (PNG, matplotlib) and its self-contained ``report.html`` (plotly).

The page's numbers come from :mod:`cadc.report.campaign_tables` and ``summary.json``; its figures
take the window's width (no fixed sizes), its tables scroll inside themselves where they must.

Used by the command line only; the library does not import it.
"""

from __future__ import annotations

import html
import json
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from cadc.campaign.summary import verdict
from cadc.report.campaign_tables import (
    ControllerRow,
    ParameterGroups,
    controller_rows,
    failure_rows,
    parameter_groups,
    varied_columns,
)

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


# -- report.html ---------------------------------------------------------------------------------

_CSS = """
*, *::before, *::after { box-sizing: border-box; }
body { font-family: system-ui, sans-serif; margin: 1.5em auto; padding: 0 1em; max-width: 1200px;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
p.verdict { font-size: 1.1em; }
.scroll { max-width: 100%; overflow-x: auto; }
table.report { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0; }
table.report td, table.report th { border: 1px solid #ddd; padding: 3px 8px; text-align: left;
                                   vertical-align: top; }
table.report th { background: #f4f4f4; }
table.report td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
table.report td.message { overflow-wrap: anywhere; min-width: 20em; }
.ci { color: #666; font-size: 0.9em; }
.plot { width: 100%; margin: 0.5em 0 1.5em; }
pre { background: #f6f6f6; padding: 1em; white-space: pre-wrap; overflow-wrap: anywhere;
      font-size: 0.85em; }
details { margin: 1em 0; } summary { cursor: pointer; }
"""

_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
_PLOT_CONFIG = {"displaylogo": False, "responsive": True}


def _esc(text: Any) -> str:
    return html.escape(str(text))


def _num(v: float | None, fmt: str = ".3f", ci: tuple[float, float] | None = None) -> str:
    if v is None:
        return "<td class='num'>–</td>"
    tail = f" <span class='ci'>[{ci[0]:{fmt}}, {ci[1]:{fmt}}]</span>" if ci is not None else ""
    return f"<td class='num'>{v:{fmt}}{tail}</td>"


def _table(head: list[str], rows: list[str]) -> str:
    th = "".join(f"<th>{h}</th>" for h in head)
    return (
        f"<div class='scroll'><table class='report'><thead><tr>{th}</tr></thead><tbody>\n"
        + "\n".join(f"<tr>{r}</tr>" for r in rows)
        + "\n</tbody></table></div>"
    )


def _controller_table(rows: list[ControllerRow]) -> str:
    body = []
    for r in rows:
        ci = r.completed_ci95
        pct_ci = None if ci is None else (100 * ci[0], 100 * ci[1])
        pct = None if r.completed_fraction is None else 100 * r.completed_fraction
        bad = ", ".join(f"{_esc(s)} {k}" for s, k in r.not_completed.items()) or "–"
        body.append(
            f"<th>{_esc(r.controller)}</th><td class='num'>{r.flights}</td>"
            f"<td class='num'>{r.completed}</td>{_num(pct, '.1f', pct_ci)}"
            f"{_num(r.median_rmse, '.3f', r.median_rmse_ci95)}"
            f"{_num(r.p90_rmse, '.3f', r.p90_rmse_ci95)}<td>{bad}</td>"
        )
    head = [
        "controller",
        "flights",
        "completed",
        "completed [%]",
        "median tracking RMSE [m]",
        "p90 tracking RMSE [m]",
        "not completed, by status",
    ]
    return _table(head, body)


def _pairs_section(summary: dict[str, Any], controllers: list[str]) -> list[str]:
    out = []
    rows = []
    for a, b in combinations(controllers, 2):
        p = summary["pairs"][f"{a} vs {b}"]
        out.append(f"<p>{_esc(verdict(summary, [a, b]))}</p>")
        win = None if p["win_rate"] is None else 100 * p["win_rate"]
        wci = p["win_rate_ci95"]
        win_ci = None if wci[0] is None else (100 * wci[0], 100 * wci[1])
        rci = p["median_ratio_ci95"]
        rows.append(
            f"<th>{_esc(a)} / {_esc(b)}</th><td class='num'>{p['paired_flights']}</td>"
            f"<td class='num'>{p['both_completed']}</td>{_num(win, '.0f', win_ci)}"
            f"{_num(p['median_ratio_tracking_rmse'], '.3f', None if rci[0] is None else rci)}"
        )
    head = [
        "pair a / b",
        "paired flights",
        "both completed",
        "a tracked better [%]",
        "median tracking-RMSE ratio a / b",
    ]
    return [*out, _table(head, rows)]


def _failures_section(table: pa.Table) -> list[str]:
    rows, more = failure_rows(table)
    if not rows:
        return ["<p>Every flight completed.</p>"]
    body = [
        f"<td class='num'>{r.flight}</td><td>{_esc(r.controller)}</td><td>{_esc(r.status)}</td>"
        f"<td class='message'>{_esc(r.message)}</td>"
        for r in rows
    ]
    total = len(rows) + more
    out = [
        f"<p>{total} flight{'s' if total != 1 else ''} (one row per flight and controller) did "
        "not complete.</p>",
        _table(["flight", "controller", "status", "message"], body),
    ]
    if more:
        out.append(
            f"<p>… and {more} more, not shown (all are in <code>flights.parquet</code>).</p>"
        )
    return out


def _cdf_figure(go: Any, data: dict[str, list[Any]], controllers: list[str]) -> Any:
    cdf = go.Figure()
    for j, c in enumerate(controllers):
        v = np.sort(_by(data, c, "tracking_rmse_m"))
        cdf.add_trace(
            go.Scatter(
                x=v,
                y=np.arange(1, v.size + 1) / max(v.size, 1),
                mode="lines",
                line={"shape": "hv", "color": _COLORS[j % len(_COLORS)]},
                name=c,
            )
        )
    cdf.update_layout(
        title="CDF of tracking RMSE (completed flights)",
        xaxis_title="tracking RMSE [m]",
        yaxis_title="fraction of completed flights",
        height=380,
        margin={"l": 60, "r": 20, "t": 60, "b": 50},
    )
    return cdf


def _parameter_figure(go: Any, g: ParameterGroups, controllers: list[str]) -> Any:
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=1, cols=2, horizontal_spacing=0.1)
    for j, c in enumerate(controllers):
        color = _COLORS[j % len(_COLORS)]
        fig.add_trace(
            go.Bar(
                x=g.labels,
                y=g.completed_pct[c],
                name=c,
                legendgroup=c,
                marker_color=color,
                customdata=list(zip(g.completed[c], g.flights[c], strict=True)),
                text=[f"{k}/{n}" for k, n in zip(g.completed[c], g.flights[c], strict=True)],
                textposition="outside",
                textfont={"size": 9},
                cliponaxis=False,
                hovertemplate="%{x}: %{customdata[0]} of %{customdata[1]} completed<extra>"
                + c
                + "</extra>",
            ),
            row=1,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x=g.labels,
                y=g.median_rmse[c],
                mode="lines+markers",
                name=c,
                legendgroup=c,
                showlegend=False,
                line={"color": color},
                customdata=[
                    [k, "–" if p is None else f"{p:.3f}"]
                    for k, p in zip(g.completed[c], g.p90_rmse[c], strict=True)
                ],
                hovertemplate="%{x}: median %{y:.3f} m, p90 %{customdata[1]} m over "
                "%{customdata[0]} completed<extra>" + c + "</extra>",
            ),
            row=1,
            col=2,
        )
    axis = f"{g.name} ({'bins of about equal counts' if g.binned else 'per value'})"
    fig.update_xaxes(title_text=axis, type="category")
    fig.update_yaxes(title_text="completed [%]", range=[0, 115], row=1, col=1)
    fig.update_yaxes(title_text="median tracking RMSE [m]", rangemode="tozero", row=1, col=2)
    fig.update_layout(
        title=f"completion (left) and median tracking RMSE of completed flights (right) "
        f"by {g.name}",
        barmode="group",
        height=360,
        margin={"l": 60, "r": 20, "t": 60, "b": 60},
        legend={"orientation": "h", "yanchor": "bottom", "y": 1.0, "x": 1.0, "xanchor": "right"},
    )
    return fig


def write_report(
    table: pa.Table,
    summary: dict[str, Any],
    controllers: list[str],
    title: str,
    path: Path,
    seed: int = 0,
) -> Path:
    """``report.html``: the verdict, the tables, the figures and the failures, on one page.

    The page holds, in order: the verdict; per controller the flights, the completed ones and
    the median and p90 tracking RMSE with bootstrap 95 % intervals (seeded with ``seed``); each
    pair's verdict and numbers; the CDF of tracking RMSE; completion and median RMSE against
    each varied parameter (one figure each); the flights that did not complete (at most
    :data:`~cadc.report.campaign_tables.FAILURES_SHOWN` rows); ``summary`` as JSON, folded.
    plotly.js is inlined once, so the page opens offline; it fits its window's width.

    Parameters
    ----------
    table : pyarrow.Table
        The campaign's table (``flights.parquet``), one row per flight and controller.
    summary : dict
        Its :func:`~cadc.campaign.summarize` document (with ``where`` and ``wall_time_s`` if
        the command line added them).
    controllers : list of str
        The controllers, in the campaign's order.
    title : str
        The page's title (the campaign's name).
    path : Path
        Where to write the page.
    seed : int
        Seed of the per-controller bootstraps (the campaign's seed).
    """
    import plotly.graph_objects as go
    import plotly.io as pio

    data = _data(table)
    figs = [_cdf_figure(go, data, controllers)]
    params = varied_columns(table)
    figs += [
        _parameter_figure(go, parameter_groups(table, p, controllers), controllers) for p in params
    ]
    plots = [
        "<div class='plot'>"
        + pio.to_html(
            f, include_plotlyjs=(i == 0), full_html=False, config=_PLOT_CONFIG, default_width="100%"
        )
        + "</div>"
        for i, f in enumerate(figs)
    ]
    n = summary["flights"]
    body = [
        f"<h1>{_esc(title)}</h1>",
        f"<p class='verdict'><b>{_esc(summary['verdict'])}</b></p>",
        f"<p>{n} flight{'s' if n != 1 else ''}, each flown by {', '.join(map(_esc, controllers))}"
        + (f"; flown on {_esc(summary['where'])}" if "where" in summary else "")
        + (f" in {summary['wall_time_s']:.1f} s" if "wall_time_s" in summary else "")
        + ".</p>",
        "<h2>Per controller</h2>",
        "<p>Tracking RMSE over the completed flights; in brackets, percentile-bootstrap 95 % "
        "intervals (resampling flights).</p>",
        _controller_table(controller_rows(table, controllers, seed)),
    ]
    if len(controllers) > 1:
        body += ["<h2>Paired comparisons</h2>", *_pairs_section(summary, controllers)]
        body.append(
            "<p>A flight that did not complete counts as an infinitely bad RMSE in the paired "
            "comparison, a tie as half a win; the ratio is over the flights both completed.</p>"
        )
    body += ["<h2>Tracking RMSE</h2>", plots[0]]
    if params:
        body += [
            "<h2>Against each varied parameter</h2>",
            '<p>The value drawn per flight (with <code>mode = "scale"</code>, the factor); '
            "a parameter with few distinct values is shown per value, a continuous one in bins "
            "of about equal counts.</p>",
            *plots[1:],
        ]
    body += ["<h2>Flights that did not complete</h2>", *_failures_section(table)]
    body += [
        "<h2>Raw summary</h2>",
        "<details><summary><code>summary.json</code></summary>"
        f"<pre>{html.escape(json.dumps(summary, indent=2), quote=False)}</pre></details>",
    ]
    page = (
        "<!DOCTYPE html>\n<html lang='en'>\n<head>\n<meta charset='utf-8'>\n"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>\n"
        f"<title>{_esc(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )
    path.write_text(page, encoding="utf-8")
    return path
