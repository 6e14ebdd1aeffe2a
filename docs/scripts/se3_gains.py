"""The SE(3) controller's gains: RotorPy's SE3Control gains scaled in bandwidth, flown on the
built-in windy-square, paper-square and gusty-hover; prints one row per design and scenario.

A design scales RotorPy's position loop by ``s`` (kp * s^2, kv * s: s times the natural
frequency, the same damping ratio) and its attitude loop by ``a`` (kR * a^2, kOmega * a). The
budget is the largest entry of the hover-linearised gain (cadc.inner.se3.se3_hover_gain), in
the units of CHADC's K.

Usage: python docs/scripts/se3_gains.py [--position 1 1.5 2] [--attitude 0.75 1 1.25] [--yaw 1]
"""

import argparse
import itertools

import numpy as np

from cadc import QuadrotorParams
from cadc.inner.se3 import Se3Gains, se3_hover_gain
from cadc.scenario import load_scenario
from cadc.settings import Se3Settings
from cadc.sim.simulator import simulate

SCENARIOS = ("windy-square", "paper-square", "gusty-hover")


#: RotorPy's SE3Control gains (rotorpy/controllers/quadrotor_control.py), per unit mass and
#: inertia; the same attitude gains on every axis
ROTORPY = {"kp": (6.5, 6.5, 15.0), "kv": (4.0, 4.0, 9.0), "kR": (310.0,) * 3, "kOmega": (57.0,) * 3}


def design(s: float, a: float, y: float = 1.0) -> Se3Settings:
    """RotorPy's gains at ``s`` times its position bandwidth and ``a`` times its attitude
    bandwidth, the yaw axis at ``y`` times that (damping ratios kept)."""
    r = ROTORPY
    ax = (a, a, a * y)
    return Se3Settings(
        kp=tuple(k * s * s for k in r["kp"]),
        kv=tuple(k * s for k in r["kv"]),
        kR=tuple(k * f * f for k, f in zip(r["kR"], ax, strict=True)),
        kOmega=tuple(k * f for k, f in zip(r["kOmega"], ax, strict=True)),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--position", type=float, nargs="+", default=[1.0, 1.5, 2.0])
    ap.add_argument("--attitude", type=float, nargs="+", default=[0.75, 1.0, 1.25])
    ap.add_argument("--yaw", type=float, nargs="+", default=[1.0])
    args = ap.parse_args()
    print("| s | a | yaw | budget | scenario | status | tracking_rmse_m | max tilt [deg] | sat. |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s, a, y in itertools.product(args.position, args.attitude, args.yaw):
        if True:
            gains = design(s, a, y)
            budget = float(np.abs(se3_hover_gain(Se3Gains.from_settings(gains),
                                                 QuadrotorParams())).max())  # fmt: skip
            rmse = []
            for name in SCENARIOS:
                raw = load_scenario(name).model_dump()
                raw["inner"]["controller"] = "se3"
                raw["inner"]["se3"] = gains.model_dump()
                r = simulate(type(load_scenario(name)).model_validate(raw))
                m = r.metrics
                tilt = max(m.attitude_max_deg.roll, m.attitude_max_deg.pitch)
                rmse.append(m.tracking_rmse_m if r.ok else np.inf)
                print(f"| {s:g} | {a:g} | {y:g} | {budget:.0f} | {name} | {r.status.value} | "
                      f"{m.tracking_rmse_m:.3f} | {tilt:.1f} | "
                      f"{m.rotor_saturation_fraction:.3f} |", flush=True)  # fmt: skip
            print(f"| {s:g} | {a:g} | {y:g} | {budget:.0f} | mean | | {np.mean(rmse):.3f} | | |")


if __name__ == "__main__":
    main()
