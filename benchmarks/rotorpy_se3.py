"""cadc's SE(3) controller against RotorPy's own SE3Control, both in RotorPy's simulator.

The paper's square on RotorPy's Hummingbird (drag and rotor drag on, motor lag, 200 Hz), cadc's
MPC planning for every inner loop (the paper's [mpc]). Inner loops: RotorPy's SE3Control
following the plan's flat outputs (position .. snap, yaw, in RotorPy's frame), cadc's SE(3)
with RotorPy's gains (the same law in NED, with the exact Omega_c_dot feed-forward), cadc's
SE(3) with its default gains, and CHADC (gains synthesised for the Hummingbird). Prints the RMS
distance to the plan (the inner loop's share) and to the reference, and the largest tilt.
Needs ``pip install 'cadc[rotorpy]'``.

Usage: python benchmarks/rotorpy_se3.py [--wind]
"""

import sys

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.wind.default_winds import ConstantWind

import cadc
import cadc.interop.rotorpy as rp
from cadc.settings import InnerSettings

ROTORPY_GAINS = {"kp": (6.5, 6.5, 15.0), "kv": (4.0, 4.0, 9.0), "kR": (310.0,) * 3,
                 "kOmega": (57.0,) * 3}  # fmt: skip


class RotorpySe3OnThePlan(rp.RotorpyController):
    """cadc's MPC (through cadc's Controller, which re-plans) with RotorPy's SE3Control as the
    inner loop: its commands are RotorPy's, computed from the plan's flat outputs."""

    def __init__(self, quad_params, reference, dt, *, mpc=None, inner=None):
        super().__init__(quad_params, reference, dt, mpc=mpc, inner=inner)
        self.se3 = SE3Control(quad_params)  # its gains: kp_att 310, kd_att 57 (its defaults)

    def update(self, t, state, flat_output=None):
        super().update(t, state)  # re-plans when due; records the state and the plan's x_ref
        sig = self.controller.plan.evaluate(t)
        flat = {"x": rp.FLIP @ sig[:3, 0], "x_dot": rp.FLIP @ sig[:3, 1],
                "x_ddot": rp.FLIP @ sig[:3, 2], "x_dddot": rp.FLIP @ sig[:3, 3],
                "x_ddddot": rp.FLIP @ sig[:3, 4], "yaw": -float(sig[3, 0]),
                "yaw_dot": -float(sig[3, 1])}  # fmt: skip
        return self.se3.update(t, state, flat)


def main() -> None:
    sc = cadc.load_scenario("paper-square")
    wind = ConstantWind(2.0, 1.0, 0.0) if "--wind" in sys.argv else None
    runs = [
        ("RotorPy SE3Control", None, True),
        ("cadc se3, RotorPy's gains", InnerSettings(controller="se3", se3=ROTORPY_GAINS), False),
        ("cadc se3, cadc's defaults", InnerSettings(controller="se3"), False),
        ("cadc chadc (synthesised)", InnerSettings(gains="synthesize"), False),
    ]
    original = rp.RotorpyController
    print(f"# paper-square in RotorPy, 200 Hz, drag on, wind {'(2, 1, 0) m/s' if wind else 'none'}")
    for label, inner, theirs in runs:
        rp.RotorpyController = RotorpySe3OnThePlan if theirs else original  # what fly() builds
        try:
            f = rp.fly(quad_params, sc.reference, sc.duration, sim_rate=200.0, mpc=sc.mpc,
                       inner=inner, wind=wind)  # fmt: skip
        finally:
            rp.RotorpyController = original
        print(
            f"{label}: {f.exit_status}; to the plan {f.plan_rmse_m:.4f} m, to the reference "
            f"{f.tracking_rmse_m:.4f} m, max tilt {f.max_tilt_deg:.1f} deg",
            flush=True,
        )


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
