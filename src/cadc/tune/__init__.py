"""Design search under budgets (docs/guide/fairness.md): gain and noise budgets, ``cadc tune``'s
search."""

from cadc.tune.budgets import DEFAULT_NOISE, gain_budget, noise_budget
from cadc.tune.search import FAMILIES, Trial, draw_designs, fly_designs, tune, with_seed

__all__ = [
    "DEFAULT_NOISE",
    "FAMILIES",
    "Trial",
    "draw_designs",
    "fly_designs",
    "gain_budget",
    "noise_budget",
    "tune",
    "with_seed",
]
