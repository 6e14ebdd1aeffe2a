"""The design search of docs/guide/fairness.md: each family's design parameters under the same
budgets.

A small random search (seeded, so the same call searches the same designs): every candidate is
synthesised, its gain budget (:func:`~cadc.tune.budgets.gain_budget`) and noise budget
(:func:`~cadc.tune.budgets.noise_budget`) measured, and, if it respects both bounds, flown on
the first ``flights`` flights of a training campaign (its own seed). The score is the median
tracking RMSE over those flights, a flight that did not complete counting as infinitely bad;
each such flight is named in the trial's ``not_completed`` (its number, status and message), so a
score of inf always says why.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cadc.campaign import CampaignPlan
from cadc.errors import CadcError, ConfigError
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains
from cadc.params import QuadrotorParams
from cadc.sim.simulator import simulate
from cadc.tune.budgets import gain_budget, noise_budget

Gains = ChadcGains | IntegralHinfGains
FAMILIES = ("chadc", "hinf-integral")

#: What the search draws, per family: name -> (low, high), log-uniform unless noted.
#: CHADC: gamma and lambda of Theorem 5.1; the observer's translational and rotational
#: bandwidths (the decay of their pole regions; radius = 4 x decay); the feedback pole region
#: (decay, radius). Baseline (docs/guide/paper.md, erratum 8): the slack above its smallest gamma,
#: the integral
#: weight, its pole region (decay, radius; max |K| grows about as radius^3.8).
CHADC_SPACE: dict[str, tuple[float, float]] = {
    "gamma": (0.05, 0.8),
    "lam": (0.5, 3.0),
    "observer_translational": (0.5, 8.0),
    "observer_rotational": (2.0, 30.0),
    "decay": (0.5, 2.5),
    "radius": (5.0, 20.0),
}
BASELINE_SPACE: dict[str, tuple[float, float]] = {
    "gamma_slack": (0.02, 1.0),
    "integral_weight": (0.05, 2.0),
    "decay": (0.3, 2.0),
    "radius": (2.5, 14.0),
}


def draw_designs(family: str, n: int, seed: int) -> list[dict[str, float]]:
    """``n`` designs of ``family`` drawn log-uniformly from its space (the first: the default)."""
    space = _space(family)
    rng = np.random.default_rng(seed)
    first = (
        {"gamma": 0.8, "lam": 2.0, "observer_translational": 0.5, "observer_rotational": 0.5}
        | {"decay": 1.0, "radius": 12.0}
        if family == "chadc"
        else {"gamma_slack": 0.1, "integral_weight": 0.3, "decay": 0.5, "radius": 5.0}
    )
    out = [first]
    for _ in range(max(0, n - 1)):
        d = {k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in space.items()}
        if d["radius"] <= 2.0 * d["decay"]:
            d["radius"] = 2.0 * d["decay"] + 1.0
        out.append(d)
    return out


def _space(family: str) -> dict[str, tuple[float, float]]:
    if family not in FAMILIES:
        raise ConfigError(f"family: expected one of {list(FAMILIES)}, got {family!r}")
    return CHADC_SPACE if family == "chadc" else BASELINE_SPACE


#: baseline design whose pole radius is searched up to the gain budget (docs/guide/paper.md's rule)
BUDGET_RADIUS = {"gamma_slack": 0.1, "integral_weight": 0.3, "decay": 0.5, "radius_search": 12.0}


def synthesize_design(
    family: str, design: dict[str, float], params: QuadrotorParams, max_gain: float = math.inf
) -> Gains:
    """The gains of one design (``SynthesisError`` when its LMIs fail).

    A baseline design with ``radius_search`` (instead of ``radius``) takes the largest pole
    radius up to that value whose gain stays within ``max_gain``: the equal-budget rule of
    docs/guide/paper.md, searched as one more candidate.
    """
    if family == "chadc":
        from cadc.inner.synthesis.lmi import synthesize_chadc

        t, r = design["observer_translational"], design["observer_rotational"]
        return synthesize_chadc(
            params,
            gamma=design["gamma"],
            lam=design["lam"],
            decay=design["decay"],
            radius=design["radius"],
            observer_translational=(t, 4.0 * t),
            observer_rotational=(r, 4.0 * r),
        )
    from cadc.inner.synthesis.baseline import synthesize_integral_hinf

    return synthesize_integral_hinf(
        params,
        integral_weight=design["integral_weight"],
        gamma_slack=design["gamma_slack"],
        decay=design["decay"],
        radius=design.get("radius", design.get("radius_search", 12.0)),
        max_gain=max_gain if "radius_search" in design and math.isfinite(max_gain) else None,
    )


def fly_designs(
    plan: CampaignPlan,
    flights: Sequence[int],
    family: str,
    gains: Gains,
    why: list[str] | None = None,
) -> list[float]:
    """Tracking RMSE [m] of ``flights`` of ``plan`` flown by ``gains`` (inf: not completed).

    A flight that did not complete (diverged, non-finite, an error that raised) scores inf;
    ``why``, when given, gets one line per such flight: its number, its status and message.
    """
    out = []
    for k in flights:
        try:
            sc = plan.scenario(plan.draw(k)).with_controller(family)
            res = simulate(sc, gains=gains)
            rmse = float(res.metrics["tracking_rmse_m"])
            if not res.ok:
                note = f"flight {k}: {res.status.value}: {res.message}"
            elif not math.isfinite(rmse):
                note = f"flight {k}: completed with a non-finite tracking RMSE ({rmse})"
            else:
                note = ""
        except CadcError as exc:
            rmse, note = math.inf, f"flight {k}: error: {type(exc).__name__}: {exc}"
        out.append(math.inf if note else rmse)
        if note and why is not None:
            why.append(note)
    return out


def with_seed(plan: CampaignPlan, seed: int) -> CampaignPlan:
    """The same campaign drawn from another root seed."""
    campaign = plan.campaign.model_copy(update={"seed": int(seed)})
    return dataclasses.replace(plan, campaign=campaign)


@dataclass
class Trial:
    """One searched design: its parameters, budgets and training score."""

    family: str
    design: dict[str, float]
    gain_budget: float = math.nan
    noise_budget: float = math.nan
    median_rmse: float = math.inf
    rmses: list[float] = field(default_factory=list)
    note: str = ""
    #: one line per training flight that scored inf: its number, status and message
    not_completed: list[str] = field(default_factory=list)
    gains: Gains | None = field(default=None, repr=False)

    def record(self) -> dict[str, Any]:
        return {
            "family": self.family,
            "design": self.design,
            "gain_budget": self.gain_budget,
            "noise_budget_rad_s": self.noise_budget,
            "median_tracking_rmse_m": self.median_rmse,
            "completed": int(sum(math.isfinite(r) for r in self.rmses)),
            "flown": len(self.rmses),
            "note": self.note,
            "not_completed": list(self.not_completed),
        }


def tune(
    family: str,
    plan: CampaignPlan,
    *,
    flights: int,
    candidates: int,
    max_gain: float,
    max_noise: float | None = None,
    search_seed: int = 0,
    params: QuadrotorParams | None = None,
    sensors: dict[str, Any] | None = None,
    progress: Callable[[Trial], None] | None = None,
) -> list[Trial]:
    """Search ``family``'s design space: every trial, the best first (by training median RMSE).

    Parameters
    ----------
    family : "chadc" or "hinf-integral"
    plan : CampaignPlan
        The training campaign (its seed is the training seed); its first ``flights`` flights.
    flights, candidates : int
        Training flights per design, designs drawn.
    max_gain : float
        Gain budget: designs with ``max |K|`` above it are rejected before they fly.
    max_noise : float, optional
        Noise budget [rad/s]: designs above it are rejected (use it where sensors are noisy).
    search_seed : int
        Seed of the random search. The baseline also gets :data:`BUDGET_RADIUS`, its pole
        radius searched up to ``max_gain``, so that the search never does worse than
        docs/guide/paper.md's
        equal-budget rule.
    params : QuadrotorParams, optional
        The controller's model; the campaign's ``[vehicle]`` when omitted.
    sensors : dict, optional
        ``[sensors]`` noise of the noise budget.
    """
    if flights < 1 or candidates < 1:
        raise ConfigError("flights and candidates: expected positive numbers")
    if not max_gain > 0:
        raise ConfigError(f"max_gain: expected > 0, got {max_gain!r}")
    params = QuadrotorParams(**plan.base_raw["vehicle"]) if params is None else params
    trials = []
    designs = draw_designs(family, candidates, search_seed)
    if family == "hinf-integral":
        designs.insert(0, dict(BUDGET_RADIUS))
    for design in designs:
        trial = Trial(family, design)
        try:
            g = synthesize_design(family, design, params, max_gain)
        except CadcError as exc:
            trial.note = f"synthesis failed: {str(exc)[:120]}"
            if progress is not None:
                progress(trial)
            trials.append(trial)
            continue
        trial.gains = g
        trial.gain_budget = gain_budget(g)
        trial.noise_budget = noise_budget(g, params, sensors=sensors)
        if trial.gain_budget > max_gain * (1 + 1e-9):
            trial.note = "over the gain budget"
        elif max_noise is not None and trial.noise_budget > max_noise:
            trial.note = "over the noise budget"
        else:
            trial.rmses = fly_designs(plan, range(flights), family, g, trial.not_completed)
            trial.median_rmse = float(np.median(trial.rmses))
            if trial.not_completed:
                trial.note = f"{len(trial.not_completed)} of {flights} flights not completed"
        if progress is not None:
            progress(trial)
        trials.append(trial)
    trials.sort(key=lambda t: (t.median_rmse, t.gain_budget))
    return trials
