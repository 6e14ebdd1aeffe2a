"""``cadc contest``: the design contest of a finished search, written out (docs/guide/fairness.md).

Measured by :func:`cadc.tune.contest.measure_contest`; written here: ``contest.json`` (every
number; an infinite median, a family that completed too few flights, is written ``Infinity`` as
in ``record.json``), ``contest-flights.parquet`` (one row per flight and family: the numbers'
source), ``contest.md`` (the summary a person reads) and the figures in ``figures/``: per family
its Pareto fronts (``pareto-FAMILY.png``), the three fronts together (``pareto-fronts.png``) and
the generalisation gap (``generalisation.png``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt
import pyarrow.parquet as pq
from matplotlib.figure import Figure

from cadc.tune.contest import ROBUSTNESS, measure_contest

LABELS = {"chadc": "CHADC", "hinf-integral": "integral H∞ baseline", "se3": "SE(3)"}
COLORS = {"chadc": "C0", "hinf-integral": "C3", "se3": "C2"}
_AXES = (
    ("noise_budget_rad_s", "noise_front", "noise budget: hover rotor-speed noise RMS [rad/s]",
     "max_noise_rad_s"),
    ("gain_budget", "gain_front", "gain budget: largest |K| entry", "max_gain"),
)  # fmt: skip


def _label(family: str) -> str:
    return LABELS.get(family, family)


def plot_family_front(family: str, entry: dict[str, Any], budgets: dict[str, Any]) -> Figure:
    """A family's trials: training median RMSE against the noise and the gain budget.

    Every feasible trial flown to the end is a dot, the Pareto front (no trial better in both)
    a line through its points, the chosen design a star, each budget's bound a dashed line.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    pts = entry["points"]
    chosen = entry["chosen"]["trial"] if entry["chosen"] else None
    c = COLORS.get(family, "C0")
    for ax, (key, front_key, xlabel, bound) in zip(axes, _AXES, strict=True):
        by_slot = {p["trial"]: p for p in pts}
        ax.scatter([p[key] for p in pts], [p["median_tracking_rmse_m"] for p in pts], s=14,
                   color=c, alpha=0.35, label=f"feasible trials ({len(pts)})")  # fmt: skip
        front = [by_slot[s] for s in entry[front_key] if s in by_slot]
        ax.step([p[key] for p in front], [p["median_tracking_rmse_m"] for p in front],
                where="post", color=c, marker="o", ms=4, label="Pareto front")  # fmt: skip
        if chosen in by_slot:
            p = by_slot[chosen]
            ax.scatter([p[key]], [p["median_tracking_rmse_m"]], marker="*", s=160,
                       color="k", zorder=5, label=f"chosen (trial {chosen})")  # fmt: skip
        _finish_axes(ax, xlabel, budgets.get(bound))
    fig.suptitle(
        f"{_label(family)}: Pareto fronts of its search ({entry['trials']} trials, "
        f"{len(pts)} feasible and flown to the end)"
    )
    fig.tight_layout()
    return fig


def _finish_axes(ax: Any, xlabel: str, budget: float | None) -> None:
    """A front's axes: the budget's line (where there is one), labels, log scale, legend."""
    if budget is not None:
        ax.axvline(float(budget), color="0.4", ls="--", lw=1, label="budget")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("training median tracking RMSE [m]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"against the {xlabel.split(':')[0]}")


def plot_fronts(doc: dict[str, Any]) -> Figure:
    """The families' Pareto fronts together, against the noise and the gain budget."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, (key, front_key, xlabel, bound) in zip(axes, _AXES, strict=True):
        for fam, e in doc["families"].items():
            by_slot = {p["trial"]: p for p in e["points"]}
            front = [by_slot[s] for s in e[front_key] if s in by_slot]
            ax.step([p[key] for p in front], [p["median_tracking_rmse_m"] for p in front],
                    where="post", color=COLORS.get(fam), marker="o", ms=4,
                    label=_label(fam))  # fmt: skip
        _finish_axes(ax, xlabel, doc["budgets"].get(bound))
    fig.suptitle("The three families' Pareto fronts on the training set")
    fig.tight_layout()
    return fig


def plot_generalisation(doc: dict[str, Any]) -> Figure:
    """Each chosen design's validation score against its training score, with the 1:1 line and
    the target's bound."""
    fig, ax = plt.subplots(figsize=(5.5, 4.6))
    xs, ys = [], []
    for fam, e in doc["families"].items():
        x, y = e["training_median_m"], e["validation_median_m"]
        if math.isfinite(x) and math.isfinite(y):
            ax.scatter([x], [y], s=60, color=COLORS.get(fam),
                       label=f"{_label(fam)} ({y / x:.2f}×)")  # fmt: skip
            xs.append(x)
            ys.append(y)
    hi = 1.4 * max(xs + ys) if xs else 1.0
    bound = doc["targets"]["thresholds"]["generalisation"]
    ax.plot([0, hi], [0, hi], color="0.5", lw=1, label="validation = training")
    ax.plot([0, hi], [0, bound * hi], color="0.5", lw=1, ls="--", label=f"{bound:g}× training")
    ax.set_xlim(0, hi)
    ax.set_ylim(0, hi)
    ax.set_xlabel("training median tracking RMSE [m]")
    ax.set_ylabel("validation median tracking RMSE [m]")
    ax.set_title("Generalisation of the chosen designs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def figures(doc: dict[str, Any]) -> dict[str, Figure]:
    """Every figure of the contest, by file name."""
    out = {f"pareto-{f}.png": plot_family_front(f, e, doc["budgets"])
           for f, e in doc["families"].items()}  # fmt: skip
    out["pareto-fronts.png"] = plot_fronts(doc)
    out["generalisation.png"] = plot_generalisation(doc)
    return out


def _m(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return "inf" if math.isinf(x) else f"{x:.{digits}f}"


def _ci(v: list[Any], pct: bool = False) -> str:
    if v[0] is None:
        return ""
    return f" [{100 * v[0]:.0f}, {100 * v[1]:.0f}]" if pct else f" [{v[0]:.3f}, {v[1]:.3f}]"


def _pair_cell(p: dict[str, Any]) -> str:
    win = "–" if p["win_rate"] is None else f"{100 * p['win_rate']:.0f}"
    return f"{win} / {_m(p['median_ratio_tracking_rmse'], 2)}"


def _yes(b: bool) -> str:
    return "yes" if b else "**no**"


def markdown(doc: dict[str, Any]) -> str:
    """``contest.md``: the designs, their scores, the tables per manoeuvre and the verdicts."""
    fams = list(doc["families"])
    s, b, t = doc["search"], doc["budgets"], doc["targets"]
    lines = [
        "# Design contest", "",
        f"Search: `{s['command']}` (storage `{s['storage']}`, studies `{s['study']}-FAMILY`, "
        f"search seed {s['search']['search_seed']}, sampler {s['search']['sampler']}, "
        f"batch {s['search']['batch']}); trials read from {s['trials_from']}. Budgets: "
        f"max |K| ≤ {b['max_gain']:g}, hover rotor-speed noise ≤ {_m(b['max_noise_rad_s'], 2)}"
        " rad/s. Contest flights on " f"{doc['where']}, {doc['wall_time_s']:.0f} s.", "",
        "## Chosen designs and their generalisation", "",
        "Each family's best trial on the training set. Training score: the search's median "
        "tracking RMSE over its training flights; validation score: the median over the "
        "validation flights below (a flight not completed counts as infinite).", "",
        "| family | trials (complete / pruned / failed) | chosen trial | max \\|K\\| | noise "
        "rad/s | training m | validation m | validation / training | ≤ "
        f"{t['thresholds']['generalisation']:g}× |",
        "|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for f in fams:
        e, ch = doc["families"][f], doc["families"][f]["chosen"]
        lines.append(
            f"| {_label(f)} | {e['trials']} ({e['complete']} / {e['pruned']} / {e['failed']}) | "
            f"{ch['trial']} | {ch['gain_budget']:.1f} | {ch['noise_budget_rad_s']:.2f} | "
            f"{_m(e['training_median_m'])} | {_m(e['validation_median_m'])} | "
            f"{_m(e['generalisation_ratio'], 2)} | {_yes(t['generalisation'][f])} |"
        )
    lines += ["", "Designs (parameters of the chosen trials):", ""]
    for f in fams:
        d = doc["families"][f]["chosen"]["design"]
        lines.append(f"- {_label(f)}: " + ", ".join(f"{k} {v:.4g}" for k, v in d.items()))
    lines += ["", "## Per manoeuvre", "",
              "Median tracking RMSE [m] and flights completed, chosen designs, same flights.", "",
              "| set | campaign | seed | flights | " + " | ".join(_label(f) for f in fams) + " |",
              "|---|---|---|---|" + "---|" * len(fams)]  # fmt: skip
    for m in doc["manoeuvres"]:
        cells = [f"{_m(c['median_tracking_rmse_m'])} ({c['completed']}/{c['flown']})"
                 for c in m["families"].values()]  # fmt: skip
        name = ROBUSTNESS if m["set"] == "robustness" else m["set"]
        lines.append(f"| {name} | {m['campaign']} | {m['seed']} | {m['flights']} | "
                     + " | ".join(cells) + " |")  # fmt: skip
    w, r = t["thresholds"]["win_rate"], t["thresholds"]["median_ratio"]
    lines += ["", "## Paired verdicts: CHADC against each family", "",
              f"Win rate: the share of paired flights CHADC tracked better (≥ {100 * w:.0f} % "
              f"asked); ratio: the median of CHADC's RMSE over the other's on the flights both "
              f"completed (≤ {r:g} asked); bootstrap 95 % intervals.", "",
              "| flights | against | paired | win rate % | median ratio | met | met by the "
              "interval |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for label, v in doc["verdicts"].items():
        for opp, p in v["pairs"].items():
            ok = t["verdicts"][f"{label}: chadc vs {opp}"]
            win = "–" if p["win_rate"] is None else f"{100 * p['win_rate']:.1f}"
            lines.append(
                f"| {label} | {_label(opp)} | {p['paired_flights']} | "
                f"{win}{_ci(p['win_rate_ci95'], True)} | "
                f"{_m(p['median_ratio_tracking_rmse'], 3)}{_ci(p['median_ratio_ci95'])} | "
                f"{_yes(ok['met'])} | {_yes(ok['met_by_interval'])} |"
            )
    opps = [f for f in fams if f != "chadc"]
    if "chadc" in fams and opps:
        lines += ["", "Per manoeuvre, CHADC's paired win rate % and median ratio against each:",
                  "", "| set | campaign | " + " | ".join(_label(o) for o in opps) + " |",
                  "|---|---|" + "---|" * len(opps)]  # fmt: skip
        for m in doc["manoeuvres"]:
            cells = [_pair_cell(m["pairs"][o]) for o in opps]
            lines.append(f"| {m['set']} | {m['campaign']} | " + " | ".join(cells) + " |")
    lines += ["", f"All targets met: {_yes(t['all_met'])}.", "", "## Figures", ""]
    lines += [f"![{n}](figures/{n})" for n in figures_names(doc)]
    return "\n".join(lines) + "\n"


def figures_names(doc: dict[str, Any]) -> list[str]:
    return [*(f"pareto-{f}.png" for f in doc["families"]), "pareto-fronts.png",
            "generalisation.png"]  # fmt: skip


def write_contest(doc: dict[str, Any], table: Any, out: Path) -> list[Path]:
    """Write the contest's files into ``out``; the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(exist_ok=True)
    paths = [out / "contest.json", out / "contest-flights.parquet", out / "contest.md"]
    paths[0].write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    pq.write_table(table, paths[1])
    paths[2].write_text(markdown(doc), encoding="utf-8")
    for name, fig in figures(doc).items():
        fig.savefig(out / "figures" / name, dpi=110)
        plt.close(fig)
        paths.append(out / "figures" / name)
    return paths


def run_contest(opts: dict[str, Any], echo: Callable[[str], None] = print) -> dict[str, Any]:
    """``cadc contest``: measure the contest of the search in ``opts["folder"]``, write it to
    ``opts["out"]`` (the search's folder by default), and say the verdicts."""
    folder = Path(opts["folder"])
    doc, table = measure_contest(
        folder, validate_flights=opts["validate_flights"],
        robustness_flights=opts["robustness_flights"], storage=opts.get("storage"),
        workers=opts.get("workers"), scheduler=opts.get("scheduler"), echo=echo,
    )  # fmt: skip
    out = Path(opts["out"]) if opts.get("out") is not None else folder
    write_contest(doc, table, out)
    for f, e in doc["families"].items():
        echo(f"{f}: training {_m(e['training_median_m'])} m, validation "
             f"{_m(e['validation_median_m'])} m ({_m(e['generalisation_ratio'], 2)}x)")  # fmt: skip
    for label, v in doc["verdicts"].items():
        for opp, p in v["pairs"].items():
            win = "-" if p["win_rate"] is None else f"{100 * p['win_rate']:.0f} %"
            echo(f"{label}: chadc vs {opp}: win rate {win}{_ci(p['win_rate_ci95'], True)}, "
                 f"median ratio {_m(p['median_ratio_tracking_rmse'], 3)}"
                 f"{_ci(p['median_ratio_ci95'])}")  # fmt: skip
    echo(f"all targets met: {'yes' if doc['targets']['all_met'] else 'no'} -> {out / 'contest.md'}")
    return doc
