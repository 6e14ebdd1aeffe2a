"""What ``cadc synth`` and ``cadc tune`` do, kept out of the thin command line."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cadc.campaign import CampaignPlan
from cadc.errors import ConfigError
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains
from cadc.params import QuadrotorParams
from cadc.tune.flights import expand_sets, fly_task, for_family, load_set, rounds
from cadc.tune.pool import Pool, open_pool
from cadc.tune.search import Trial, tune
from cadc.tune.space import FAMILIES, Gains

#: the study database ``cadc tune`` keeps in its output folder unless given ``--storage``
STORAGE_FILE = "tune.db"


def synthesize_named(controller: str, mass: float, **kw: Any) -> ChadcGains | IntegralHinfGains:
    """``cadc synth``: CHADC or the baseline for a vehicle of ``mass``, with the options given.

    ``decay``/``radius`` of None take the family's defaults; ``observer_translational`` and
    ``observer_rotational`` are (decay, radius) pairs or empty.
    """
    from cadc.inner.synthesis.baseline import synthesize_integral_hinf
    from cadc.inner.synthesis.lmi import synthesize_chadc

    _synthesised(controller)
    params = QuadrotorParams(mass=mass)
    region = {k: kw[k] for k in ("decay", "radius") if kw.get(k) is not None}
    if controller == "chadc":
        return synthesize_chadc(
            params,
            gamma=kw["gamma"],
            lam=kw["lam"],
            observer_translational=_pair(kw.get("observer_translational")),
            observer_rotational=_pair(kw.get("observer_rotational")),
            **region,
        )
    return synthesize_integral_hinf(
        params, integral_weight=kw["integral_weight"], gamma_slack=kw["gamma_slack"], **region
    )


def _synthesised(controller: str) -> None:  # cadc synth
    """ConfigError unless ``controller`` is a family with synthesised gains."""
    if controller not in ("chadc", "hinf-integral"):
        raise ConfigError(
            f"--controller: {controller} has no synthesised gains (the SE(3) controller's are "
            "the [inner.se3] table); synth takes chadc or hinf-integral"
        )


def _pair(v: Any) -> tuple[float, float] | None:
    # typer gives None or an empty tuple when a two-value option is not given
    if not v or any(x is None for x in v):
        return None
    return (float(v[0]), float(v[1]))


def run_tune(
    opts: dict[str, Any], *, command: str, echo: Callable[[str], None] = print
) -> tuple[dict[str, Any], bool]:
    """``cadc tune``: each family's search on the training set, its best on the validation set.

    ``opts`` are the command's options by name (``controller`` a list of families, ``campaign``
    and ``validate`` lists of campaigns or sets, ``out`` the output folder, ...). Writes
    ``out/record.json`` (every trial of every family, the budgets, the bests, their validation;
    rewritten after each family, and also when nothing completed: every trial with the reason
    it scored inf), ``out/FAMILY.toml`` (each best design) and, without ``--storage``, the
    studies in ``out/tune.db``. Returns the record and whether every family found a design.
    """
    families = list(dict.fromkeys(str(c) for c in opts["controller"])) or ["chadc"]
    for f in families:
        if f not in FAMILIES:
            raise ConfigError(f"--controller: expected one of {list(FAMILIES)}, got {f!r}")
    if opts["validate_flights"] < 0:
        raise ConfigError(f"--validate-flights: expected >= 0, got {opts['validate_flights']}")
    train = load_set(opts["campaign"], opts["seed"])
    rounds(train, opts["flights"])  # checked before anything runs
    val_set = load_set(opts["validate"])  # recorded for the contest even when not flown
    val = val_set if opts["validate_flights"] > 0 else []
    if val:
        rounds(val, opts["validate_flights"])
    _other_seeds(train, val)
    out = Path(opts["out"])
    out.mkdir(parents=True, exist_ok=True)
    storage = opts["storage"] or f"sqlite:///{(out / STORAGE_FILE).resolve()}"
    doc: dict[str, Any] = {
        "command": command,
        "storage": storage,
        "study": opts["study"],
        "training": _describe(train, opts["flights"], opts["campaign"]),
        "validation": _describe(val_set, opts["validate_flights"], opts["validate"]),
        "budgets": {"max_gain": opts["max_gain"], "max_noise_rad_s": opts["max_noise"]},
        "search": {k: opts[k] for k in ("trials", "batch", "sampler", "search_seed", "prune")},
        "families": {},
    }
    pool = open_pool(opts["workers"], opts["scheduler"])
    echo(f"searching on {pool.where}; studies in {storage}")
    found = True
    try:
        for family in families:

            def progress(t: Trial, family: str = family) -> None:
                echo(trial_line(t))
                for line in t.not_completed[:3]:
                    echo(f"  {line}")

            trials = tune(
                family, train, flights=opts["flights"], trials=opts["trials"],
                max_gain=opts["max_gain"], max_noise=opts["max_noise"],
                seed=opts["search_seed"], batch=opts["batch"], sampler=opts["sampler"],
                storage=storage, study=opts["study"], prune=opts["prune"], pool=pool,
                progress=progress,
            )  # fmt: skip
            entry = _family_record(family, trials)
            best = trials[0] if trials else None
            if best is None or best.gains is None:
                found = False
            else:
                echo(f"{family}: best {trial_line(best)}")
                entry["file"] = str(write_design(out / f"{family}.toml", best.gains, command))
                if val:
                    entry["validation"] = validate(family, val, opts["validate_flights"],
                                                   best.gains, pool)  # fmt: skip
                    echo(f"{family}: validation median RMSE "
                         f"{entry['validation']['median_tracking_rmse_m']:.4f} m")  # fmt: skip
            doc["families"][family] = entry
            (out / "record.json").write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n")
    finally:
        pool.close()
    return doc, found


def trial_line(t: Trial) -> str:
    """One line per finished trial (the search's progress)."""
    return (
        f"{t.family} #{t.slot:<3d} {t.state:<8s} max|K| {t.gain_budget:7.1f}  "
        f"noise {t.noise_budget:6.2f} rad/s  median RMSE {t.median_rmse:.4f} m  {t.note}"
    ).rstrip()


def _other_seeds(train: Sequence[CampaignPlan], val: Sequence[CampaignPlan]) -> None:
    seen = {(p.campaign.name, p.campaign.seed) for p in train}
    for p in val:
        if (p.campaign.name, p.campaign.seed) in seen:
            raise ConfigError(
                f"--validate: {p.campaign.name} with seed {p.campaign.seed} is also a training "
                "campaign; validate on other seeds (--seed S draws training from S, S + 1, ...)"
            )


def _describe(plans: Sequence[CampaignPlan], flights: int, names: Sequence[str]) -> dict[str, Any]:
    return {
        "campaigns": [{"name": p.campaign.name, "seed": p.campaign.seed} for p in plans],
        "sources": expand_sets(names),  # what loads each (a built-in name or a file)
        "flights_per_campaign": flights,
    }


def _family_record(family: str, trials: list[Trial]) -> dict[str, Any]:
    counts = {s: sum(t.state == s for t in trials) for s in ("complete", "pruned", "failed")}
    return {
        "best": trials[0].record() if trials else None,
        "finished": len(trials),
        **counts,
        "trials": [t.record() for t in sorted(trials, key=lambda t: t.slot)],
    }


def validate(
    family: str, plans: Sequence[CampaignPlan], flights: int, gains: Gains, pool: Pool
) -> dict[str, Any]:
    """A design flown on ``flights`` flights of each of ``plans``: median RMSE, per campaign."""
    own = for_family(plans, family)
    handle = pool.share(own)
    tids = {pool.submit(fly_task, handle, gains, r, "compiled"): i
            for i, r in enumerate(rounds(plans, flights))}  # fmt: skip
    got: dict[int, list[tuple[float, str]]] = {}
    while len(got) < len(tids):
        tid, ok, res = pool.next()
        if not ok:
            raise res
        got[tids[tid]] = res
    scores = [s for i in sorted(got) for s in got[i]]
    rm = [x for x, _ in scores]
    per = {p.campaign.name: float(np.median(rm[i :: len(plans)])) for i, p in enumerate(plans)}
    return {
        "median_tracking_rmse_m": float(np.median(rm)),
        "completed": int(sum(math.isfinite(r) for r in rm)),
        "flown": len(rm),
        "per_campaign_median_m": per,
        "not_completed": [n for _, n in scores if n],
    }


def write_design(path: Path, gains: Gains, command: str) -> Path:
    """The best design as a gains file (CHADC, the baseline) or an ``[inner]`` table (SE(3),
    whose gains a scenario holds)."""
    from cadc.inner.se3 import Se3Gains
    from cadc.inner.synthesis import save_gains

    if not isinstance(gains, Se3Gains):
        return save_gains(path, gains, command=command)
    import tomli_w

    table = {k: getattr(gains, k).tolist() for k in ("kp", "kv", "kR", "kOmega")}
    text = tomli_w.dumps({"inner": {"controller": "se3", "se3": table}})
    path.write_text(f"# {command}\n# lay this [inner] table over a scenario's\n{text}")
    return path
