"""``flight.mp4`` / ``flight.gif``: the flight drawn frame by frame (matplotlib Agg, ffmpeg).

Each frame shows the vehicle (its body axes and four rotors, drawn enlarged so that it can be
seen against the whole path), the path flown so far, the plan ahead (the MPC's reference-state
positions over the next ``plan_ahead_s`` seconds, from the log), the user's reference, and arrows
for the disturbance force in the world frame (mass × the true lumped translational disturbance)
and for the wind where the flight had some. Frames are encoded as they are drawn (imageio-ffmpeg
ships the encoder), so memory does not grow with the number of frames.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.models.rotation import rotation_matrix
from cadc.sim.result import SimulationResult

ANIMATION_FORMATS: tuple[str, ...] = ("mp4", "gif")
#: the rotors' colour; nothing else in a frame uses it (the tests look for it)
ROTOR_COLOR = "#ff7f0e"
_BODY_AXIS_COLORS = ("#d62728", "#2ca02c", "#1f3fbf")
_PATH_COLOR, _PLAN_COLOR, _REF_COLOR = "0.15", "#17becf", "0.6"
_DIST_COLOR, _WIND_COLOR = "#9467bd", "#8c564b"


@dataclass(frozen=True)
class Animation:
    """What :func:`write_animation` wrote.

    Attributes
    ----------
    path : the file; frames : number of frames; fps : frames per second;
    size : (width, height) [px]; times : (frames,) flight time of each frame [s];
    vehicle_px : (frames, 2) the vehicle's centre in each frame, (column, row) from the top left.
    """

    path: Path
    frames: int
    fps: float
    size: tuple[int, int]
    times: FloatArray
    vehicle_px: FloatArray


def _format(path: Path, fmt: str | None) -> str:
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in ANIMATION_FORMATS:
        raise ConfigError(
            f"animation format: expected one of {', '.join(ANIMATION_FORMATS)} (or a file name "
            f"ending .mp4 or .gif), got {fmt or path.name!r}"
        )
    return fmt


def _rotor_offsets(arm: float) -> FloatArray:
    """(4, 3) rotor centres in the body frame [m], from the mixing matrix after eq. (2)."""
    return np.array([[-arm, 0.0, 0.0], [0.0, arm, 0.0], [arm, 0.0, 0.0], [0.0, -arm, 0.0]])


def _to_plot(p: FloatArray) -> FloatArray:
    """NED -> plotted (north, east, altitude up)."""
    q = np.array(p, dtype=float, copy=True)
    q[..., 2] *= -1.0
    return q


def _arrow(line: Any, tip: Any, p: FloatArray, vec: FloatArray, scale: float) -> None:
    """Point ``line`` from ``p`` along the NED vector ``vec`` × ``scale`` (hidden if not finite)."""
    if scale and np.all(np.isfinite(vec)):
        end = p + _to_plot(vec) * scale
        line.set_data_3d(*np.stack([p, end]).T)
        tip.set_data_3d([end[0]], [end[1]], [end[2]])
    else:
        line.set_data_3d([], [], [])
        tip.set_data_3d([], [], [])


def write_animation(
    result: SimulationResult,
    path: str | os.PathLike[str],
    fmt: str | None = None,
    fps: float = 20.0,
    seconds: float | None = None,
    plan_ahead_s: float = 3.0,
    mass: float = 0.5,
    arm_length: float = 0.22,
    size_px: tuple[int, int] = (800, 608),
) -> Animation:
    """Draw and encode the flight.

    Parameters
    ----------
    result : SimulationResult
    path : output file (``flight.mp4`` or ``flight.gif``)
    fmt : "mp4" or "gif"; None takes it from the suffix of ``path``
    fps : frames per second of the video
    seconds : length of the video [s]; None: the flight's duration, at most 20 s. The flight is
        sampled evenly, so a 600 s flight in a 20 s video plays at 30× real time.
    plan_ahead_s : how far ahead the plan is drawn [s]
    mass : vehicle mass [kg] (force = mass × lumped disturbance); arm_length : [m]
    size_px : (width, height) of a frame [px]; multiples of 16 suit the mp4 encoder

    Returns
    -------
    Animation
    """
    import imageio_ffmpeg
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import proj3d
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    path = Path(path)
    kind = _format(path, fmt)
    if not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"animation fps: expected a positive number, got {fps!r}")
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"animation seconds: expected a positive number, got {seconds!r}")
    if len(result.t) < 2:
        raise ConfigError("animation: the flight has fewer than two steps; nothing to animate")
    r = result
    t = r.t
    duration = float(t[-1] - t[0])
    video_s = min(duration, 20.0) if seconds is None else float(seconds)
    n_frames = max(1, round(video_s * fps))
    times = np.linspace(t[0], t[-1], n_frames)
    idx = np.clip(np.searchsorted(t, times), 0, len(t) - 1)
    dt = duration / max(1, len(t) - 1)

    flown = _to_plot(r.x[:, :3])
    plan = _to_plot(r.x_ref[:, :3])
    user = _to_plot(r.y_ref[:, :3])
    everything = np.concatenate([flown, plan, user])
    everything = everything[np.all(np.isfinite(everything), axis=1)]
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = float(max(np.max(hi - lo), 1.0))
    centre = (lo + hi) / 2
    half = np.maximum((hi - lo) / 2, 0.25 * span) + 0.05 * span
    lo, hi = centre - half, centre + half
    arm = max(arm_length, 0.06 * span)  # drawn enlarged
    rotor_r = 0.45 * arm

    force = mass * r.d_true[:, :3]
    fmax = float(np.nanmax(np.linalg.norm(force, axis=1))) if np.any(np.isfinite(force)) else 0.0
    f_scale = 0.25 * span / fmax if fmax > 0 else 0.0
    wind = getattr(r, "wind", None)
    has_wind = isinstance(wind, np.ndarray) and wind.ndim == 2 and bool(np.any(np.nan_to_num(wind)))
    w_scale = 0.0
    if has_wind:
        assert isinstance(wind, np.ndarray)
        wmax = float(np.nanmax(np.linalg.norm(wind[:, :3], axis=1)))
        w_scale = 0.25 * span / wmax if wmax > 0 else 0.0

    dpi = 100
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.95)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("altitude −z [m]")
    ax.view_init(elev=25, azim=-60)
    title = fig.suptitle("", fontsize=10)

    step = max(1, len(t) // 4000)  # the path drawn from at most ~4000 points
    ax.plot(*user[::step].T, ls=":", color=_REF_COLOR, lw=1.0, label="user reference")
    (path_line,) = ax.plot([], [], [], color=_PATH_COLOR, lw=1.2, label="flown")
    (plan_line,) = ax.plot(
        [], [], [], color=_PLAN_COLOR, lw=2.0, ls="--", label=f"plan ahead ({plan_ahead_s:g} s)"
    )
    axis_lines = [ax.plot([], [], [], color=c, lw=2.0)[0] for c in _BODY_AXIS_COLORS]
    arm_lines = [ax.plot([], [], [], color="k", lw=2.0)[0] for _ in range(2)]
    disc = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    circle = np.stack([np.cos(disc), np.sin(disc), np.zeros_like(disc)], axis=1) * rotor_r
    rotors = Poly3DCollection(
        [circle] * 4,
        facecolor=ROTOR_COLOR,
        edgecolor=ROTOR_COLOR,
        label="rotors (vehicle drawn enlarged)",
    )
    ax.add_collection3d(rotors)
    (dist_line,) = ax.plot(
        [], [], [], color=_DIST_COLOR, lw=2.5, label="disturbance force" if f_scale else None
    )
    (dist_tip,) = ax.plot([], [], [], "o", color=_DIST_COLOR, ms=4)
    (wind_line,) = ax.plot([], [], [], color=_WIND_COLOR, lw=2.5, label="wind" if w_scale else None)
    (wind_tip,) = ax.plot([], [], [], "o", color=_WIND_COLOR, ms=4)
    ax.legend(loc="upper left", fontsize=7)
    offsets = _rotor_offsets(arm)
    flip = np.diag([1.0, 1.0, -1.0])
    ahead = max(1, round(plan_ahead_s / dt)) if dt > 0 else 1

    vehicle_px = np.zeros((n_frames, 2))
    width, height = size_px
    if kind == "mp4":
        encoder: dict[str, Any] = {"codec": "libx264", "pix_fmt_out": "yuv420p", "quality": 7}
    else:  # a palette per frame: exact colours, and nothing buffered across frames
        encoder = {
            "codec": "gif",
            "pix_fmt_out": "pal8",
            "output_params": [
                "-vf",
                "split[a][b];[a]palettegen=stats_mode=single[p];[b][p]paletteuse=new=1",
            ],
        }
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (width, height),
            fps=fps,
            macro_block_size=1,
            ffmpeg_log_level="error",
            **encoder,
        )
        writer.send(None)
        try:
            for f, i in enumerate(idx):
                p = flown[i]
                att = r.x[i, 6:9]
                R = flip @ rotation_matrix(att) @ flip if np.all(np.isfinite(att)) else np.eye(3)
                path_line.set_data_3d(*flown[: i + 1 : step].T)
                plan_line.set_data_3d(*plan[i : i + ahead : max(1, ahead // 200)].T)
                for k, line in enumerate(axis_lines):
                    line.set_data_3d(*np.stack([p, p + R[:, k] * 1.4 * arm]).T)
                world_rotors = p + offsets @ R.T
                for k, line in enumerate(arm_lines):
                    line.set_data_3d(*np.stack([world_rotors[k], world_rotors[k + 2]]).T)
                rotors.set_verts([p + (o + circle) @ R.T for o in offsets])
                _arrow(dist_line, dist_tip, p, force[i], f_scale)
                if wind is not None:
                    _arrow(wind_line, wind_tip, p, wind[i, :3], w_scale)
                title.set_text(f"{r.scenario} ({r.controller})   t = {t[i]:6.2f} s")
                canvas.draw()
                xs, ys, _ = proj3d.proj_transform(p[0], p[1], p[2], ax.get_proj())
                px, py = ax.transData.transform((xs, ys))
                vehicle_px[f] = (px, height - py)
                writer.send(np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[:, :, :3]))
        finally:
            writer.close()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return Animation(path, n_frames, float(fps), (width, height), times, vehicle_px)
