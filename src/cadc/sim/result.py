"""The result of a closed-loop run: time series, status, MPC statistics and metrics."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cadc._typing import FloatArray, IntArray
from cadc.indices import DIST_NAMES, PHI, PSI, THETA
from cadc.sim.logfile import log_columns, write_csv, write_log
from cadc.sim.metrics import Metrics

__all__ = ["SimStatus", "SimulationResult", "StepLog", "log_columns", "to_json"]


class SimStatus(enum.Enum):
    COMPLETED = "completed"
    DIVERGED = "diverged"
    NON_FINITE = "non_finite_state"
    BEYOND_AUTHORITY = "beyond_authority"  # diverged with the rotors saturated: see the message


class StepLog(NamedTuple):
    """Preallocated per-step arrays that both engines write into (one row per inner step).

    A named tuple of arrays, so the compiled loop takes it as one argument.
    """

    x: FloatArray
    x_ref: FloatArray
    u_cmd: FloatArray
    u_applied: FloatArray
    d_true: FloatArray
    d_hat: FloatArray
    ref_accel: FloatArray
    flags: IntArray
    wind: FloatArray
    meas: FloatArray
    rotor_speed: FloatArray

    @classmethod
    def empty(cls, n: int, sensing: bool = True, reuse: StepLog | None = None) -> StepLog:
        """The log of ``n`` steps, NaN where a step leaves no entry (``flags`` and ``wind``: 0).

        ``reuse``: a log of the same length and layout to refill in place and return (what a
        campaign's worker does between flights; the flight that held it must be done with it).

        ``sensing`` False (the flight has no sensor model: the controllers measure the true
        state): ``meas`` *is* ``x``, one array, instead of a copy equal to it bit for bit.
        ``wind`` is allocated zeroed and untouched; a flight without wind never writes it, so
        its pages are never made resident.
        """
        if reuse is not None and reuse.x.shape[0] == n and (reuse.meas is not reuse.x) == sensing:
            for name in cls._fields:  # the same arrays, refilled: no new pages per flight
                if name != "meas" or sensing:
                    getattr(reuse, name).fill(0 if name in ("flags", "wind") else np.nan)
            return reuse
        nan = lambda *shape: np.full(shape, np.nan)  # noqa: E731
        x = nan(n, 12)
        return cls(
            x, nan(n, 12), nan(n, 4), nan(n, 4), nan(n, 6), nan(n, 6), nan(n, 3),
            np.zeros(n, dtype=np.int64), np.zeros((n, 3)), nan(n, 12) if sensing else x,
            nan(n, 4),
        )  # fmt: skip

    def blocks(self, t: FloatArray) -> list[np.ndarray]:
        """The arrays behind the log's columns (:func:`log_columns`), in order, with the steps'
        times ``t``: the one place that order is written."""
        return [t, self.x, self.x_ref, self.u_cmd, self.u_applied, self.d_true, self.d_hat,
                self.wind, self.meas, self.rotor_speed, self.flags]  # fmt: skip


@dataclass
class SimulationResult:
    """Everything a run produced. Arrays have one row per inner step that was run.

    Attributes
    ----------
    scenario, controller : str
        The scenario's name and the inner loop flown.
    status : SimStatus
        How the run ended; ``message`` says why when it did not complete.
    message : str
        Empty for a completed run.
    t : (k,) ndarray
        [s] time of each step.
    x, x_ref : (k, 12) ndarray
        State and reference state (cadc's state layout).
    u_cmd, u_applied : (k, 4) ndarray
        Commanded input and the input the rotors applied (eq. 5 layout).
    d_true, d_hat : (k, 6) ndarray
        Lumped disturbance and its estimate (NaN without an observer).
    y_ref : (k, 4) ndarray
        The user's reference [m, rad].
    ref_accel : (k, 3) ndarray
        [m/s^2] the plan's acceleration.
    flags : (k,) int ndarray
        Bitmask of :class:`cadc.flags.StepFlag`.
    wind : (k, 3) ndarray
        [m/s] NED wind at the vehicle.
    x_meas : (k, 12) ndarray
        What the controllers measured (NaN where missing; the same array as ``x`` in a flight
        without a sensor model, where they measure the truth).
    rotor_speeds : (k, 4) ndarray
        [rad/s] actual rotor speeds.
    mpc_solve_times_s : ndarray
        [s] wall time of each re-plan.
    mpc_failures : int
        Re-plans that failed.
    mpc_events : list of (float, str, str)
        (time [s], status, detail) of each re-plan that gave no fresh optimal plan.
    wall_time_s, duration_s : float
        [s] wall time of the run and simulated time flown.
    metrics : Metrics
        :class:`~cadc.sim.metrics.Metrics`.
    """

    scenario: str
    controller: str
    status: SimStatus
    message: str
    t: FloatArray
    x: FloatArray
    x_ref: FloatArray
    u_cmd: FloatArray
    u_applied: FloatArray
    d_true: FloatArray
    d_hat: FloatArray
    y_ref: FloatArray
    ref_accel: FloatArray
    flags: IntArray
    wind: FloatArray
    x_meas: FloatArray
    rotor_speeds: FloatArray
    mpc_solve_times_s: FloatArray
    mpc_failures: int
    mpc_events: list[tuple[float, str, str]]
    wall_time_s: float
    duration_s: float
    metrics: Metrics

    @property
    def ok(self) -> bool:
        return self.status is SimStatus.COMPLETED

    def decimated(self, every: int) -> SimulationResult:
        """This result at every ``every``-th inner step: the arrays are views, not copies.

        Parameters
        ----------
        every : int
            Keep one step in ``every`` (1 or less: this result).
        """
        if every <= 1:
            return self
        n = len(self.t)
        per_step: dict[str, Any] = {
            f.name: v[::every]
            for f in dataclasses.fields(self)
            if f.name != "mpc_solve_times_s"
            and isinstance(v := getattr(self, f.name), np.ndarray)
            and v.ndim >= 1
            and len(v) == n
        }
        return dataclasses.replace(self, **per_step)

    def log_blocks(self) -> list[np.ndarray]:
        """The arrays behind the log's columns, in :func:`log_columns` order (no copies)."""
        steps = StepLog(
            self.x, self.x_ref, self.u_cmd, self.u_applied, self.d_true, self.d_hat,
            self.ref_accel, self.flags, self.wind, self.x_meas, self.rotor_speeds,
        )  # fmt: skip
        return steps.blocks(self.t)

    def log_array(self) -> FloatArray:
        """(k, 65) the rows of ``log.csv`` (a copy; the writers use :meth:`log_blocks`)."""
        return np.column_stack([b.astype(float, copy=False) for b in self.log_blocks()])

    def write_csv(self, path: str | Path, every: int = 1) -> None:
        """Write ``log.csv``: one row per inner step (docs/reference/cli.md).

        Parameters
        ----------
        path : str or Path
            The file to write.
        every : int
            Write every ``every``-th step only.
        """
        write_csv(self, path, every)

    def write_log(self, path: str | Path, fmt: str | None = None, every: int = 1) -> Path:
        """Write ``log.parquet`` or ``log.csv``.

        Parameters
        ----------
        path : str or Path
            The file to write.
        fmt : {"parquet", "csv"}, optional
            None: from the suffix of ``path``.
        every : int
            Write every ``every``-th step only.

        Returns
        -------
        Path
            The file written.
        """
        return write_log(self, path, fmt, every)

    def write_metrics(self, path: str | Path) -> None:
        """Write ``metrics.json`` (strict JSON: a non-finite value is written as null).

        Parameters
        ----------
        path : str or Path
            The file to write.
        """
        Path(path).write_text(to_json(self.metrics.to_dict()) + "\n", encoding="utf-8")

    def plot(self, fig: Any = None) -> Any:
        """A quick look at the run (matplotlib): position against plan and reference, attitude
        against its reference, thrust, and the lumped disturbance against its estimate.

        Parameters
        ----------
        fig : matplotlib Figure, optional — drawn into (cleared first); a new one otherwise

        Returns
        -------
        matplotlib Figure
        """
        import matplotlib.pyplot as plt

        if fig is None:
            fig = plt.figure(figsize=(10, 7))
        fig.clear()
        axes = fig.subplots(2, 2, sharex=True)
        t = self.t
        for i, name in enumerate("xyz"):
            (line,) = axes[0, 0].plot(t, self.x[:, i], label=name)
            axes[0, 0].plot(t, self.x_ref[:, i], "--", color=line.get_color(), lw=0.8)
        axes[0, 0].set_ylabel("position [m] (dashed: plan)")
        for i, name in ((PHI, "roll"), (THETA, "pitch"), (PSI, "yaw")):
            (line,) = axes[0, 1].plot(t, np.degrees(self.x[:, i]), label=name)
            axes[0, 1].plot(t, np.degrees(self.x_ref[:, i]), "--", color=line.get_color(), lw=0.8)
        axes[0, 1].set_ylabel("attitude [deg] (dashed: reference)")
        axes[1, 0].plot(t, self.u_cmd[:, 0], label="commanded")
        axes[1, 0].plot(t, self.u_applied[:, 0], label="applied")
        axes[1, 0].set_ylabel("thrust [N]")
        for i in range(3):
            (line,) = axes[1, 1].plot(t, self.d_true[:, i], label=DIST_NAMES[i])
            axes[1, 1].plot(t, self.d_hat[:, i], "--", color=line.get_color(), lw=0.8)
        axes[1, 1].set_ylabel("d [m/s^2] (dashed: estimate)")
        for ax in axes.flat:
            ax.legend(loc="best", fontsize="small")
            ax.grid(True, alpha=0.3)
        for ax in axes[1]:
            ax.set_xlabel("t [s]")
        fig.suptitle(f"{self.scenario} / {self.controller}: {self.status.value}")
        return fig


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def to_json(obj: Any) -> str:
    """Strict JSON (RFC 8259) of metrics: NaN and infinities become null."""
    return json.dumps(_finite(obj), indent=2, allow_nan=False)
