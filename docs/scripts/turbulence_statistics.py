"""Measure the Dryden turbulence statistics of docs/real-world.md (not a test, not a timing).

RMS against sigma and Welch PSD against the analytic Dryden spectrum, at dt = 1 ms and 20 ms,
over 5 seeds, with the settings of tests/test_wind.py (10 ft, 20 m/s, moderate). With
``--figure PATH`` it also draws the wind figure of a 600 s series at 5 m up, 4 m/s mean wind.

    MPLBACKEND=Agg python docs/scripts/turbulence_statistics.py --figure docs/figures/wind.png
"""

import argparse
import itertools
import math

import numpy as np
from scipy.signal import welch

from cadc.models import wind as wm

H, V = 3.0, 20.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--figure", default=None)
    args = parser.parse_args()
    w20 = wm.TURBULENCE_W20["moderate"]
    par = wm.dryden_parameters(H, w20)
    for dt, n in [(0.001, 3_000_000), (0.02, 300_000)]:
        rms_dev, ratios = [], []
        for seed in range(5):
            noise = wm.turbulence_noise(np.random.default_rng(seed), n)
            y = wm.dryden_series_nb(noise, dt, np.full(n, H), np.full(n, V), w20, np.zeros(3))
            rms_dev.append(np.abs(np.sqrt(np.mean(y**2, 0)) / par[:3] - 1).max())
            nper = 2 ** math.ceil(math.log2(30 / (V / par[3] / (2 * np.pi)) / dt))
            for i, axis in enumerate("uvw"):
                f, P = welch(y[:, i], fs=1 / dt, nperseg=nper)
                A = wm.dryden_psd(f, par[i], par[3 + i], V, axis)
                fc = V / par[3 + i] / (2 * np.pi)
                edges = np.logspace(np.log10(fc / 3), np.log10(fc * 10 / 3), 7)
                for lo, hi in itertools.pairwise(edges):
                    band = (f >= lo) & (f < hi)
                    ratios.append(P[band].mean() / A[band].mean())
        print(
            f"dt = {dt} s, {n} steps: worst |RMS / sigma - 1| over 5 seeds x 3 axes = "
            f"{max(rms_dev):.4f}; Welch / Dryden in 6 bands over the decade around each corner: "
            f"[{min(ratios):.3f}, {max(ratios):.3f}]"
        )
    if args.figure:
        from cadc.report.wind import wind_figure

        n, dt, h, mean = 60_000, 0.01, 5.0, np.array([4.0, 0.0, 0.0])
        mean_h = wm.mean_wind_at(mean, h, True)
        y = wm.dryden_series_nb(
            wm.turbulence_noise(np.random.default_rng(0), n),
            dt,
            np.full(n, h),
            np.full(n, np.linalg.norm(mean_h)),
            w20,
            mean_h,
        )
        fig = wind_figure(
            np.arange(n) * dt, y + mean_h, mean_h, w20, h, float(np.linalg.norm(mean_h))
        )
        fig.savefig(args.figure, dpi=110)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
