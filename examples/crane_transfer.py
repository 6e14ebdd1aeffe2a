"""
A gantry crane: a transfer in wind, CHADC against an integral baseline
=======================================================================

The constrained anti-disturbance scheme on a second flat system: a gantry crane with a hoist
(:mod:`cadc.flatsys.crane`). The built-in scenario ``crane-transfer`` lifts the load 0.5 m,
carries it 10 m along the rail in 5 s and lowers it, under a swing limit of 8 degrees (rows
linear in the load's acceleration), while a wind pushes the load. CHADC (observer and LMI gains
from the crane's linearisation) and an integral LQR baseline (no observer) fly the same plan
settings. Prints both controllers' RMSE and largest swing; ``python examples/crane_transfer.py
FILE.png`` also saves the figure. ``cadc run crane-transfer`` flies the same flight.
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cadc.scenario import load_any_scenario
from cadc.sim.crane import fly_crane

scenario = load_any_scenario("crane-transfer")
fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for controller in ("chadc", "integral-lqr"):
    flight = fly_crane(scenario, controller)
    run, m = flight.run, flight.metrics
    print(
        f"{controller:>12}: {m['status']}; RMSE to the reference {m['tracking_rmse_m']:.3f} m, "
        f"to the plan {m['plan_rmse_m']:.3f} m, largest swing {m['max_swing_deg']:.2f} deg "
        f"(limit {m['swing_limit_deg']:g})"
    )
    ax1.plot(run.t, run.outputs[:, 0] - run.sigma[:, 0, 0], label=controller)
    ax2.plot(run.t, np.degrees(run.x[:, 2]), label=controller)
crane = flight.crane
ax2.plot(run.t, np.degrees([crane.swing_of(s) for s in run.sigma]), "k:", label="plan")
for sign in (1, -1):
    ax2.axhline(sign * crane.params.max_swing_deg, color="r", lw=0.8)
ax1.set_ylabel("load x - plan [m]")
ax2.set_ylabel("swing [deg]")
ax2.set_xlabel("t [s]")
ax1.legend()
ax2.legend()
if len(sys.argv) > 1 and sys.argv[1].endswith(".png"):
    fig.savefig(sys.argv[1], dpi=120)
