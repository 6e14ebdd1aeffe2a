"""
A gantry crane: a transfer in wind, CHADC against an integral baseline
=======================================================================

The constrained anti-disturbance scheme on a second flat system: a gantry crane with a hoist
(:mod:`cadc.flatsys.crane`). The B-spline MPC plans the load's position under a swing limit of
8 degrees (rows linear in the load's acceleration); CHADC (observer and LMI gains from the
crane's linearisation) and an integral LQR baseline (no observer) fly the plan while a wind
pushes the load. Prints both controllers' RMSE and largest swing; ``python
examples/crane_transfer.py FILE.png`` also saves the figure.
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cadc.flatsys import (
    CompositeController,
    FlatMpc,
    GantryCrane,
    IntegralController,
    integral_lqr,
)
from cadc.inner.synthesis import synthesize_linear_chadc
from cadc.sim.flatsys import simulate_flat

# load path: lift 0.5 m, carry 10 m in 5 s, lower; (t [s], x_load [m], y_load [m])
PATH = np.array([[0, 0, -3], [1.5, 0, -2.5], [6.5, 10, -2.5], [8, 10, -3], [16, 10, -3.0]])


def reference(ts):
    ts = np.atleast_1d(ts)
    return np.column_stack(
        [np.interp(ts, PATH[:, 0], PATH[:, 1]), np.interp(ts, PATH[:, 0], PATH[:, 2])]
    )


def wind(t):
    """Wind force on the load per unit load mass [m/s^2]."""
    return np.array([0.5 if 2.0 <= t < 10.0 else (-0.3 if t >= 11.0 else 0.0)])


crane = GantryCrane()
model = crane.linearisation()
gains = synthesize_linear_chadc(model, gamma=0.8, lam=0.2, decay=0.5, radius=4.0)
K, Ki = integral_lqr(model, np.diag([10, 10, 10, 1, 1, 1.0]), np.eye(2), 3 * np.eye(2))
x0 = np.array([0.0, 3.0, 0.0, 0.0, 0.0, 0.0])  # trolley at 0, rope 3 m, at rest
runs = {
    "CHADC": CompositeController(model, gains.K, gains.L, 1e-3),
    "integral LQR": IntegralController(model, K, Ki, 1e-3),
}
fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for name, controller in runs.items():
    run = simulate_flat(crane, FlatMpc(crane), controller, reference, 16.0, x0, wind)
    to_plan = np.sqrt(np.mean(np.sum((run.outputs - run.sigma[:, :, 0]) ** 2, axis=1)))
    swing = np.degrees(np.abs(run.x[:, 2]).max())
    print(
        f"{name:>13}: RMSE to the reference {run.rmse():.3f} m, to the plan {to_plan:.3f} m, "
        f"largest swing {swing:.2f} deg (limit {crane.params.max_swing_deg:g})"
    )
    ax1.plot(run.t, run.outputs[:, 0] - run.sigma[:, 0, 0], label=name)
    ax2.plot(run.t, np.degrees(run.x[:, 2]), label=name)
ax2.plot(run.t, np.degrees([crane.swing_of(s) for s in run.sigma]), "k:", label="plan")
ax2.axhline(crane.params.max_swing_deg, color="r", lw=0.8)
ax2.axhline(-crane.params.max_swing_deg, color="r", lw=0.8)
ax1.set_ylabel("load x - plan [m]")
ax2.set_ylabel("swing [deg]")
ax2.set_xlabel("t [s]")
ax1.legend()
if len(sys.argv) > 1 and sys.argv[1].endswith(".png"):
    fig.savefig(sys.argv[1], dpi=120)
print("completed")
