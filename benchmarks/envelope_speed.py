"""Side-by-side speed of the envelope scheme against the code before it: the compiled inner
step (CHADC, on the default scheme of the code under test) and one MPC re-plan as flown (with
the rows' shift by the observer's estimate, where the code has it), on windy-square.

Run it alternately on two checkouts, e.g.::

    for i in 1 2 3; do
      PYTHONPATH=OLD/src python benchmarks/envelope_speed.py
      PYTHONPATH=NEW/src python benchmarks/envelope_speed.py
    done

The estimates are those of a windy-square flight at its re-plans (computed once, cached in
the temporary folder). Prints one JSON line: medians [us].
"""

import json
import tempfile
import time
from pathlib import Path

import numpy as np

import cadc.bench.suite as suite
from cadc.outer.mpc import FlatnessMPC
from cadc.scenario import load_scenario
from cadc.settings import InnerSettings

new = "scheme" in InnerSettings.model_fields
orig = suite.load_scenario


def patched(name):
    sc = orig(name)
    if new:
        sc = sc.model_copy(update={"inner": sc.inner.model_copy(update={"scheme": "envelope"})})
    return sc


suite.load_scenario = patched
step = suite.bench_inner_step(blocks=600)
sc = load_scenario("windy-square")
mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
x0, thrust = sc.initial_state(), sc.vehicle.hover_thrust
cache = Path(tempfile.gettempdir()) / "cadc-windy-square-dhat.npy"
if not cache.exists():  # the observer's estimates at windy-square's re-plans
    from cadc.sim import simulate

    np.save(cache, simulate(sc).d_hat[::1000][:45])
dh = np.load(cache)
times, shift_t = [], []
for _ in range(30):
    mpc.plan = None
    mpc.step(0.0, x0, thrust)
    for k in range(1, 45):
        t0 = time.perf_counter()
        if new:
            mpc.set_disturbance(dh[k])
        t1 = time.perf_counter()
        mpc.step(float(k), x0, thrust)
        times.append(time.perf_counter() - t0)
        shift_t.append(t1 - t0)
print(
    json.dumps(
        {
            "code": "new" if new else "base",
            "inner_step_us": step["median"],
            "replan_us": 1e6 * float(np.median(times)),
            "shift_us": 1e6 * float(np.median(shift_t)),
            "relaxed": mpc.stats.relaxed,
        }
    )
)
