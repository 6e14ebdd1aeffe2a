"""The crane example's 16 s transfer in wind (CHADC) flown by simulate_flat's two engines.

Both engines fly the same loop (``examples/crane_transfer.py``: the MPC's re-plans, the flat
maps, CHADC from the LMI synthesis, RK4 at 1 kHz); the numba compile is paid, and timed, once
before the rounds. Prints each engine's median over the rounds, their ratio, and both runs'
RMSEs and largest swings, which must agree.

Usage: python benchmarks/flatsys_engines.py [ROUNDS]   (default 5)
"""

import statistics
import sys
import time

import numpy as np

from _common import header
from cadc.flatsys import CompositeController, FlatMpc, GantryCrane
from cadc.inner.synthesis import synthesize_linear_chadc
from cadc.sim.flatsys import simulate_flat

PATH = np.array([[0, 0, -3], [1.5, 0, -2.5], [6.5, 10, -2.5], [8, 10, -3], [16, 10, -3.0]])


def reference(ts):
    ts = np.atleast_1d(ts)
    return np.column_stack(
        [np.interp(ts, PATH[:, 0], PATH[:, 1]), np.interp(ts, PATH[:, 0], PATH[:, 2])]
    )


def wind(t):
    return np.array([0.5 if 2.0 <= t < 10.0 else (-0.3 if t >= 11.0 else 0.0)])


def main(rounds: int) -> None:
    header(f"simulate_flat engines: crane transfer, 16 s at 1 kHz, CHADC, {rounds} rounds")
    crane = GantryCrane()
    model = crane.linearisation()
    gains = synthesize_linear_chadc(model, gamma=0.8, lam=0.2, decay=0.5, radius=4.0)
    x0 = np.array([0.0, 3.0, 0.0, 0.0, 0.0, 0.0])

    def fly(engine: str):
        ctl = CompositeController(model, gains.K, gains.L, 1e-3)
        mpc = FlatMpc(crane)
        t0 = time.perf_counter()
        run = simulate_flat(crane, mpc, ctl, reference, 16.0, x0, wind, engine=engine)
        return time.perf_counter() - t0, run

    t0 = time.perf_counter()
    import cadc.sim.flatsys_numba  # noqa: F401  (the kernel: compiled or loaded from the cache)

    first, _ = fly("compiled")
    print(
        f"import of the compiled engine {time.perf_counter() - t0 - first:.3f} s, "
        f"first compiled flight {first:.3f} s"
    )
    times: dict[str, list[float]] = {"numpy": [], "compiled": []}
    runs = {}
    for _ in range(rounds):
        for engine in times:  # alternate, so that a busy spell hits both
            dt, runs[engine] = fly(engine)
            times[engine].append(dt)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in times.items():
        print(f"{k:>9}: median {med[k]:.4f} s  (min {min(v):.4f}, max {max(v):.4f})")
    print(f"    ratio: numpy / compiled = {med['numpy'] / med['compiled']:.1f}")
    rmse = {k: r.rmse() for k, r in runs.items()}
    swing = {k: float(np.degrees(np.abs(r.x[:, 2]).max())) for k, r in runs.items()}
    for k in runs:
        print(f"{k:>9}: RMSE {rmse[k]:.6f} m, largest swing {swing[k]:.4f} deg")
    diff = abs(rmse["numpy"] - rmse["compiled"])
    print(
        f"RMSEs agree: {diff <= 1e-9 * max(rmse.values())} (|difference| {diff:.2e} m); "
        f"largest |x difference| {np.abs(runs['numpy'].x - runs['compiled'].x).max():.2e}"
    )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
