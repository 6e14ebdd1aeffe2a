"""The design contest of docs/guide/fairness.md, measured from a finished search.

From a ``cadc tune`` output folder (its ``record.json`` and the Optuna studies in its storage),
:func:`measure_contest` takes each family's **chosen design** (its best trial: the smallest
training median RMSE, then the smaller gain budget) and flies the three designs on the same
flights:

- the **training** flights the search flew (the same campaigns, seeds and flight numbers), to
  give the training score per manoeuvre;
- the first ``validate_flights`` flights of each **validation** campaign;
- the first ``robustness_flights`` flights of ``robustness-square``.

A flight is a campaign flight with every family flying the same world (wind, noise,
disturbances, vehicle draw), through the campaign engine (:func:`cadc.campaign.run.fly_batch`),
locally or on Dask. A flight that does not complete counts as an infinite RMSE in every median,
as in the search's score.

The numbers (:func:`contest_numbers`): per family its trials as Pareto points (training median
against the gain and the noise budget, the non-dominated ones marked), the chosen design's
training and validation scores and their ratio (the generalisation gap); per manoeuvre the median
RMSE and completion of each family; and the paired verdicts of CHADC against each other family on
the validation set (its flights pooled) and on ``robustness-square``, from
:func:`cadc.campaign.summarize` (win rate, median RMSE ratio, bootstrap intervals).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from cadc.campaign import CampaignPlan, load_campaign, summarize
from cadc.campaign.run import fly_batch, gain_key
from cadc.campaigns import SETS as SETS_BUILTIN
from cadc.errors import ConfigError
from cadc.scenario import Scenario
from cadc.tune.command import STORAGE_FILE
from cadc.tune.flights import controller_model, with_seed
from cadc.tune.pool import Pool, open_pool
from cadc.tune.search import Trial, finished_trials
from cadc.tune.space import FAMILIES, Gains, synthesize_design

RECORD = "record.json"
ROBUSTNESS = "robustness-square"
#: the contest's targets: CHADC's paired win rate and median RMSE ratio against each family, and
#: the largest validation / training score of a chosen design
TARGETS = {"win_rate": 0.7, "median_ratio": 0.8, "generalisation": 1.25}
#: the columns of the contest's flights table
COLUMNS = ("set", "campaign", "flight", "controller", "status", "message", "tracking_rmse_m")
#: [s] of simulated time a task flies (a task's flights: all families on each)
TASK_SIM_S = 120.0


@dataclasses.dataclass
class Flown:
    """One campaign of the contest: its plan (every family as controller), set and flights."""

    set: str
    plan: CampaignPlan
    flights: int


def load_search(
    folder: str | Path, storage: str | None = None
) -> tuple[dict[str, Any], dict[str, list[Trial]], str]:
    """A finished search: its record, each family's finished trials (best first) and where the
    trials were read (the storage's URL, or ``record.json`` when the storage cannot be opened)."""
    import optuna

    path = Path(folder) / RECORD
    if not path.is_file():
        raise ConfigError(f"{folder}: no {RECORD}; give the --out folder of a cadc tune search")
    record = json.loads(path.read_text(encoding="utf-8"))
    url = storage or _storage(Path(folder), record["storage"])
    n = int(record["search"]["trials"])
    trials: dict[str, list[Trial]] = {}
    source = url
    for family in record["families"]:
        try:
            if url.startswith("sqlite:///") and not Path(url[len("sqlite:///") :]).is_file():
                raise KeyError(url)  # not created empty by a look
            study = optuna.load_study(study_name=f"{record['study']}-{family}", storage=url)
            trials[family] = finished_trials(study, family, n)
        except (KeyError, ValueError, ImportError, optuna.exceptions.OptunaError):
            trials[family] = [_trial(family, r) for r in record["families"][family]["trials"]]
            trials[family].sort(key=lambda t: (t.median_rmse, _nan_inf(t.gain_budget), t.slot))
            source = RECORD
    return record, trials, source


def _storage(folder: Path, url: str) -> str:
    """The search's storage: the folder's own ``tune.db`` where the search kept its studies in
    its folder (so a moved folder still reads its own), else the recorded URL."""
    if url.startswith("sqlite:///") and url.endswith(f"/{STORAGE_FILE}"):
        return f"sqlite:///{(folder / STORAGE_FILE).resolve()}"
    return url


def _trial(family: str, r: dict[str, Any]) -> Trial:
    return Trial(family, r["design"], r["gain_budget"], r["noise_budget_rad_s"],
                 float(r["median_tracking_rmse_m"]), [], r["note"], list(r["not_completed"]),
                 slot=r["trial"], state=r["state"])  # fmt: skip


def _nan_inf(x: float) -> float:
    return math.inf if math.isnan(x) else x


def pareto_front(x: Sequence[float], y: Sequence[float]) -> list[int]:
    """Indices of the non-dominated points (smaller ``x`` and ``y`` better), by increasing ``x``.

    A point is on the front when no other point is at most as large in both and smaller in one;
    of equal points the first is kept.
    """
    order = sorted(range(len(x)), key=lambda i: (x[i], y[i], i))
    front, best = [], math.inf
    for i in order:
        if y[i] < best:
            front.append(i)
            best = y[i]
    return front


def _source(entry: dict[str, Any], i: int) -> str:
    names = entry.get("sources")
    return str(names[i]) if names else str(entry["campaigns"][i]["name"])


def contest_plans(
    record: dict[str, Any], families: Sequence[str], validate_flights: int,
    robustness_flights: int,
) -> list[Flown]:  # fmt: skip
    """The contest's campaigns, each with every family as controller (CHADC first)."""
    out = []
    tr = record["training"]
    for i, c in enumerate(tr["campaigns"]):
        plan = with_seed(load_campaign(_source(tr, i)), c["seed"])
        out.append(Flown("training", plan, int(tr["flights_per_campaign"])))
    val = record["validation"]
    if not val["campaigns"]:  # a record without its validation set: the built-in one
        val = {"campaigns": [{"name": n, "seed": None} for n in SETS_BUILTIN["validation"]]}
    seen = {(f.plan.campaign.name, f.plan.campaign.seed) for f in out}
    for i, c in enumerate(val["campaigns"] if validate_flights > 0 else []):
        plan = load_campaign(_source(val, i))
        plan = plan if c["seed"] is None else with_seed(plan, c["seed"])
        if (plan.campaign.name, plan.campaign.seed) in seen:
            raise ConfigError(
                f"{plan.campaign.name} with seed {plan.campaign.seed} is a training campaign "
                "of this search; it cannot validate it"
            )
        out.append(Flown("validation", plan, validate_flights))
    if robustness_flights > 0:
        out.append(Flown("robustness", load_campaign(ROBUSTNESS), robustness_flights))
    for f in out:
        if f.plan.flights < f.flights:
            raise ConfigError(
                f"{f.plan.campaign.name} has {f.plan.flights} flights; ask for at most that many"
            )
        if any(v.path[0] in ("vehicle", "inner") for v in f.plan.vary):
            raise ConfigError(
                f"{f.plan.campaign.name} varies the controller's model or [inner]: the contest "
                "flies one design per family on it"
            )
        campaign = f.plan.campaign.model_copy(update={"controllers": list(families)})
        f.plan = dataclasses.replace(f.plan, campaign=campaign)
    return out


def contest_task(
    plan: CampaignPlan, gains: dict[str, Gains], flights: list[int], engine: str
) -> list[dict[str, Any]]:
    """A task: ``flights`` of ``plan`` with every family; the rows' contest columns."""
    rows = fly_batch(plan, flights, gains, None, engine)["rows"]
    return [{k: r.get(k) for k in COLUMNS[2:]} for r in rows]


def fly_contest(
    flown: Sequence[Flown], designs: dict[str, Gains], pool: Pool, engine: str = "compiled",
    progress: Callable[[int, int], None] | None = None,
) -> pa.Table:  # fmt: skip
    """Every flight of ``flown`` with each family's design: the contest's flights table
    (:data:`COLUMNS`; one row per flight and family, in the order of ``flown``)."""
    tasks: dict[int, tuple[int, list[int]]] = {}
    total = sum(f.flights for f in flown)
    for i, f in enumerate(flown):
        base = Scenario(**f.plan.base_raw)
        keys = {gain_key(base.with_controller(fam)): g for fam, g in designs.items()}
        handle = pool.share(f.plan)
        per = max(1, int(TASK_SIM_S // base.duration))
        for k0 in range(0, f.flights, per):
            ks = list(range(k0, min(f.flights, k0 + per)))
            tasks[pool.submit(contest_task, handle, keys, ks, engine)] = (i, ks)
    got: dict[tuple[int, int], list[dict[str, Any]]] = {}
    done = 0
    while len(got) < len(tasks):
        tid, ok, res = pool.next()
        if not ok:
            raise res
        i, ks = tasks[tid]
        got[(i, ks[0])] = res
        done += len(ks)
        if progress is not None:
            progress(done, total)
    rows = []
    order = {fam: j for j, fam in enumerate(designs)}
    for i, k0 in sorted(got):
        f = flown[i]
        for r in sorted(got[(i, k0)], key=lambda r: (r["flight"], order[r["controller"]])):
            rows.append({"set": f.set, "campaign": f.plan.campaign.name, **r})
    return pa.table({c: pa.array([r[c] for r in rows]) for c in COLUMNS})


def scores(table: pa.Table, family: str, where: dict[str, str]) -> np.ndarray:
    """Tracking RMSE [m] of ``family``'s rows matching ``where`` (inf: not completed)."""
    d = table.to_pydict()
    keep = [i for i in range(table.num_rows) if d["controller"][i] == family
            and all(d[k][i] == v for k, v in where.items())]  # fmt: skip
    return np.array(
        [
            float(d["tracking_rmse_m"][i])
            if d["status"][i] == "completed" and d["tracking_rmse_m"][i] is not None
            else math.inf
            for i in keep
        ]
    )


def _point(t: Trial) -> dict[str, Any]:
    return {
        "trial": t.slot,
        "gain_budget": t.gain_budget,
        "noise_budget_rad_s": t.noise_budget,
        "median_tracking_rmse_m": t.median_rmse,
    }


def _median(v: np.ndarray) -> float:
    return float(np.median(v)) if v.size else math.nan


def _paired(table: pa.Table, where: dict[str, str], families: list[str], seed: int) -> Any:
    """:func:`cadc.campaign.summarize` of the rows matching ``where``, campaigns pooled (each
    flight numbered apart by its campaign)."""
    d = table.to_pydict()
    keep = [i for i in range(table.num_rows) if all(d[k][i] == v for k, v in where.items())]
    names = list(dict.fromkeys(d["campaign"][i] for i in keep))
    sub = pa.table({
        "flight": [names.index(d["campaign"][i]) * 1_000_000 + d["flight"][i] for i in keep],
        "controller": [d["controller"][i] for i in keep],
        "status": [d["status"][i] for i in keep],
        "tracking_rmse_m": [d["tracking_rmse_m"][i] for i in keep],
    })  # fmt: skip
    return summarize(sub, families, seed)


def contest_numbers(
    flown: Sequence[Flown], table: pa.Table, trials: dict[str, list[Trial]],
    budgets: dict[str, Any],
) -> dict[str, Any]:  # fmt: skip
    """The contest's numbers from its flights table and the search's trials (module docstring)."""
    families = list(trials)
    doc: dict[str, Any] = {"families": {}, "manoeuvres": [], "verdicts": {}}
    for fam in families:
        ts = trials[fam]
        pts = [t for t in ts if t.state == "complete" and math.isfinite(t.median_rmse)]
        pts.sort(key=lambda t: t.slot)
        y = [t.median_rmse for t in pts]
        best = ts[0] if ts and math.isfinite(ts[0].median_rmse) else None
        train = scores(table, fam, {"set": "training"})
        val = scores(table, fam, {"set": "validation"})
        entry: dict[str, Any] = {
            "trials": len(ts),
            **{s: sum(t.state == s for t in ts) for s in ("complete", "pruned", "failed")},
            "points": [_point(t) for t in pts],
            "gain_front": [pts[i].slot for i in pareto_front([t.gain_budget for t in pts], y)],
            "noise_front": [pts[i].slot for i in pareto_front([t.noise_budget for t in pts], y)],
            "chosen": best.record() if best else None,
            "training_median_m": best.median_rmse if best else math.nan,
            "training_reflown_median_m": _median(train),
            "validation_median_m": _median(val),
            "validation_completed": int(np.isfinite(val).sum()),
            "validation_flown": int(val.size),
            "robustness_median_m": _median(scores(table, fam, {"set": "robustness"})),
        }
        entry["generalisation_ratio"] = (
            entry["validation_median_m"] / entry["training_median_m"] if best else math.nan
        )
        doc["families"][fam] = entry
    for f in flown:
        name = f.plan.campaign.name
        row: dict[str, Any] = {"set": f.set, "campaign": name, "seed": f.plan.campaign.seed,
                               "flights": f.flights, "families": {}}  # fmt: skip
        for fam in families:
            v = scores(table, fam, {"set": f.set, "campaign": name})
            row["families"][fam] = {
                "median_tracking_rmse_m": _median(v),
                "completed": int(np.isfinite(v).sum()),
                "flown": int(v.size),
            }
        doc["manoeuvres"].append(row)
    if "chadc" in families and len(families) > 1:
        order = ["chadc", *(f for f in families if f != "chadc")]
        for f, row in zip(flown, doc["manoeuvres"], strict=True):
            where = {"set": f.set, "campaign": f.plan.campaign.name}
            summ = _paired(table, where, order, f.plan.campaign.seed)
            row["pairs"] = {o: summ["pairs"][f"chadc vs {o}"] for o in order[1:]}
        for s, label in (("validation", "validation"), ("robustness", ROBUSTNESS)):
            seeds = [f.plan.campaign.seed for f in flown if f.set == s]
            if not seeds:
                continue
            summ = _paired(table, {"set": s}, order, seeds[0])
            pairs = {o: summ["pairs"][f"chadc vs {o}"] for o in order[1:]}
            doc["verdicts"][label] = {"bootstrap_seed": seeds[0], "pairs": pairs}
    doc["targets"] = targets(doc)
    doc["budgets"] = budgets
    return doc


def targets(doc: dict[str, Any]) -> dict[str, Any]:
    """Whether the targets (:data:`TARGETS`) are met: per verdict and opponent, on the point
    estimates and on the intervals' far ends; per family, its generalisation ratio."""
    out: dict[str, Any] = {"thresholds": dict(TARGETS), "verdicts": {}, "generalisation": {}}
    w, r = TARGETS["win_rate"], TARGETS["median_ratio"]
    for label, v in doc["verdicts"].items():
        for opp, p in v["pairs"].items():
            win, ratio = p["win_rate"], p["median_ratio_tracking_rmse"]
            lo, hi = p["win_rate_ci95"][0], p["median_ratio_ci95"][1]
            out["verdicts"][f"{label}: chadc vs {opp}"] = {
                "win_rate": win is not None and win >= w,
                "median_ratio": ratio is not None and ratio <= r,
                "met": win is not None and ratio is not None and win >= w and ratio <= r,
                "met_by_interval": lo is not None and hi is not None and lo >= w and hi <= r,
            }
    for fam, e in doc["families"].items():
        g = e["generalisation_ratio"]
        out["generalisation"][fam] = bool(math.isfinite(g) and g <= TARGETS["generalisation"])
    out["all_met"] = bool(
        out["verdicts"]
        and all(v["met"] for v in out["verdicts"].values())
        and all(out["generalisation"].values())
    )
    return out


def measure_contest(
    folder: str | Path, *, validate_flights: int = 100, robustness_flights: int = 200,
    storage: str | None = None, workers: int | None = None, scheduler: str | None = None,
    engine: str = "compiled", echo: Callable[[str], None] = print,
) -> tuple[dict[str, Any], pa.Table]:  # fmt: skip
    """The contest of the search in ``folder``: its numbers (:func:`contest_numbers`, with what
    was flown, where and how long) and its flights table."""
    if validate_flights < 0 or robustness_flights < 0:
        raise ConfigError("--validate-flights, --robustness-flights: expected >= 0")
    record, trials, source = load_search(folder, storage)
    families = sorted(trials, key=lambda f: (f != "chadc", FAMILIES.index(f)))
    trials = {f: trials[f] for f in families}
    flown = contest_plans(record, families, validate_flights, robustness_flights)
    params = controller_model([f.plan for f in flown if f.set == "training"])
    max_gain = float(record["budgets"]["max_gain"])
    designs: dict[str, Gains] = {}
    for fam in families:
        best = trials[fam][0] if trials[fam] else None
        if best is None or not math.isfinite(best.median_rmse):
            raise ConfigError(f"{folder}: {fam} has no completed trial; its search found no design")
        designs[fam] = synthesize_design(fam, best.design, params, max_gain)
    start = time.perf_counter()
    pool = open_pool(workers, scheduler)
    echo(f"flying {sum(f.flights for f in flown)} flights x {len(families)} designs "
         f"on {pool.where}")  # fmt: skip
    try:
        table = fly_contest(flown, designs, pool, engine)
    finally:
        pool.close()
    doc = contest_numbers(flown, table, trials, record["budgets"])
    doc["search"] = {
        "folder": str(folder),
        "command": record["command"],
        "storage": record["storage"],
        "study": record["study"],
        "trials_from": source,
        "search": record["search"],
    }
    doc["flown"] = [
        {"set": f.set, "campaign": f.plan.campaign.name, "seed": f.plan.campaign.seed,
         "flights": f.flights}
        for f in flown
    ]  # fmt: skip
    doc["where"] = pool.where
    doc["wall_time_s"] = time.perf_counter() - start
    return doc, table
