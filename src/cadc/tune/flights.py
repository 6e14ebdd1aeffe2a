"""What a trial flies: the training and validation sets, their flights in rounds, and the two
tasks a trial is made of (its budgets, then its flights through the campaign engine).

A **campaign set** is a list of campaigns, one manoeuvre each (a campaign varies one base
scenario); the built-in sets are :data:`cadc.campaigns.SETS`. A trial flies ``flights``
flights of every campaign of its set, in **rounds**: round ``r`` is flight ``r`` of each
campaign, in the set's order, so every round covers every manoeuvre and the running median
after each round is a fair early guess of the final score. Every family flies the same rounds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from cadc.campaign import CampaignPlan, load_campaign
from cadc.campaign.run import fly_batch, gain_key
from cadc.campaigns import SETS
from cadc.errors import CadcError, ConfigError
from cadc.params import QuadrotorParams
from cadc.tune.budgets import gain_budget, noise_budget
from cadc.tune.space import Gains, synthesize_design

#: One flight of one campaign of a set: (campaign index, flight number)
Flight = tuple[int, int]


def expand_sets(names: Sequence[str]) -> list[str]:
    """Campaign names and files, with each set name replaced by its campaigns (order kept)."""
    out: list[str] = []
    for n in names:
        out += list(SETS.get(n, (n,)))
    if not out:
        raise ConfigError("--campaign: expected at least one campaign or set")
    if len(set(out)) != len(out):
        dup = sorted({n for n in out if out.count(n) > 1})
        raise ConfigError(f"--campaign: {dup[0]} is named twice; name each campaign once")
    return out


def with_seed(plan: CampaignPlan, seed: int) -> CampaignPlan:
    """The same campaign drawn from another root seed."""
    campaign = plan.campaign.model_copy(update={"seed": int(seed)})
    return dataclasses.replace(plan, campaign=campaign)


def load_set(names: Sequence[str], seed: int | None = None) -> list[CampaignPlan]:
    """The campaigns of ``names`` (sets expanded); with ``seed``, campaign ``i`` is drawn from
    root seed ``seed + i`` instead of its file's."""
    plans = [load_campaign(n) for n in expand_sets(names)]
    if seed is not None:
        plans = [with_seed(p, seed + i) for i, p in enumerate(plans)]
    return plans


def controller_model(plans: Sequence[CampaignPlan]) -> QuadrotorParams:
    """The ``[vehicle]`` (the controller's model) the campaigns share; ``ConfigError`` if not."""
    models = [QuadrotorParams(**p.base_raw["vehicle"]) for p in plans]
    for p, m in zip(plans, models, strict=True):
        if m != models[0]:
            raise ConfigError(
                f"--campaign: {p.campaign.name}'s [vehicle] differs from "
                f"{plans[0].campaign.name}'s; the designs of one search are synthesised for one "
                "vehicle model (vary [plant] keys for a mismatched vehicle)"
            )
    return models[0]


def rounds(plans: Sequence[CampaignPlan], flights: int) -> list[list[Flight]]:
    """``flights`` rounds, each flight ``r`` of every campaign (``ConfigError`` if one has
    fewer flights)."""
    if flights < 1:
        raise ConfigError(f"--flights: expected a positive number per campaign, got {flights}")
    for p in plans:
        if p.flights < flights:
            raise ConfigError(
                f"--flights {flights}: {p.campaign.name} has {p.flights} flights; ask for fewer"
            )
    return [[(c, r) for c in range(len(plans))] for r in range(flights)]


def for_family(plans: Sequence[CampaignPlan], family: str) -> list[CampaignPlan]:
    """The plans with ``family`` as their only controller (each flight then flies it alone)."""
    return [
        dataclasses.replace(p, campaign=p.campaign.model_copy(update={"controllers": [family]}))
        for p in plans
    ]


# -- the tasks (run in this process or on a worker) ---------------------------------------------


def prepare_task(
    family: str,
    design: dict[str, float],
    params: QuadrotorParams,
    max_gain: float,
    sensors: dict[str, Any] | None,
) -> dict[str, Any]:
    """A design's gains and both budgets, or why there are none (``error``)."""
    try:
        g = synthesize_design(family, design, params, max_gain)
    except CadcError as exc:
        return {"error": f"synthesis failed: {str(exc)[:120]}"}
    return {
        "gains": g,
        "gain_budget": gain_budget(g, params),
        "noise_budget": noise_budget(g, params, sensors=sensors),
    }


def fly_task(
    plans: Sequence[CampaignPlan], gains: Gains, flights: Sequence[Flight], engine: str
) -> list[tuple[float, str]]:
    """Fly ``flights`` of single-controller ``plans`` (:func:`for_family`) with ``gains`` through
    the campaign engine (:func:`cadc.campaign.run.fly_batch`): per flight its tracking RMSE [m]
    and, when it did not complete (inf), why."""
    out = []
    for c, k in flights:
        plan = plans[c]
        family = plan.controllers[0]
        try:
            keys = {gain_key(plan.scenario(plan.draw(k)).with_controller(family)): gains}
        except Exception:
            keys = {}  # an impossible draw: the engine records the flight's error
        row = fly_batch(plan, [k], keys, None, engine)["rows"][0]
        out.append(score(row, f"{plan.campaign.name} flight {k}"))
    return out


def score(row: dict[str, Any], label: str) -> tuple[float, str]:
    """A campaign row's score: its tracking RMSE, or inf and why it does not count."""
    rmse = row.get("tracking_rmse_m")
    if row.get("status") != "completed":
        return math.inf, f"{label}: {row.get('status')}: {row.get('message')}"
    if rmse is None or not math.isfinite(float(rmse)):
        return math.inf, f"{label}: completed with a non-finite tracking RMSE ({rmse})"
    return float(rmse), ""


def fly_designs(
    plan: CampaignPlan,
    flights: Sequence[int],
    family: str,
    gains: Gains,
    why: list[str] | None = None,
) -> list[float]:
    """Tracking RMSE [m] of ``flights`` of ``plan`` flown by ``gains`` here (inf: not completed);
    ``why``, when given, gets one line per flight that did not complete."""
    got = fly_task(for_family([plan], family), gains, [(0, k) for k in flights], "compiled")
    if why is not None:
        why += [n for _, n in got if n]
    return [x for x, _ in got]
