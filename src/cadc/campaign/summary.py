"""A campaign's numbers (docs/guide/campaigns.md): per controller and per pair of controllers.

Per controller: counts by status, and p50 / p90 / p99 / max of the main metrics over its
completed flights. Per pair ``(a, b)`` (in the campaign's order): the paired win rate of ``a``
on ``tracking_rmse_m`` (a flight that did not complete counts as an infinite RMSE, a tie as half
a win, a flight neither completed is left out) and the median of ``a / b`` over the flights both
completed, each with a percentile bootstrap 95 % interval (resampling flights; the generator is
seeded from the campaign's seed, so the interval is reproducible).
"""

from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np
import pyarrow as pa

__all__ = ["BOOTSTRAP_RESAMPLES", "MAIN_METRICS", "summarize", "verdict"]

MAIN_METRICS = (
    "tracking_rmse_m",
    "tracking_error_max_m",
    "position_rmse_m",
    "position_error_max_m",
    "attitude_max_deg.roll",
    "attitude_max_deg.pitch",
    "rotor_saturation_fraction",
    "mpc.failures",
)
BOOTSTRAP_RESAMPLES = 2000
COMPLETED = "completed"

_NAMES = {
    "chadc": "CHADC",
    "hinf-integral": "the integral H∞ baseline",
    "se3": "the SE(3) controller",
}


def _quantiles(v: np.ndarray) -> dict[str, float | None]:
    if v.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    return {
        "p50": float(np.percentile(v, 50)),
        "p90": float(np.percentile(v, 90)),
        "p99": float(np.percentile(v, 99)),
        "max": float(np.max(v)),
    }


def _interval(samples: np.ndarray) -> list[float | None]:
    if samples.size == 0 or not np.all(np.isfinite(samples)):
        return [None, None]
    return [float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))]


def _pair(cols: dict[str, Any], a: str, b: str, rng: np.random.Generator) -> dict[str, Any]:
    ra, rb = cols[a], cols[b]
    flights = sorted(set(ra) & set(rb))
    sa = np.array([ra[f] for f in flights], dtype=float)
    sb = np.array([rb[f] for f in flights], dtype=float)
    keep = np.isfinite(sa) | np.isfinite(sb)
    sa, sb = sa[keep], sb[keep]
    n = sa.size
    score = np.where(sa < sb, 1.0, np.where(sa == sb, 0.5, 0.0))
    both = np.isfinite(sa) & np.isfinite(sb) & (sb > 0)
    ratio = sa[both] / sb[both]
    if n:
        idx = rng.integers(0, n, (BOOTSTRAP_RESAMPLES, n))
        wins_bs = score[idx].mean(axis=1)
    else:
        wins_bs = np.array([])
    if ratio.size:
        ridx = rng.integers(0, ratio.size, (BOOTSTRAP_RESAMPLES, ratio.size))
        ratio_bs = np.median(ratio[ridx], axis=1)
    else:
        ratio_bs = np.array([])
    return {
        "paired_flights": int(n),
        "both_completed": int(ratio.size),
        "win_rate": float(score.mean()) if n else None,
        "win_rate_ci95": _interval(wins_bs),
        "median_ratio_tracking_rmse": float(np.median(ratio)) if ratio.size else None,
        "median_ratio_ci95": _interval(ratio_bs),
    }


def summarize(table: pa.Table, controllers: list[str], seed: int) -> dict[str, Any]:
    """``summary.json`` of a campaign table (``flights.parquet``).

    Parameters
    ----------
    table : pyarrow.Table
        The campaign's table, one row per flight and controller.
    controllers : list of str
        The controllers to summarise, in the campaign's order (pairs are taken in this order).
    seed : int
        Seed of the bootstrap that gives the intervals.
    """
    data = table.to_pydict()
    n_rows = table.num_rows
    per: dict[str, Any] = {}
    rmse: dict[str, dict[int, float]] = {}
    for c in controllers:
        rows = [i for i in range(n_rows) if data["controller"][i] == c]
        statuses: dict[str, int] = {}
        for i in rows:
            statuses[data["status"][i]] = statuses.get(data["status"][i], 0) + 1
        ok = [i for i in rows if data["status"][i] == COMPLETED]
        metrics = {}
        for m in MAIN_METRICS:
            if m in data:
                v = np.array([data[m][i] for i in ok if data[m][i] is not None], dtype=float)
                metrics[m] = _quantiles(v)
        per[c] = {
            "flights": len(rows),
            "status": dict(sorted(statuses.items())),
            "metrics": metrics,
        }
        col = data.get("tracking_rmse_m", [None] * n_rows)
        rmse[c] = {
            data["flight"][i]: (
                float(col[i]) if data["status"][i] == COMPLETED and col[i] is not None else np.inf
            )
            for i in rows
        }
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
    pairs = {f"{a} vs {b}": _pair(rmse, a, b, rng) for a, b in combinations(controllers, 2)}
    flights = len(set(data["flight"]))
    doc = {"flights": flights, "controllers": per, "pairs": pairs}
    doc["verdict"] = verdict(doc, controllers)
    return doc


def verdict(doc: dict[str, Any], controllers: list[str]) -> str:
    """One sentence: who tracked better on how many paired flights, with the median ratio."""
    n = doc["flights"]
    if len(controllers) < 2:
        c = controllers[0]
        ok = doc["controllers"][c]["status"].get(COMPLETED, 0)
        p50 = doc["controllers"][c]["metrics"].get("tracking_rmse_m", {}).get("p50")
        tail = f", median tracking RMSE {p50:.3f} m" if p50 is not None else ""
        return f"{_NAMES.get(c, c)} completed {ok} of {n} flights{tail}."
    a, b = controllers[0], controllers[1]
    p = doc["pairs"][f"{a} vs {b}"]
    if p["win_rate"] is None:
        return f"No flight of {n} completed with either {a} or {b}."
    name_a, name_b = _NAMES.get(a, a), _NAMES.get(b, b)
    win, first, second = p["win_rate"], name_a, name_b
    if win < 0.5:
        win, first, second = 1.0 - win, name_b, name_a
    text = f"{first[0].upper()}{first[1:]} tracked better than {second} in {100 * win:.0f} % of "
    text += f"{p['paired_flights']} paired flights"
    r, ci = p["median_ratio_tracking_rmse"], p["median_ratio_ci95"]
    if r is not None:
        ci_text = f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci[0] is not None else ""
        text += f", median tracking-RMSE ratio {a}/{b} {r:.2f}{ci_text}"
    failed = {
        c: doc["controllers"][c]["flights"] - doc["controllers"][c]["status"].get(COMPLETED, 0)
        for c in (a, b)
    }
    if any(failed.values()):
        text += "; not completed: " + ", ".join(f"{c} {k}" for c, k in failed.items())
    return text + "."
