"""The searched designs behind docs/figures/pareto.png: one pool per family, scored on training.

Usage: python docs/scripts/tune_pool.py FAMILY CANDIDATES FLIGHTS OUT.json
(robustness-square-ideal drawn from seed 1, its first FLIGHTS flights; designs up to max |K| 250).

The pools in docs/data/ came from the seeded random search ``cadc tune`` had before its Optuna
search (at commit 49b96ec, ``candidates=N``); this script now runs the Optuna search with the
random sampler, which draws other designs.
"""

import json
import sys
import time

from cadc.campaign import load_campaign
from cadc.tune import tune, with_seed

family, n, flights, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
plan = with_seed(load_campaign("robustness-square-ideal"), 1)
t0 = time.perf_counter()
done = []


def progress(t):
    done.append(t.record())
    print(f"{time.perf_counter() - t0:7.1f}s", json.dumps(t.record()), flush=True)


trials = tune(
    family,
    [plan],
    flights=flights,
    trials=n,
    max_gain=250.0,
    progress=progress,
    sampler="random",
    seed=11 if family == "chadc" else 12,
)
with open(out, "w") as f:
    json.dump(
        {
            "family": family,
            "flights": flights,
            "training_seed": 1,
            "max_gain": 250.0,
            "trials": [t.record() for t in trials],
            "wall_s": time.perf_counter() - t0,
        },
        f,
        indent=1,
    )
