"""docs/figures/pareto.png and src/cadc/inner/synthesis/designs/pareto.json
(docs/guide/fairness.md).

Usage (after docs/scripts/tune_pool.py for both families):
    python docs/scripts/pareto.py POOL_CHADC.json POOL_HINF.json VALIDATION_FLIGHTS

Adds to the baseline's pool its equal-budget design (pole radius searched up to each budget,
docs/guide/paper.md's rule) at every budget of the front; for every budget, the best design of each
family
on the training flights (robustness-square-ideal, seed 1) is flown on VALIDATION_FLIGHTS flights of
seed 2026. The noise front uses the training medians of the designs with max |K| <= 154.
"""

import json
import math
import sys
import time

import numpy as np

from cadc.campaign import load_campaign
from cadc.params import QuadrotorParams
from cadc.report.pareto import PARETO_FILE, plot_pareto
from cadc.report.plots import save
from cadc.tune import fly_designs, gain_budget, noise_budget, with_seed
from cadc.tune.space import BUDGET_RADIUS, synthesize_design

BUDGETS = [40.0, 60.0, 100.0, 154.0, 250.0]
NOISE_GAIN = 154.0
pool_c, pool_h, n_val = sys.argv[1], sys.argv[2], int(sys.argv[3])
t0 = time.perf_counter()
params = QuadrotorParams()
trials = {
    "chadc": json.load(open(pool_c))["trials"],
    "hinf-integral": json.load(open(pool_h))["trials"],
}
flights = json.load(open(pool_c))["flights"]
for ts in trials.values():  # cadc tune's records write a design that never completed as 1e99
    for t in ts:
        if t["median_tracking_rmse_m"] >= 1e9:
            t["median_tracking_rmse_m"] = math.inf
train = with_seed(load_campaign("robustness-square-ideal"), 1)
val = with_seed(load_campaign("robustness-square-ideal", flights=max(n_val, 1)), 2026)


def finite(x):
    return x if math.isfinite(x) else None


for b in BUDGETS:
    g = synthesize_design("hinf-integral", BUDGET_RADIUS, params, b)
    rm = fly_designs(train, range(flights), "hinf-integral", g)
    trials["hinf-integral"].append(
        {
            "family": "hinf-integral",
            "design": {**BUDGET_RADIUS, "max_gain": b, "radius": g.design["radius"]},
            "gain_budget": gain_budget(g),
            "noise_budget_rad_s": noise_budget(g, params),
            "median_tracking_rmse_m": float(np.median(rm)),
            "completed": int(sum(math.isfinite(r) for r in rm)),
            "flown": len(rm),
            "note": "equal-budget rule",
        }
    )
    print(f"{time.perf_counter() - t0:6.0f}s baseline at {b}: {trials['hinf-integral'][-1]}")


def design_gains(t):
    d = dict(t["design"])
    if "max_gain" in d:
        return synthesize_design("hinf-integral", BUDGET_RADIUS, params, d["max_gain"])
    return synthesize_design(t["family"], d, params)


gain_front = {}
for fam, ts in trials.items():
    pts = []
    for b in BUDGETS:
        ok = [t for t in ts if t["gain_budget"] <= b and math.isfinite(t["median_tracking_rmse_m"])]
        if not ok:
            continue
        best = min(ok, key=lambda t: t["median_tracking_rmse_m"])
        rm = fly_designs(val, range(n_val), fam, design_gains(best)) if n_val else []
        pts.append(
            {
                "budget": b,
                "train_median_m": best["median_tracking_rmse_m"],
                "validation_median_m": finite(float(np.median(rm))) if rm else None,
                "validation_completed": int(sum(math.isfinite(r) for r in rm)),
                "validation_flights": n_val,
                "design": best["design"],
                "gain": best["gain_budget"],
                "noise_rad_s": best["noise_budget_rad_s"],
            }
        )
        print(f"{time.perf_counter() - t0:6.0f}s {fam} front at {b}: {pts[-1]}", flush=True)
    gain_front[fam] = pts

noise_front = {}
for fam, ts in trials.items():
    ok = [
        t
        for t in ts
        if t["gain_budget"] <= NOISE_GAIN and math.isfinite(t["median_tracking_rmse_m"])
    ]
    pts, best = [], math.inf
    for t in sorted(ok, key=lambda t: t["noise_budget_rad_s"]):
        if t["median_tracking_rmse_m"] < best:
            best = t["median_tracking_rmse_m"]
            pts.append(
                {
                    "budget": t["noise_budget_rad_s"],
                    "train_median_m": best,
                    "design": t["design"],
                    "gain": t["gain_budget"],
                }
            )
    noise_front[fam] = pts

for ts in trials.values():
    for t in ts:
        t["median_tracking_rmse_m"] = finite(t["median_tracking_rmse_m"]) or 1e99
data = {
    "campaign": "robustness-square-ideal",
    "training": {"seed": 1, "flights": flights},
    "validation": {"seed": 2026, "flights": n_val},
    "noise_gain": NOISE_GAIN,
    "noise_sensors": "windy-square's [sensors] noise, no delay (cadc.tune.DEFAULT_NOISE)",
    "command": "python docs/scripts/pareto.py " + " ".join(sys.argv[1:]),
    "trials": trials,
    "gain_front": gain_front,
    "noise_front": noise_front,
    "wall_s": time.perf_counter() - t0,
}
PARETO_FILE.parent.mkdir(parents=True, exist_ok=True)
PARETO_FILE.write_text(json.dumps(data, indent=1))
save(plot_pareto(data), "docs/figures/pareto.png")
print("wrote", PARETO_FILE, "docs/figures/pareto.png", f"{time.perf_counter() - t0:.0f} s")
