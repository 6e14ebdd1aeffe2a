"""The result of a closed-loop run: time series, status, MPC statistics and metrics."""

from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cadc._typing import FloatArray, IntArray
from cadc.indices import DIST_NAMES, INPUT_NAMES, STATE_NAMES


class SimStatus(enum.Enum):
    COMPLETED = "completed"
    DIVERGED = "diverged"
    NON_FINITE = "non_finite_state"


def log_columns() -> list[str]:
    """Column names of ``log.csv`` (SPEC §7), plus the per-step ``flags`` bitmask."""
    cols = ["time"]
    cols += list(STATE_NAMES)
    cols += [f"ref_{n}" for n in STATE_NAMES]
    cols += [f"cmd_{n}" for n in INPUT_NAMES]
    cols += [f"applied_{n}" for n in INPUT_NAMES]
    cols += [f"true_{n}" for n in DIST_NAMES]
    cols += [f"est_{n}" for n in DIST_NAMES]
    cols += ["flags"]
    return cols


@dataclass
class StepLog:
    """Preallocated per-step arrays that both engines write into (one row per inner step)."""

    x: FloatArray
    x_ref: FloatArray
    u_cmd: FloatArray
    u_applied: FloatArray
    d_true: FloatArray
    d_hat: FloatArray
    ref_accel: FloatArray
    flags: IntArray

    @classmethod
    def empty(cls, n: int) -> StepLog:
        nan = lambda *shape: np.full(shape, np.nan)  # noqa: E731
        return cls(
            nan(n, 12), nan(n, 12), nan(n, 4), nan(n, 4), nan(n, 6), nan(n, 6), nan(n, 3),
            np.zeros(n, dtype=np.int64),
        )  # fmt: skip


@dataclass
class SimulationResult:
    """Everything a run produced. Arrays have one row per inner step that was run.

    Attributes
    ----------
    t : (k,) [s]; x, x_ref : (k, 12) state and reference state; u_cmd, u_applied : (k, 4);
    d_true, d_hat : (k, 6) lumped disturbance and its estimate (NaN without an observer);
    y_ref : (k, 4) the user's reference [m, rad]; ref_accel : (k, 3) plan acceleration [m/s^2];
    flags : (k,) int bitmask (:class:`cadc.inner.control.StepFlag`).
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
    mpc_solve_times_s: FloatArray
    mpc_failures: int
    mpc_events: list[tuple[float, str, str]]
    wall_time_s: float
    duration_s: float
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is SimStatus.COMPLETED

    def log_array(self) -> FloatArray:
        """(k, 46) the rows of ``log.csv``."""
        return np.column_stack(
            [
                self.t,
                self.x,
                self.x_ref,
                self.u_cmd,
                self.u_applied,
                self.d_true,
                self.d_hat,
                self.flags.astype(float),
            ]
        )

    def write_csv(self, path: str | Path) -> None:
        """Write ``log.csv``: one row per inner step (SPEC §7)."""
        np.savetxt(
            path,
            self.log_array(),
            delimiter=",",
            header=",".join(log_columns()),
            comments="",
            fmt="%.9g",
        )

    def write_metrics(self, path: str | Path) -> None:
        """Write ``metrics.json`` (strict JSON: a non-finite value is written as null)."""
        Path(path).write_text(to_json(self.metrics) + "\n", encoding="utf-8")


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
