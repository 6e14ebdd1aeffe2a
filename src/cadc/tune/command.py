"""What ``cadc synth`` and ``cadc tune`` do, kept out of the thin command line."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cadc.campaign import load_campaign
from cadc.errors import ConfigError
from cadc.params import QuadrotorParams
from cadc.tune.search import Gains, Trial, fly_designs, tune, with_seed


def synthesize_named(controller: str, mass: float, **kw: Any) -> Gains:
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


def _synthesised(controller: str) -> None:
    """ConfigError unless ``controller`` is a family with synthesised gains."""
    if controller not in ("chadc", "hinf-integral"):
        raise ConfigError(
            f"--controller: {controller} has no synthesised gains (the SE(3) controller's are "
            "the [inner.se3] table); synth and tune take chadc or hinf-integral"
        )


def _pair(v: Any) -> tuple[float, float] | None:
    # typer gives None or an empty tuple when a two-value option is not given
    if not v or any(x is None for x in v):
        return None
    return (float(v[0]), float(v[1]))


def run_tune(
    controller: str,
    source: str,
    *,
    flights: int,
    seed: int,
    candidates: int,
    search_seed: int,
    max_gain: float,
    max_noise: float | None,
    validate_flights: int,
    validate_seed: int,
    command: str,
    echo: Callable[[str], None] = print,
) -> tuple[dict[str, Any], Gains | None]:
    """``cadc tune``: the search on the training seed, the best on the validation seed.

    Returns the record (every trial, the budgets, the best, the validation) and the best gains
    (None when no design within the budgets completed a training flight: the record is complete
    then too, every trial with the reason it scored inf).
    """
    _synthesised(controller)
    if seed == validate_seed:
        raise ConfigError("--validate-seed: must differ from --seed (the training seed)")
    if validate_flights < 0:
        raise ConfigError(f"--validate-flights: expected >= 0, got {validate_flights}")
    train = with_seed(load_campaign(source), seed)

    def progress(t: Trial) -> None:
        r = t.record()
        echo(
            f"max|K| {r['gain_budget']:7.1f}  noise {r['noise_budget_rad_s']:6.2f} rad/s  "
            f"median RMSE {r['median_tracking_rmse_m']:.4f} m  {r['note']}"
        )
        for line in r["not_completed"]:
            echo(f"  {line}")

    trials = tune(
        controller,
        train,
        flights=min(flights, train.flights),
        candidates=candidates,
        max_gain=max_gain,
        max_noise=max_noise,
        search_seed=search_seed,
        progress=progress,
    )
    best = trials[0]
    doc: dict[str, Any] = {
        "command": command,
        "controller": controller,
        "campaign": source,
        "training": {"seed": seed, "flights": flights},
        "budgets": {"max_gain": max_gain, "max_noise_rad_s": max_noise},
        "best": best.record(),
        "trials": [t.record() for t in trials],
    }
    if best.gains is None or not math.isfinite(best.median_rmse):
        return doc, None
    echo(f"best: {best.record()}")
    if validate_flights > 0:
        val = with_seed(load_campaign(source, flights=validate_flights), validate_seed)
        why: list[str] = []
        rm = fly_designs(val, range(validate_flights), controller, best.gains, why)
        doc["validation"] = {
            "seed": validate_seed,
            "flights": validate_flights,
            "median_tracking_rmse_m": float(np.median(rm)),
            "completed": int(sum(math.isfinite(r) for r in rm)),
            "not_completed": why,
        }
        echo(f"validation: {doc['validation']}")
    return doc, best.gains
