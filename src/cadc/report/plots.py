"""Figures after the paper's figures 3-10, and the observer figure the paper lacks.

Every function takes simulation results (and optionally an ``ax``) and draws on it; nothing in
cadc imports this module except the command line. Axes carry units, constraint bounds are drawn.
"""

from __future__ import annotations

import gc
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from cadc.sim.result import SimulationResult
from cadc.world import WindSettings

_COLORS = {
    "reference": "0.35",
    "plan": "tab:green",
    "chadc": "tab:blue",
    "hinf-integral": "tab:red",
    "se3": "tab:purple",
}
_LABELS = {"chadc": "CHADC", "hinf-integral": "integral H∞", "se3": "SE(3)"}


def _label(r: SimulationResult) -> str:
    return _LABELS.get(r.controller, r.controller)


def _new(ax: Axes | None, **kw: Any) -> tuple[Figure, Axes]:
    if ax is not None:
        return ax.figure, ax  # type: ignore[return-value]
    fig, ax = plt.subplots(figsize=kw.get("figsize", (7.0, 4.0)), constrained_layout=True)
    return fig, ax


def plot_attitude(
    r: SimulationResult,
    angle: str = "pitch",
    bound_deg: float | None = 45.0,
    ax: Axes | None = None,
) -> Figure:
    """Reference (MPC plan) and actual roll or pitch [deg] with the ±bound lines (figs 3-4)."""
    fig, ax = _new(ax)
    i = 7 if angle == "pitch" else 6
    ax.plot(
        r.t, np.degrees(r.x_ref[:, i]), "--", color=_COLORS["plan"], label=f"{angle} command (MPC)"
    )
    ax.plot(
        r.t,
        np.degrees(r.x[:, i]),
        color=_COLORS.get(r.controller, "k"),
        label=f"{angle} ({_label(r)})",
    )
    if bound_deg is not None:
        for b in (-bound_deg, bound_deg):
            ax.axhline(b, color="k", lw=0.8, ls=":")
        ax.text(r.t[-1], bound_deg, f" ±{bound_deg:g}° bound", va="bottom", ha="right", fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{angle} [deg]")
    ax.set_title(f"{r.scenario}: {angle} response")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_positions(
    results: Sequence[SimulationResult], axis: int = 0, ax: Axes | None = None
) -> Figure:
    """One position component [m] of several runs with their user references (fig 5)."""
    fig, ax = _new(ax)
    name = "xyz"[axis]
    for r in results:
        line = ax.plot(r.t, r.x[:, axis], label=f"{r.scenario} ({_label(r)})")[0]
        ax.plot(
            r.t,
            r.y_ref[:, axis],
            ":",
            color=line.get_color(),
            lw=1.0,
            label=f"{r.scenario} reference",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{name} [m] (NED)")
    ax.set_title(f"position responses, {name}")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_trajectory_3d(results: Sequence[SimulationResult]) -> Figure:
    """The flown paths in 3-D with the reference (fig 6); altitude up = -z."""
    fig = plt.figure(figsize=(7.0, 5.5), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    r0 = results[0]
    ax.plot(
        r0.y_ref[:, 0],
        r0.y_ref[:, 1],
        -r0.y_ref[:, 2],
        "--",
        color=_COLORS["reference"],
        label="reference",
    )
    for r in results:
        ax.plot(r.x[:, 0], r.x[:, 1], -r.x[:, 2], color=_COLORS.get(r.controller), label=_label(r))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("altitude -z [m]")
    ax.set_title(f"{r0.scenario}: 3-D trajectory")
    ax.legend(fontsize=8)
    return fig


def plot_trajectory_xy(results: Sequence[SimulationResult], ax: Axes | None = None) -> Figure:
    """Horizontal projection (fig 7): y east against x north."""
    fig, ax = _new(ax, figsize=(6.0, 5.5))
    r0 = results[0]
    ax.plot(r0.y_ref[:, 1], r0.y_ref[:, 0], "--", color=_COLORS["reference"], label="reference")
    for r in results:
        ax.plot(r.x[:, 1], r.x[:, 0], color=_COLORS.get(r.controller), label=_label(r))
    ax.set_xlabel("y east [m]")
    ax.set_ylabel("x north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{r0.scenario}: horizontal projection")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_components(results: Sequence[SimulationResult], events: Sequence[float] = ()) -> Figure:
    """x, y, z against time for each run with the reference (fig 8); disturbance changes marked."""
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True, constrained_layout=True)
    r0 = results[0]
    for i, ax in enumerate(axes):
        ax.plot(r0.t, r0.y_ref[:, i], "--", color=_COLORS["reference"], label="reference")
        for r in results:
            ax.plot(r.t, r.x[:, i], color=_COLORS.get(r.controller), label=_label(r))
        for te in events:
            ax.axvline(te, color="k", lw=0.6, ls=":")
        ax.set_ylabel(f"{'xyz'[i]} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title(f"{r0.scenario}: position components (dotted: disturbance changes)")
    axes[-1].set_xlabel("time [s]")
    return fig


def plot_inputs(r: SimulationResult) -> Figure:
    """Thrust [N] and pseudo-controls [rad/s^2], commanded and applied (figs 9-10)."""
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 8.0), sharex=True, constrained_layout=True)
    names = ["thrust u [N]", "u_φ [rad/s²]", "u_θ [rad/s²]", "u_ψ [rad/s²]"]
    for i, ax in enumerate(axes):
        ax.plot(r.t, r.u_cmd[:, i], color=_COLORS.get(r.controller), lw=0.9, label="commanded")
        ax.plot(
            r.t, r.u_applied[:, i], color="k", lw=0.6, ls="--", label="applied (after rotor limits)"
        )
        ax.set_ylabel(names[i])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{r.scenario}: control inputs under {_label(r)}")
    axes[-1].set_xlabel("time [s]")
    return fig


def plot_disturbance_estimate(r: SimulationResult) -> Figure:
    """The observer's estimate against the true lumped disturbance, all six channels."""
    fig, axes = plt.subplots(3, 2, figsize=(9.0, 7.0), sharex=True, constrained_layout=True)
    names = [
        "d_x [m/s²]",
        "d_y [m/s²]",
        "d_z [m/s²]",
        "d_φ [rad/s²]",
        "d_θ [rad/s²]",
        "d_ψ [rad/s²]",
    ]
    for i in range(6):
        ax = axes[i % 3, i // 3]
        ax.plot(r.t, r.d_true[:, i], color="k", lw=1.0, label="true")
        ax.plot(
            r.t, r.d_hat[:, i], color=_COLORS.get(r.controller), lw=0.9, ls="--", label="estimate"
        )
        ax.set_ylabel(names[i])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title("translational")
    axes[0, 1].set_title("rotational")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{r.scenario}: disturbance observer (eq. 38) vs true lumped disturbance")
    return fig


#: [dots per inch] of the PNG figures
DPI = 110


#: margins [in] of a grid of 2-D axes laid out by :func:`_fixed_layout`: the x tick labels and
#: label (bottom), the last x tick label's overhang (right), and a first guess for the y axes'
#: tick labels and label (left), which are then measured
_LEFT, _RIGHT, _BOTTOM, _TOP = 0.9, 0.25, 0.55, 0.15
#: [in] the height of an axes title, or of a figure's title, with its padding
_TITLE = 0.3
#: [in] between two rows of axes; a row above that shows its x tick labels needs the bottom
#: margin's room as well
_ROW_GAP = 0.15
#: [in] between the widest y axis and the edge (or the column to its left)
_PAD = 0.06


def _grid_axes(fig: Figure) -> list[tuple[Axes, int, int]] | None:
    """(axes, row, column) of each of ``fig``'s axes, or None unless they are one grid of 2-D
    axes, each in one cell."""
    cells, grids = [], set()
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        if spec is None or ax.name != "rectilinear":
            return None
        grids.add(id(spec.get_gridspec()))
        rows, cols = spec.rowspan, spec.colspan
        if len(rows) != 1 or len(cols) != 1:
            return None
        cells.append((ax, rows.start, cols.start))
    return cells if len(grids) == 1 else None


def _fixed_layout(fig: Figure) -> bool:
    """Lay a grid of 2-D axes out with set margins [in]; False (nothing done) for others.

    A layout engine measures every tick label, axis label, title and legend, twice, to fit
    the margins to them: a third of what a figure costs (``benchmarks/outputs.py``). cadc's
    figures have titles of one line and legends inside their axes, so every margin but the
    left is set in inches (:data:`_TOP` ...); on the left, the y axes' tick labels and labels
    (whose width depends on the data) are measured once, by matplotlib, and the columns are
    placed to fit them. The figure is then drawn once, when it is saved. ``tests/test_outputs``
    checks that every text of the figures lands inside the canvas, clear of the other axes.
    """
    cells = _grid_axes(fig)
    if not cells:
        return False
    spec = cells[0][0].get_subplotspec()
    assert spec is not None  # _grid_axes checked it
    nrows, ncols = spec.get_gridspec().get_geometry()
    width, height = fig.get_size_inches()

    def titled(row: int) -> bool:
        return any(ax.get_title() or ax.get_title(loc="left") for ax, r, _ in cells if r == row)

    def shows_x_labels(row: int) -> bool:
        return any(
            ax.xaxis.get_label_text() or any(t.get_visible() for t in ax.get_xticklabels())
            for ax, r, _ in cells
            if r == row
        )

    top = _TOP + _TITLE * titled(0) + _TITLE * (getattr(fig, "_suptitle", None) is not None)
    gap = max(
        (
            _ROW_GAP + _TITLE * titled(r) + (_BOTTOM - _TOP) * shows_x_labels(r - 1)
            for r in range(1, nrows)
        ),
        default=0.0,
    )
    cell_h = (height - _BOTTOM - top - gap * (nrows - 1)) / nrows
    with matplotlib.rc_context(
        {"figure.autolayout": False, "figure.constrained_layout.use": False}
    ):
        fig.set_layout_engine(None)

    def place(left: float, col_gap: float) -> None:
        cell_w = (width - left - _RIGHT - col_gap * (ncols - 1)) / ncols
        fig.subplots_adjust(
            left=left / width,
            right=1.0 - _RIGHT / width,
            bottom=_BOTTOM / height,
            top=1.0 - top / height,
            hspace=gap / cell_h,
            wspace=col_gap / cell_w,
        )

    place(_LEFT, _LEFT + _RIGHT)  # the heights are final: the y ticks the locator picks too
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    dpi = fig.dpi
    reach = [0.0] * ncols  # [in] how far each column's y axes reach left of their frames
    for ax, _, col in cells:
        box = ax.yaxis.get_tightbbox(renderer)
        if box is not None:
            reach[col] = max(reach[col], (ax.bbox.x0 - box.x0) / dpi)
    place(reach[0] + _PAD, max(reach[1:], default=0.0) + _PAD + _RIGHT)
    return True


def _settle(fig: Figure) -> None:
    """Lay ``fig`` out once, at the resolution it is saved at, and fix what the layout decided.

    A grid of 2-D axes gets fixed margins (:func:`_fixed_layout`): no layout pass at all.
    Other figures (3-D axes) keep their layout engine, run here once: ``savefig`` with an
    engine draws the figure once without rendering, only to run the layout, then draws it
    again; a legend at ``loc="best"`` searches all its lines' vertices for the emptiest corner
    at every pass. Here the layout runs once, each "best" legend is placed once and pinned where
    it went, and the engine is switched off, so ``savefig`` draws once, with the same pixels.
    """
    engine = fig.get_layout_engine()
    if engine is None:
        return
    fig.set_dpi(DPI)
    if _fixed_layout(fig):
        return
    engine.execute(fig)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    for ax in fig.axes:
        legend = ax.get_legend()
        # 0: "best"; a 3-D axes projects its lines only as it draws them: left to the draw
        if legend is None or getattr(legend, "_loc", None) != 0 or ax.name == "3d":
            continue
        box, anchor = legend.get_window_extent(renderer), legend.get_bbox_to_anchor()
        legend.set_loc(((box.x0 - anchor.x0) / anchor.width, (box.y0 - anchor.y0) / anchor.height))
    # no engine at all ("none" leaves a placeholder, for which savefig still draws twice)
    with matplotlib.rc_context(
        {"figure.autolayout": False, "figure.constrained_layout.use": False}
    ):
        fig.set_layout_engine(None)


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at :data:`DPI` and close it."""
    path = Path(path)
    _settle(fig)
    # zlib level 1: the same pixels, encoded in a third of the time, files ~15 % larger
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path


#: a figure of :func:`run_figures`: its file name, what draws it, and about what it costs
#: (relative): the costliest are drawn first, so that two processes sharing them end together
FigureJob = tuple[str, Callable[[], Figure], float]


def run_figure_jobs(
    r: SimulationResult, bound_deg: float, wind: WindSettings | None = None
) -> list[FigureJob]:
    """The figures ``cadc run`` writes for one run, in file order, not yet drawn.

    ``pitch``, ``roll``, ``position``, ``inputs``; ``disturbance`` when the controller
    estimates one; ``wind`` when the flight had wind (``wind``: the scenario's ``[wind]``):
    the wind felt and its spectrum against Dryden's (the series alone for a steady wind).
    """
    jobs: list[FigureJob] = [
        ("pitch.png", lambda: plot_attitude(r, "pitch", bound_deg), 1.0),
        ("roll.png", lambda: plot_attitude(r, "roll", bound_deg), 1.0),
        ("position.png", lambda: plot_components([r]), 1.6),
        ("inputs.png", lambda: plot_inputs(r), 1.6),
    ]
    if np.any(np.isfinite(r.d_hat)):
        jobs.append(("disturbance.png", lambda: plot_disturbance_estimate(r), 2.6))
    if wind is not None and np.any(r.wind != 0.0) and r.t.size >= 16:
        jobs.append(("wind.png", lambda: _wind_figure(r, wind), 2.0))
    return jobs


def _wind_figure(r: SimulationResult, wind: WindSettings) -> Figure:
    from cadc.models.wind import mean_wind_at, wind_airspeed
    from cadc.report.wind import plot_wind_series, wind_figure

    h = max(float(np.median(-r.x[:, 2])), 0.0)  # a typical height of the flight [m]
    mean = mean_wind_at(np.asarray(wind.mean, float), h, wind.shear == "log")
    if wind.turbulent:
        v = float(np.median(np.linalg.norm(r.x[:, 3:6] - mean, axis=1)))
        airspeed = wind_airspeed(np.array([v, 0.0, 0.0]), np.zeros(3), wind.min_airspeed)
        return wind_figure(r.t, r.wind, mean, wind.w20_mps, h, airspeed)
    fig, ax = plt.subplots()
    plot_wind_series(r.t, r.wind, ax=ax)
    return fig


def _taken(take: Callable[[], int], order: list[int]) -> Iterator[int]:
    while (rank := take()) < len(order):
        yield order[rank]


def run_figures(
    r: SimulationResult,
    out: Path,
    bound_deg: float,
    wind: WindSettings | None = None,
    take: Callable[[], int] | None = None,
) -> list[Path]:
    """Draw and save the figures of :func:`run_figure_jobs` into ``out``.

    ``take`` shares them with another process: each call returns the next number of a count
    the two share (0, 1, 2, ...), and the figure of that rank in the jobs' costs (costliest
    first) is drawn here, until the count passes the last; None draws all of them, in file
    order. Returns the paths of the figures drawn here, in file order.

    A closed figure is a web of reference cycles (artists, transforms, callbacks) that only the
    cyclic garbage collector frees: each is collected before the next is drawn, so the figures
    need the memory of the largest, not of all five. What existed before is frozen out of the
    collections (``gc.freeze``), so each walks only the figures' objects (milliseconds).
    """
    jobs = run_figure_jobs(r, bound_deg, wind)
    if take is None:
        picks: Iterator[int] = iter(range(len(jobs)))
    else:
        picks = _taken(take, sorted(range(len(jobs)), key=lambda i: -jobs[i][2]))
    ours = gc.get_freeze_count() == 0  # a caller's own freeze is left as it is
    if ours:
        gc.freeze()
    try:
        done = {}
        for i in picks:
            name, draw, _ = jobs[i]
            done[i] = save(draw(), Path(out) / name)
            gc.collect()
        return [done[i] for i in sorted(done)]
    finally:
        if ours:
            gc.unfreeze()
