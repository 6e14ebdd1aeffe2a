"""Design search under budgets (docs/guide/fairness.md): gain and noise budgets, the training
and validation sets, ``cadc tune``'s Optuna search."""

from cadc.campaigns import SETS
from cadc.tune.budgets import DEFAULT_NOISE, gain_budget, noise_budget
from cadc.tune.flights import expand_sets, fly_designs, load_set, rounds, with_seed
from cadc.tune.search import Trial, finished_trials, tune
from cadc.tune.space import FAMILIES, default_designs, draw_design, synthesize_design

__all__ = [
    "DEFAULT_NOISE",
    "FAMILIES",
    "SETS",
    "Trial",
    "default_designs",
    "draw_design",
    "expand_sets",
    "finished_trials",
    "fly_designs",
    "gain_budget",
    "load_set",
    "noise_budget",
    "rounds",
    "synthesize_design",
    "tune",
    "with_seed",
]
