"""The Pareto comparison of docs/guide/fairness.md: median tracking RMSE against the gain and noise
budgets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from cadc.inner.synthesis.files import DESIGNS_DIR

#: the searched designs and fronts (``docs/scripts/pareto.py`` writes it), shipped
PARETO_FILE = DESIGNS_DIR / "pareto.json"
_LABEL = {"chadc": "CHADC (cadc's design)", "hinf-integral": "integral H∞ baseline"}
_COLOR = {"chadc": "C0", "hinf-integral": "C3"}


def load_pareto(path: str | Path = PARETO_FILE) -> dict[str, Any]:
    """The Pareto data: ``{"trials": {family: [...]}, "gain_front": ..., "noise_front": ...}``."""
    return dict(json.loads(Path(path).read_text(encoding="utf-8")))


def plot_pareto(data: dict[str, Any]) -> Figure:
    """Two panels: the best median tracking RMSE within a gain budget, and within a noise budget.

    Every searched design is a dot (training median); the fronts are lines, training solid and
    validation (other seeds) dashed where measured.
    """
    fig, (ax_g, ax_n) = plt.subplots(1, 2, figsize=(11, 4.2))
    for fam, trials in data["trials"].items():
        ok = [t for t in trials if t["median_tracking_rmse_m"] < 1e9]
        c = _COLOR[fam]
        ax_g.scatter(
            [t["gain_budget"] for t in ok],
            [t["median_tracking_rmse_m"] for t in ok],
            s=12,
            color=c,
            alpha=0.35,
        )
        ax_n.scatter(
            [t["noise_budget_rad_s"] for t in ok],
            [t["median_tracking_rmse_m"] for t in ok],
            s=12,
            color=c,
            alpha=0.35,
        )
        gf = data["gain_front"][fam]
        ax_g.step(
            [p["budget"] for p in gf],
            [p["train_median_m"] for p in gf],
            where="post",
            color=c,
            label=f"{_LABEL[fam]}, training",
        )
        val = [p for p in gf if p.get("validation_median_m") is not None]
        if val:
            ax_g.plot(
                [p["budget"] for p in val],
                [p["validation_median_m"] for p in val],
                "o--",
                color=c,
                label=f"{_LABEL[fam]}, validation",
            )
        nf = data["noise_front"][fam]
        ax_n.step(
            [p["budget"] for p in nf],
            [p["train_median_m"] for p in nf],
            where="post",
            color=c,
            label=_LABEL[fam],
        )
    ax_g.set_xlabel("gain budget: largest |K| entry")
    ax_n.set_xlabel(
        f"noise budget: hover rotor-speed RMS [rad/s] (max |K| ≤ {data['noise_gain']:g})"
    )
    for ax in (ax_g, ax_n):
        ax.set_ylabel("median tracking RMSE [m]")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"{data['campaign']}: best design within each budget (dots: every design searched)"
    )
    fig.tight_layout()
    return fig
