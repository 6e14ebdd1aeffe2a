"""One self-contained ``report.html`` per flight, and one per ``cadc reproduce``.

The flight report holds the metrics table, interactive time series (position against its
references, attitude against its bound, inputs commanded and applied, disturbance against its
estimate, wind where the flight had some), the 3-D path and the scenario as TOML. Plotly draws the
plots; its JavaScript is inlined once, so the page opens offline. Each trace is decimated to at
most ``max_points`` samples (a stride; peaks narrower than the stride can be missed — the log holds
every step).
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cadc.indices import DIST_NAMES, INPUT_NAMES
from cadc.sim.logfile import decimation
from cadc.sim.result import SimulationResult, to_json

#: default most samples per trace sent to the browser
MAX_POINTS = 5000

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table.metrics { border-collapse: collapse; font-size: 0.9em; }
table.metrics td, table.metrics th { border: 1px solid #ddd; padding: 2px 8px; text-align: left; }
table.metrics td.num { text-align: right; font-family: monospace; }
pre { background: #f6f6f6; padding: 1em; overflow-x: auto; font-size: 0.85em; }
.status-bad { color: #b00; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; }
"""

_FLOWN, _PLAN, _USER, _BOUND = "#1f77b4", "#2ca02c", "#555555", "#000000"


def _metrics(result: SimulationResult) -> dict[str, Any]:
    m: Any = result.metrics
    return m.to_dict() if hasattr(m, "to_dict") else dict(m)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows += _flatten(value, f"{name}.")
        else:
            rows.append((name, value))
    return rows


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "null" if not math.isfinite(value) else f"{value:.6g}"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def metrics_table(metrics: Mapping[str, Any]) -> str:
    """An HTML table of (possibly nested) metrics, one row per leaf, keys joined with dots."""
    rows = []
    for name, value in _flatten(metrics):
        cls = (
            ' class="num"' if isinstance(value, int | float) and not isinstance(value, bool) else ""
        )
        rows.append(
            f"<tr><th>{html.escape(name)}</th><td{cls}>{html.escape(_fmt(value))}</td></tr>"
        )
    return '<table class="metrics">\n' + "\n".join(rows) + "\n</table>"


def _f32(a: Any) -> Any:
    """Single precision for the browser: half the bytes, far finer than a plot's pixels."""
    return np.asarray(a, dtype=np.float32)


def _line(go: Any, t: Any, y: Any, name: str, color: str, dash: str = "solid", **kw: Any) -> Any:
    line = {"color": color, "dash": dash}
    return go.Scatter(x=_f32(t), y=_f32(y), name=name, mode="lines", line=line, **kw)


def _figures(result: SimulationResult, bound_deg: float | None) -> list[tuple[str, Any]]:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    r = result
    t = r.t
    figs: list[tuple[str, Any]] = []

    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for i, axis in enumerate("xyz"):
        show = i == 0
        fig.add_trace(
            _line(go, t, r.x[:, i], "flown", _FLOWN, legendgroup="f", showlegend=show),
            row=i + 1,
            col=1,
        )
        fig.add_trace(
            _line(
                go, t, r.x_ref[:, i], "MPC plan", _PLAN, "dash", legendgroup="p", showlegend=show
            ),
            row=i + 1,
            col=1,
        )
        fig.add_trace(
            _line(
                go,
                t,
                r.y_ref[:, i],
                "user reference",
                _USER,
                "dot",
                legendgroup="u",
                showlegend=show,
            ),
            row=i + 1,
            col=1,
        )
        fig.update_yaxes(title_text=f"{axis} [m]", row=i + 1, col=1)
    fig.update_xaxes(title_text="time [s]", row=3, col=1)
    fig.update_layout(height=650, title="position (NED) against the plan and the user reference")
    figs.append(("Position", fig))

    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        show = i == 0
        fig.add_trace(
            _line(
                go, t, np.degrees(r.x[:, 6 + i]), "flown", _FLOWN, legendgroup="f", showlegend=show
            ),
            row=i + 1,
            col=1,
        )
        fig.add_trace(
            _line(
                go,
                t,
                np.degrees(r.x_ref[:, 6 + i]),
                "MPC plan",
                _PLAN,
                "dash",
                legendgroup="p",
                showlegend=show,
            ),
            row=i + 1,
            col=1,
        )
        if bound_deg is not None and i < 2:
            for b in (-bound_deg, bound_deg):
                fig.add_trace(
                    _line(
                        go,
                        [t[0], t[-1]],
                        [b, b],
                        f"±{bound_deg:g}° bound (max_tilt_deg)",
                        _BOUND,
                        "dot",
                        legendgroup="b",
                        showlegend=show and b > 0,
                    ),
                    row=i + 1,
                    col=1,
                )
        fig.update_yaxes(title_text=f"{name} [deg]", row=i + 1, col=1)
    fig.update_xaxes(title_text="time [s]", row=3, col=1)
    fig.update_layout(height=650, title="attitude against its bound")
    figs.append(("Attitude", fig))

    units = ("N", "rad/s²", "rad/s²", "rad/s²")
    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.035)
    for i, name in enumerate(INPUT_NAMES):
        show = i == 0
        fig.add_trace(
            _line(go, t, r.u_cmd[:, i], "commanded", _FLOWN, legendgroup="c", showlegend=show),
            row=i + 1,
            col=1,
        )
        fig.add_trace(
            _line(
                go,
                t,
                r.u_applied[:, i],
                "applied (after rotor limits)",
                "#d62728",
                "dash",
                legendgroup="a",
                showlegend=show,
            ),
            row=i + 1,
            col=1,
        )
        fig.update_yaxes(title_text=f"{name} [{units[i]}]", row=i + 1, col=1)
    fig.update_xaxes(title_text="time [s]", row=4, col=1)
    fig.update_layout(height=800, title="inputs: commanded and applied")
    figs.append(("Inputs", fig))

    has_est = bool(np.any(np.isfinite(r.d_hat)))
    fig = make_subplots(
        rows=3,
        cols=2,
        shared_xaxes=True,
        vertical_spacing=0.06,
        subplot_titles=[f"{n} [{'m/s²' if k < 3 else 'rad/s²'}]" for k, n in enumerate(DIST_NAMES)],
    )
    for i in range(6):
        row, col, show = i % 3 + 1, i // 3 + 1, i == 0
        fig.add_trace(
            _line(
                go,
                t,
                r.d_true[:, i],
                "true lumped disturbance",
                _USER,
                legendgroup="t",
                showlegend=show,
            ),
            row=row,
            col=col,
        )
        if has_est:
            fig.add_trace(
                _line(
                    go,
                    t,
                    r.d_hat[:, i],
                    "observer estimate",
                    _FLOWN,
                    "dash",
                    legendgroup="e",
                    showlegend=show,
                ),
                row=row,
                col=col,
            )
    fig.update_layout(
        height=650,
        title="disturbance against its estimate"
        + ("" if has_est else " (no observer in this controller)"),
    )
    figs.append(("Disturbance", fig))

    wind = getattr(r, "wind", None)
    if isinstance(wind, np.ndarray) and wind.ndim == 2 and np.any(np.nan_to_num(wind) != 0.0):
        fig = go.Figure()
        for i, name in enumerate(("wind_n", "wind_e", "wind_d")):
            fig.add_trace(go.Scatter(x=_f32(t), y=_f32(wind[:, i]), name=name, mode="lines"))
        fig.update_layout(height=350, title="wind at the vehicle [m/s]", xaxis_title="time [s]")
        figs.append(("Wind", fig))

    fig = go.Figure()
    for arr, name, line in (
        (r.x, "flown", {"color": _FLOWN, "width": 4}),
        (r.x_ref, "MPC plan", {"color": _PLAN, "width": 2}),
        (r.y_ref, "user reference", {"color": _USER, "width": 2, "dash": "dot"}),
    ):
        xyz = _f32(arr[:, :3])
        fig.add_trace(
            go.Scatter3d(x=xyz[:, 0], y=xyz[:, 1], z=-xyz[:, 2], mode="lines", name=name, line=line)
        )
    fig.update_layout(
        height=650,
        title="3-D path (altitude up = −z)",
        scene={
            "xaxis_title": "x north [m]",
            "yaxis_title": "y east [m]",
            "zaxis_title": "altitude −z [m]",
            "aspectmode": "data",
        },
    )
    figs.append(("3-D path", fig))
    return figs


def _page(title: str, body: Sequence[str]) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def _write_atomic(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def flight_report_html(
    result: SimulationResult,
    scenario_toml: str | None = None,
    bound_deg: float | None = None,
    max_points: int = MAX_POINTS,
) -> str:
    """The flight report as one HTML string (plotly.js inlined once).

    Parameters
    ----------
    result : SimulationResult
    scenario_toml : str, optional
        The scenario that produced the flight, shown verbatim.
    bound_deg : float, optional
        The MPC's tilt bound ``max_tilt_deg`` [deg], drawn on roll and pitch.
    max_points : int
        Most samples per trace (the series are decimated by a stride to stay under it).
    """
    import plotly.io as pio

    metrics = _metrics(result)
    view = result.decimated(decimation(len(result.t), max_points))
    body = [
        f"<h1>cadc flight report: {html.escape(result.scenario)} "
        f"({html.escape(result.controller)})</h1>"
    ]
    status = str(metrics.get("status", result.status.value))
    cls = "" if result.ok else ' class="status-bad"'
    msg = f": {html.escape(result.message)}" if result.message not in ("", status) else ""
    body.append(
        f"<p>Status: <span{cls}>{html.escape(status)}</span>{msg}. {len(result.t)} inner steps "
        f"over {result.duration_s:g} s; the plots show one step in "
        f"{decimation(len(result.t), max_points)}.</p>"
    )
    body.append("<h2>Metrics</h2>")
    body.append(metrics_table(metrics))
    for i, (name, fig) in enumerate(_figures(view, bound_deg)):
        body.append(f"<h2>{html.escape(name)}</h2>")
        body.append(
            pio.to_html(
                fig, full_html=False, include_plotlyjs=i == 0, config={"displaylogo": False}
            )
        )
    if scenario_toml is not None:
        body.append("<h2>Scenario</h2>")
        body.append(f"<pre>{html.escape(scenario_toml, quote=False)}</pre>")
    return _page(f"cadc: {result.scenario}", body)


def write_flight_report(
    result: SimulationResult,
    path: str | os.PathLike[str],
    scenario_toml: str | None = None,
    bound_deg: float | None = None,
    max_points: int = MAX_POINTS,
) -> Path:
    """Write :func:`flight_report_html` to ``path`` (``report.html``); returns the path."""
    text = flight_report_html(result, scenario_toml, bound_deg, max_points)
    return _write_atomic(Path(path), text)


def write_summary_report(
    figures: Sequence[str | os.PathLike[str]],
    summary: Mapping[str, Any],
    path: str | os.PathLike[str],
    title: str = "cadc reproduce",
    captions: Mapping[str, str] | None = None,
) -> Path:
    """One page with PNG figures (embedded as base64) and the summary's metrics per run.

    Parameters
    ----------
    figures : paths of PNG files, shown in order under their file names (or ``captions[name]``)
    summary : run key -> metrics mapping (other values are shown as JSON at the end)
    """
    body = [f"<h1>{html.escape(title)}</h1>", "<h2>Summary</h2>"]
    runs = {k: v for k, v in summary.items() if isinstance(v, Mapping) and "status" in v}
    if runs:
        keys = [k for k, _ in _flatten(next(iter(runs.values())))]
        head = "".join(f"<th>{html.escape(k)}</th>" for k in runs)
        rows = []
        for key in keys:
            cells = []
            for m in runs.values():
                value: Any = m
                for part in key.split("."):
                    value = value.get(part) if isinstance(value, Mapping) else None
                cells.append(f'<td class="num">{html.escape(_fmt(value))}</td>')
            rows.append(f"<tr><th>{html.escape(key)}</th>{''.join(cells)}</tr>")
        body.append(
            f'<table class="metrics"><tr><th>metric</th>{head}</tr>\n'
            + "\n".join(rows)
            + "</table>"
        )
    rest = {k: v for k, v in summary.items() if k not in runs}
    if rest:
        body.append(f"<pre>{html.escape(to_json(rest))}</pre>")
    body.append("<h2>Figures</h2>")
    for fig_path in figures:
        p = Path(fig_path)
        data = base64.b64encode(p.read_bytes()).decode("ascii")
        caption = (captions or {}).get(p.name, p.name)
        body.append(
            f'<figure><img alt="{html.escape(p.name)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    return _write_atomic(Path(path), _page(title, body))


def scenario_to_toml(scenario: Any) -> str:
    """The validated scenario as TOML, every default filled in (it loads back to the same)."""
    import tomli_w

    return tomli_w.dumps(scenario.model_dump(mode="json", exclude_none=True))
