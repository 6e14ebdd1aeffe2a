"""A peer check in RotorPy's own world: cadc's default inner loop against RotorPy's SE3Control,
both flying cadc's plan inside RotorPy's simulator, through Dryden turbulence.

The windy square's reference and MPC table (the paper's configuration, as ``windy-square`` pins
it), on RotorPy's Hummingbird (0.5 kg, as cadc's vehicle; its drag, rotor drag and motor lag),
200 Hz. The wind is a 4 m/s mean from the south (north-going) plus turbulence that cadc's Dryden
model draws for each seed at 5 m up (:func:`cadc.models.wind.dryden_series`, along the mean
wind's airspeed), handed to RotorPy as a wind profile of time. RotorPy's own Dryden model needs
torch, which cadc does not depend on. Each controller is given the true state and the same MPC.

Controllers:

- RotorPy's ``SE3Control`` (its gains) on cadc's plan (``benchmarks/rotorpy_se3.py``);
- cadc's SE(3) with its defaults;
- cadc's CHADC, default design and scheme (the envelope scheme), gains resynthesised for the
  Hummingbird's parameters.

Prints, per turbulence level, how many flights each completes and the median RMS distance to
the plan over the flights all of them complete. Needs ``pip install 'cadc[rotorpy]'``.

Usage: python benchmarks/rotorpy_turbulence.py [--seeds N] [--levels light,moderate,severe]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from rotorpy.vehicles.hummingbird_params import quad_params

import cadc
import cadc.interop.rotorpy as rp
from cadc.models.wind import TURBULENCE_W20, dryden_series, turbulence_noise
from cadc.settings import InnerSettings

sys.path.insert(0, str(Path(__file__).parent))
from rotorpy_se3 import RotorpySe3OnThePlan

RATE = 200.0
MEAN_NED = np.array([4.0, 0.0, 0.0])


class DrydenProfile:
    """A RotorPy wind profile (``update(t, position)``, its z-up frame) of a cadc Dryden series."""

    def __init__(self, level: str, seed: int, duration: float) -> None:
        dt = 1.0 / RATE
        n = round(duration * RATE) + 2
        noise = turbulence_noise(np.random.default_rng(seed), n)
        heights = np.full(n, 5.0)
        airspeeds = np.full(n, float(np.linalg.norm(MEAN_NED)))
        turb = dryden_series(noise, dt, heights, airspeeds, TURBULENCE_W20[level], MEAN_NED)
        self.dt = dt
        self.ned = MEAN_NED + turb  # (n, 3)

    def update(self, t: float, position: np.ndarray) -> np.ndarray:
        k = min(int(t / self.dt), len(self.ned) - 1)
        return rp.FLIP @ self.ned[k]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--levels", default="light,moderate,severe")
    args = ap.parse_args()
    sc = cadc.load_scenario("windy-square")
    runs = [
        ("RotorPy SE3Control", None, True),
        ("cadc se3", InnerSettings(controller="se3"), False),
        ("cadc chadc", InnerSettings(), False),
    ]
    original = rp.RotorpyController
    print(f"# windy-square's plan in RotorPy, {RATE:.0f} Hz, drag on, 4 m/s mean + Dryden")
    for level in args.levels.split(","):
        done: dict[str, list[bool]] = {label: [] for label, _, _ in runs}
        rmse: dict[str, list[float]] = {label: [] for label, _, _ in runs}
        for seed in range(args.seeds):
            wind = DrydenProfile(level, seed, sc.duration)
            for label, inner, theirs in runs:
                rp.RotorpyController = RotorpySe3OnThePlan if theirs else original
                try:
                    f = rp.fly(quad_params, sc.reference, sc.duration, sim_rate=RATE, mpc=sc.mpc,
                               inner=inner, wind=wind)  # fmt: skip
                finally:
                    rp.RotorpyController = original
                # RotorPy's exit at the end of a flight it did not stop early
                ok = f.exit_status.startswith(("Success", "Timeout")) and bool(
                    np.isfinite(f.plan_rmse_m)
                )
                done[label].append(bool(ok))
                rmse[label].append(f.plan_rmse_m if ok else np.nan)
        both = np.all([done[label] for label, _, _ in runs], axis=0)
        cells = []
        for label, _, _ in runs:
            med = np.median(np.array(rmse[label])[both]) if both.any() else np.nan
            cells.append(f"{label}: {sum(done[label])}/{args.seeds}, {med:.3f} m")
        print(f"{level}: " + "; ".join(cells) + f" (RMSE to the plan on {int(both.sum())} "
              "flights all complete)", flush=True)  # fmt: skip


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
