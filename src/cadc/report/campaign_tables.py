"""The numbers behind a campaign's ``report.html``, computed from its table (``flights.parquet``).

Per controller: flights, completed flights (count, fraction) and the median and 90th percentile
of ``tracking_rmse_m`` over the completed flights, each with a percentile-bootstrap 95 % interval
(resampling that controller's flights; seeded, so the report is reproducible). Per varied
parameter (a ``vary.*`` column): the flights grouped by level (a categorical parameter, or a
numeric one with few distinct values) or in bins of about equal counts (a continuous one), with
each controller's completion and tracking RMSE per group. The flights that did not complete, in
the table's order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np
import pyarrow as pa

from cadc.campaign.summary import BOOTSTRAP_RESAMPLES

__all__ = [
    "FAILURES_SHOWN",
    "MAX_LEVELS",
    "ControllerRow",
    "FailureRow",
    "ParameterGroups",
    "controller_rows",
    "failure_rows",
    "parameter_groups",
    "varied_columns",
]

COMPLETED = "completed"
RMSE = "tracking_rmse_m"
#: a numeric parameter with at most this many distinct values is shown per value, not binned
MAX_LEVELS = 6
#: most bins of a continuous parameter
MAX_BINS = 6
#: most rows of the failures table
FAILURES_SHOWN = 50
_CHUNK = 250  # bootstrap resamples drawn at once (bounds the memory for large campaigns)

Interval = tuple[float, float] | None


@dataclass(frozen=True)
class ControllerRow:
    """One controller's line of the summary table; RMSE values in metres, ``None`` if no data.

    Attributes
    ----------
    controller : str
    flights, completed : int
        Its rows in the table, and those with status ``completed``.
    completed_fraction : float or None
        ``completed / flights``; ``completed_ci95`` its bootstrap 95 % interval.
    median_rmse, p90_rmse : float or None
        Median and 90th percentile of ``tracking_rmse_m`` over the completed flights [m];
        ``median_rmse_ci95``, ``p90_rmse_ci95`` their bootstrap 95 % intervals.
    not_completed : dict
        Status -> count, for the statuses other than ``completed``.
    """

    controller: str
    flights: int
    completed: int
    completed_fraction: float | None
    completed_ci95: Interval
    median_rmse: float | None
    median_rmse_ci95: Interval
    p90_rmse: float | None
    p90_rmse_ci95: Interval
    not_completed: dict[str, int]


@dataclass(frozen=True)
class ParameterGroups:
    """One varied parameter's flights in groups, and each controller's results per group.

    ``completed_pct[c][g]`` is the percentage of controller ``c``'s flights in group ``g`` that
    completed (``None`` for an empty group); ``median_rmse`` and ``p90_rmse`` are over the
    completed ones [m] (``None`` where none completed).
    """

    column: str
    name: str
    binned: bool
    labels: list[str]
    flights: dict[str, list[int]]
    completed: dict[str, list[int]]
    completed_pct: dict[str, list[float | None]]
    median_rmse: dict[str, list[float | None]]
    p90_rmse: dict[str, list[float | None]]


@dataclass(frozen=True)
class FailureRow:
    """A flight that did not complete: who flew it, its status and the simulator's message."""

    flight: int
    controller: str
    status: str
    message: str


def _interval(samples: np.ndarray) -> Interval:
    if samples.size == 0 or not np.all(np.isfinite(samples)):
        return None
    return float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))


def _bootstrap(values: np.ndarray, rng: np.random.Generator) -> tuple[Interval, Interval]:
    """95 % intervals of the median and the 90th percentile of ``values`` (resampled)."""
    n = values.size
    if n == 0:
        return None, None
    med, p90 = [], []
    for start in range(0, BOOTSTRAP_RESAMPLES, _CHUNK):
        k = min(_CHUNK, BOOTSTRAP_RESAMPLES - start)
        sample = values[rng.integers(0, n, (k, n))]
        med.append(np.median(sample, axis=1))
        p90.append(np.percentile(sample, 90, axis=1))
    return _interval(np.concatenate(med)), _interval(np.concatenate(p90))


def _rows_of(data: dict[str, list[Any]], controller: str) -> list[int]:
    return [i for i, c in enumerate(data["controller"]) if c == controller]


def _completed_rmse(data: dict[str, list[Any]], rows: Sequence[int]) -> np.ndarray:
    col = data.get(RMSE)
    if col is None:
        return np.array([], dtype=float)
    return np.array(
        [col[i] for i in rows if data["status"][i] == COMPLETED and col[i] is not None],
        dtype=float,
    )


def controller_rows(table: pa.Table, controllers: Sequence[str], seed: int) -> list[ControllerRow]:
    """The summary table: one :class:`ControllerRow` per controller, in the given order.

    Parameters
    ----------
    table : pyarrow.Table
        The campaign's table (``flight``, ``controller``, ``status``, ``tracking_rmse_m``, ...).
    controllers : sequence of str
        The controllers, in the campaign's order.
    seed : int
        Seed of the bootstraps (the campaign's seed); each controller draws from its own stream.
    """
    data = table.to_pydict()
    out = []
    for j, c in enumerate(controllers):
        rows = _rows_of(data, c)
        ok = np.array([data["status"][i] == COMPLETED for i in rows], dtype=float)
        v = _completed_rmse(data, rows)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31 + 1, j)))
        med_ci, p90_ci = _bootstrap(v, rng)
        if ok.size:
            idx = rng.integers(0, ok.size, (BOOTSTRAP_RESAMPLES, ok.size))
            frac_ci = _interval(ok[idx].mean(axis=1))
        else:
            frac_ci = None
        bad: dict[str, int] = {}
        for i in rows:
            if data["status"][i] != COMPLETED:
                bad[data["status"][i]] = bad.get(data["status"][i], 0) + 1
        out.append(
            ControllerRow(
                controller=c,
                flights=len(rows),
                completed=int(ok.sum()),
                completed_fraction=float(ok.mean()) if ok.size else None,
                completed_ci95=frac_ci,
                median_rmse=float(np.percentile(v, 50)) if v.size else None,
                median_rmse_ci95=med_ci,
                p90_rmse=float(np.percentile(v, 90)) if v.size else None,
                p90_rmse_ci95=p90_ci,
                not_completed=dict(sorted(bad.items())),
            )
        )
    return out


def varied_columns(table: pa.Table) -> list[str]:
    """The table's ``vary.*`` columns (the values drawn per flight), in the table's order."""
    return [c for c in table.schema.names if c.startswith("vary.")]


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _level_label(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _groups(values: list[Any], flights: list[int]) -> tuple[list[int | None], list[str], bool]:
    """Each row's group (``None``: no value), the groups' labels, and whether they are bins."""
    present = [v for v in values if v is not None]
    distinct = sorted(
        set(present), key=lambda v: (not _is_number(v), v if _is_number(v) else str(v))
    )
    if not all(_is_number(v) for v in present) or len(distinct) <= MAX_LEVELS:
        where = {v: g for g, v in enumerate(distinct)}
        return (
            [None if v is None else where[v] for v in values],
            [_level_label(v) for v in distinct],
            False,
        )
    per_flight = {f: v for f, v in zip(flights, values, strict=True) if v is not None}
    x = np.array(list(per_flight.values()), dtype=float)
    k = int(min(MAX_BINS, max(2, round(np.sqrt(x.size)))))
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, k + 1)))
    inner = edges[1:-1]
    group = [None if v is None else int(np.searchsorted(inner, v, side="right")) for v in values]
    labels = [f"[{lo:.3g}, {hi:.3g})" for lo, hi in pairwise(edges)]
    labels[-1] = labels[-1][:-1] + "]"
    return group, labels, True


def parameter_groups(table: pa.Table, column: str, controllers: Sequence[str]) -> ParameterGroups:
    """Completion and tracking RMSE per level (or per bin) of the varied ``column``.

    A column whose values are not all numbers, or that holds at most :data:`MAX_LEVELS` distinct
    numbers, is grouped per value (strings sorted alphabetically, numbers by value). Otherwise
    its per-flight values are cut at their quantiles into ``round(sqrt(flights))`` bins (2 to
    :data:`MAX_BINS`) of about equal counts, each bin ``[low, high)`` and the last one closed.
    Rows without a value are in no group.

    Parameters
    ----------
    table : pyarrow.Table
        The campaign's table.
    column : str
        A ``vary.*`` column of it.
    controllers : sequence of str
        The controllers, in the campaign's order.
    """
    data = table.to_pydict()
    group, labels, binned = _groups(data[column], data["flight"])
    n = len(labels)
    flights: dict[str, list[int]] = {}
    completed: dict[str, list[int]] = {}
    pct: dict[str, list[float | None]] = {}
    med: dict[str, list[float | None]] = {}
    p90: dict[str, list[float | None]] = {}
    for c in controllers:
        rows = _rows_of(data, c)
        flights[c], completed[c], pct[c], med[c], p90[c] = [], [], [], [], []
        for g in range(n):
            in_g = [i for i in rows if group[i] == g]
            ok = sum(data["status"][i] == COMPLETED for i in in_g)
            v = _completed_rmse(data, in_g)
            flights[c].append(len(in_g))
            completed[c].append(ok)
            pct[c].append(100.0 * ok / len(in_g) if in_g else None)
            med[c].append(float(np.percentile(v, 50)) if v.size else None)
            p90[c].append(float(np.percentile(v, 90)) if v.size else None)
    return ParameterGroups(
        column=column,
        name=column.removeprefix("vary."),
        binned=binned,
        labels=labels,
        flights=flights,
        completed=completed,
        completed_pct=pct,
        median_rmse=med,
        p90_rmse=p90,
    )


def failure_rows(table: pa.Table, limit: int = FAILURES_SHOWN) -> tuple[list[FailureRow], int]:
    """The first ``limit`` rows that did not complete (in the table's order) and how many more.

    Parameters
    ----------
    table : pyarrow.Table
        The campaign's table (``flight``, ``controller``, ``status``, ``message``).
    limit : int
        Most rows returned.
    """
    data = table.to_pydict()
    bad = [i for i, s in enumerate(data["status"]) if s != COMPLETED]
    messages = data.get("message", [None] * table.num_rows)
    rows = [
        FailureRow(
            flight=int(data["flight"][i]),
            controller=str(data["controller"][i]),
            status=str(data["status"][i]),
            message="" if messages[i] is None else str(messages[i]),
        )
        for i in bad[:limit]
    ]
    return rows, max(0, len(bad) - limit)
