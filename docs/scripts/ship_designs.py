"""Write the shipped designs (inner.gains = "cadc") from the searched trials in pareto.json.

docs/guide/fairness.md's budgets, both binding:
- the gain budget: max |K| <= 154 (square-hinf's);
- the noise budget: the hover rotor-speed noise of the best baseline within that gain budget
  (17.02 rad/s). The baseline cannot pass more within 154 (its noise grows with its gain), so
  CHADC may pass no more sensor noise than the best equally budgeted baseline does.

The baseline: its best design with max |K| <= 154 on the training flights, the design `cadc tune`
picks with the arguments recorded in its file's ``command`` (for the baseline the search adds its
equal-budget design, pole radius searched up to 154, which pareto.py scored too). CHADC: its best
design within both budgets, from the 48-candidate search recorded in its file's ``command``.
"""

import math

from cadc.inner.synthesis import save_gains
from cadc.inner.synthesis.files import DESIGNS_DIR
from cadc.params import QuadrotorParams
from cadc.report.pareto import load_pareto
from cadc.tune.space import BUDGET_RADIUS, synthesize_design

BUDGET = 154.0
COMMAND = {
    "hinf-integral": "--candidates 48 --search-seed 22 --max-gain 154",
    "chadc": "--candidates 48 --search-seed 21 --max-gain 154 --max-noise 17",
}
data = load_pareto()
params = QuadrotorParams()


def best(fam: str, max_noise: float = math.inf) -> dict:
    ok = [
        t
        for t in data["trials"][fam]
        if t["gain_budget"] <= BUDGET
        and t["noise_budget_rad_s"] <= max_noise
        and t["median_tracking_rmse_m"] < 1e9
    ]
    return min(ok, key=lambda t: t["median_tracking_rmse_m"])


baseline = best("hinf-integral")
noise = baseline["noise_budget_rad_s"]
for fam, trial in (("hinf-integral", baseline), ("chadc", best("chadc", noise))):
    d = dict(trial["design"])
    if "max_gain" in d:
        g = synthesize_design(fam, BUDGET_RADIUS, params, d["max_gain"])
    else:
        g = synthesize_design(fam, d, params)
    assert math.isclose(float(abs(g.K).max()), trial["gain_budget"], rel_tol=1e-6)
    cmd = (
        f"cadc tune --controller {fam} --campaign robustness-square-ideal --seed 1 "
        f"--flights {data['training']['flights']} {COMMAND[fam]}"
    )
    save_gains(DESIGNS_DIR / f"{fam}.toml", g, command=cmd)
    print(fam, f"noise budget {noise:.2f} rad/s", trial)
