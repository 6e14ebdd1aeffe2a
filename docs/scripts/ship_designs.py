"""Write the shipped designs (inner.gains = "cadc") from the searched trials in pareto.json.

The best design of each family with max |K| <= 154 on the training flights. It is the design
`cadc tune` picks with the arguments recorded in each file's ``command`` (same drawn designs,
same training flights): for the baseline the search adds its equal-budget design (pole radius
searched up to 154), which pareto.py scored too.
"""

import math

from cadc.inner.synthesis import save_gains
from cadc.inner.synthesis.files import DESIGNS_DIR
from cadc.params import QuadrotorParams
from cadc.report.pareto import load_pareto
from cadc.tune.search import BUDGET_RADIUS, synthesize_design

BUDGET = 154.0
SEARCH_SEED = {"chadc": 11, "hinf-integral": 12}
data = load_pareto()
params = QuadrotorParams()
for fam, trials in data["trials"].items():
    ok = [t for t in trials if t["gain_budget"] <= BUDGET and t["median_tracking_rmse_m"] < 1e9]
    best = min(ok, key=lambda t: t["median_tracking_rmse_m"])
    d = dict(best["design"])
    if "max_gain" in d:
        g = synthesize_design(fam, BUDGET_RADIUS, params, d["max_gain"])
    else:
        g = synthesize_design(fam, d, params)
    assert math.isclose(float(abs(g.K).max()), best["gain_budget"], rel_tol=1e-6)
    cmd = (
        f"cadc tune --controller {fam} --campaign robustness-square-ideal --seed 1 "
        f"--flights {data['training']['flights']} --candidates 24 "
        f"--search-seed {SEARCH_SEED[fam]} --max-gain {BUDGET:g}"
    )
    save_gains(DESIGNS_DIR / f"{fam}.toml", g, command=cmd)
    print(fam, best)
