"""The wind a flight felt: its time series, and its spectrum against the Dryden spectrum."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from scipy.signal import welch

from cadc._typing import FloatArray
from cadc.errors import ShapeError
from cadc.models.wind import dryden_parameters, dryden_psd

__all__ = ["plot_wind_series", "plot_wind_spectrum", "to_mean_wind_axes", "wind_figure"]

_LABELS = ("north", "east", "down")
_AXES = ("u", "v", "w")


def _check(t: FloatArray, wind: FloatArray) -> tuple[FloatArray, FloatArray]:
    t = np.asarray(t, dtype=float)
    wind = np.asarray(wind, dtype=float)
    if t.ndim != 1 or wind.shape != (t.size, 3):
        raise ShapeError(f"t, wind: expected (n,) and (n, 3), got {t.shape} and {wind.shape}")
    return t, wind


def plot_wind_series(t: FloatArray, wind: FloatArray, ax: Axes | None = None) -> Axes:
    """The wind at the vehicle against time (the log's ``wind_n``, ``wind_e``, ``wind_d``).

    Parameters
    ----------
    t : (n,) ndarray — time [s]
    wind : (n, 3) ndarray — wind at the vehicle, NED [m/s]
    ax : matplotlib Axes, optional
    """
    t, wind = _check(t, wind)
    if ax is None:
        _, ax = plt.subplots()
    for i, name in enumerate(_LABELS):
        ax.plot(t, wind[:, i], lw=0.8, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("wind at the vehicle [m/s]")
    ax.legend(loc="upper right")
    ax.grid(True, alpha=0.3)
    return ax


def to_mean_wind_axes(wind: FloatArray, mean_wind: FloatArray) -> FloatArray:
    """NED turbulence (n, 3) -> mean-wind axes u, v, w (u along the mean's horizontal part)."""
    hn = float(np.hypot(mean_wind[0], mean_wind[1]))
    c, s = (mean_wind[0] / hn, mean_wind[1] / hn) if hn > 0.0 else (1.0, 0.0)
    w = np.asarray(wind, dtype=float)
    return np.column_stack([c * w[:, 0] + s * w[:, 1], -s * w[:, 0] + c * w[:, 1], w[:, 2]])


def plot_wind_spectrum(
    t: FloatArray,
    wind: FloatArray,
    mean_wind: FloatArray,
    w20: float,
    height_m: float,
    airspeed: float,
    ax: Axes | None = None,
    nperseg: int | None = None,
) -> Axes:
    """Welch spectra of the turbulence felt, in mean-wind axes, against the analytic Dryden ones.

    The turbulence is the wind less its sample mean. The analytic curves use the scales at one
    height and one airspeed (a flight's typical values): exact for a flight at constant height
    and airspeed, a guide otherwise.

    Parameters
    ----------
    t : (n,) ndarray — uniformly spaced time [s]
    wind : (n, 3) ndarray — wind at the vehicle, NED [m/s]
    mean_wind : (3,) ndarray — NED [m/s] (sets the mean-wind axes)
    w20 : float — turbulence intensity [m/s]
    height_m : float — height above ground for the analytic scales [m]
    airspeed : float — V for the analytic spectra [m/s] (floored as in the flight)
    ax : matplotlib Axes, optional
    nperseg : int, optional — Welch segment length (default: n / 8, at most 2**16)
    """
    t, wind = _check(t, wind)
    if t.size < 16:
        raise ShapeError(f"t: need at least 16 samples for a spectrum, got {t.size}")
    if ax is None:
        _, ax = plt.subplots()
    fs = 1.0 / float(np.mean(np.diff(t)))
    turb = to_mean_wind_axes(wind - wind.mean(axis=0), np.asarray(mean_wind, float))
    seg = nperseg or int(min(2**16, max(16, t.size // 8)))
    par = dryden_parameters(height_m, w20)
    for i, name in enumerate(_AXES):
        f, P = welch(turb[:, i], fs=fs, nperseg=seg)
        keep = f > 0
        (line,) = ax.loglog(f[keep], P[keep], lw=0.8, label=f"{name} (Welch)")
        ax.loglog(
            f[keep],
            dryden_psd(f[keep], par[i], par[3 + i], airspeed, name),
            "--",
            color=line.get_color(),
            lw=1.2,
            label=f"{name} Dryden, sigma {par[i]:.2f} m/s, L {par[3 + i]:.1f} m",
        )
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [(m/s)^2/Hz]")
    ax.legend(loc="lower left", fontsize="small")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def wind_figure(
    t: FloatArray,
    wind: FloatArray,
    mean_wind: FloatArray,
    w20: float,
    height_m: float,
    airspeed: float,
    **kwargs: Any,
) -> Figure:
    """Both panels in one figure: :func:`plot_wind_series` above :func:`plot_wind_spectrum`."""
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 8), constrained_layout=True)
    plot_wind_series(t, wind, ax=a)
    plot_wind_spectrum(t, wind, mean_wind, w20, height_m, airspeed, ax=b, **kwargs)
    return fig
