"""
Loop margins with python-control
================================

Loop margins of CHADC's inner loop with python-control (pip install 'cadc[control]').

Each plant input is opened in turn with the other channels closed (plant + disturbance
observer + law, about hover); python-control reads the gain and phase margins and the H-inf
norm of the closed loop from the disturbance to x, y, z, psi.
"""

import control as ct
import numpy as np

import cadc
from cadc.inner.synthesis import hinf_norm, paper_gains
from cadc.interop.control import broken_loop, chadc_loop

params = cadc.QuadrotorParams()
gains = paper_gains(params)
loop = chadc_loop(gains, params)
print(f"closed loop d -> (x, y, z, psi): {loop.nstates} states, "
      f"H-inf norm {hinf_norm(loop.A, loop.B, loop.C, loop.D):.4f}")  # fmt: skip
print("channel   gain margin          phase margin   crossover")
for channel in ("thrust", "u_phi", "u_theta", "u_psi"):
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(broken_loop(gains, params, channel))
    gm_text = "inf" if not np.isfinite(gm) else f"{20 * np.log10(gm):+.1f} dB at {wpc:.1f} rad/s"
    print(f"{channel:8s}  {gm_text:20s} {pm:6.1f} deg      {wgc:.1f} rad/s")
print("completed")
