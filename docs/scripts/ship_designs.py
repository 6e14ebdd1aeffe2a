"""Ship the design contest's chosen designs (inner.gains = "cadc") from a `cadc contest` folder.

    python docs/scripts/ship_designs.py [FOLDER]      # default: docs/data/contest

The contest (docs/guide/fairness.md, "The shipped designs") chose each family's design on the
validation flights; its folder holds them as gains files (`chadc.toml`, `hinf-integral.toml`),
with the `cadc tune` command that searched them in their `command` key, and `record.json` with
the search's storage, study and seed. This script checks that each file loads, lies within the
contest's budgets (`contest.json`) and is the design the contest reports, then copies it to
`src/cadc/inner/synthesis/designs/`. SE(3)'s chosen gains (`se3.toml`) are not shipped: its
defaults stay RotorPy's (docs/guide/extra/se3.md says why).
"""

import json
import math
import shutil
import sys
from pathlib import Path

from cadc.inner.synthesis import load_gains
from cadc.inner.synthesis.files import DESIGNS_DIR
from cadc.params import QuadrotorParams
from cadc.tune.budgets import gain_budget

folder = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/data/contest")
contest = json.loads((folder / "contest.json").read_text(encoding="utf-8"))
record = json.loads((folder / "record.json").read_text(encoding="utf-8"))
budget = contest["budgets"]["max_gain"]
params = QuadrotorParams()
for family in ("chadc", "hinf-integral"):
    src = folder / f"{family}.toml"
    g = load_gains(src, params)
    chosen = contest["families"][family]["chosen"]
    assert math.isclose(gain_budget(g, params), chosen["gain_budget"], rel_tol=1e-9), family
    assert gain_budget(g, params) <= budget, family
    shutil.copyfile(src, DESIGNS_DIR / f"{family}.toml")
    print(
        f"{family}: trial {chosen['trial']}, max|K| {chosen['gain_budget']:.1f}, "
        f"noise {chosen['noise_budget_rad_s']:.2f} rad/s; searched by {record['command']!r} "
        f"(storage {record['storage']}, search seed {contest['search']['search']['search_seed']})"
    )
