"""paper-square: CHADC (paper gains) against integral H-infinity baselines of growing gain budget.

The baseline is synthesised (docs/guide/paper.md, erratum 8) at its smallest gamma with the largest
gain entry bounded
by ``max_gain``; cadc's default bound is CHADC's own largest entry (154, the paper's K). This
shows how the comparison depends on that budget.
"""

import numpy as np

from _common import dump, header
from cadc.inner.synthesis import save_gains, synthesize_chadc, synthesize_integral_hinf
from cadc.scenario import load_scenario
from cadc.sim import simulate

if __name__ == "__main__":
    import tempfile
    from pathlib import Path

    header("paper-square: tracking RMSE against the baseline's gain budget")
    sc = load_scenario("paper-square")
    chadc = simulate(sc).metrics
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for budget in (60.0, 100.0, 154.0, 250.0, 600.0):
            g = synthesize_integral_hinf(sc.vehicle, max_gain=budget, radius=12.0)
            path = Path(tmp) / f"b{budget:g}.toml"
            save_gains(path, g)
            inner = sc.inner.model_copy(update={"controller": "hinf-integral", "gains": str(path)})
            m = simulate(sc.model_copy(update={"inner": inner})).metrics
            rows.append(
                {
                    "max_gain_bound": budget,
                    "max_gain": float(np.abs(g.K).max()),
                    "gamma": g.gamma,
                    "tracking_rmse_m": m["tracking_rmse_m"],
                    "position_rmse_m": m["position_rmse_m"],
                    "chadc_over_baseline": chadc["tracking_rmse_m"] / m["tracking_rmse_m"],
                }
            )
        # for contrast: CHADC with synthesised gains (Theorem 5.1, gamma 0.2) instead of the paper's
        g = synthesize_chadc(sc.vehicle, gamma=0.2)
        path = Path(tmp) / "chadc.toml"
        save_gains(path, g)
        inner = sc.inner.model_copy(update={"gains": str(path)})
        synth = simulate(sc.model_copy(update={"inner": inner})).metrics
    dump(
        {
            "chadc_tracking_rmse_m": chadc["tracking_rmse_m"],
            "baselines": rows,
            "chadc_synthesized_gamma_0.2": {
                "max_gain": float(np.abs(g.K).max()),
                "observer_eigenvalues": sorted(float(v) for v in -g.observer_poles.real),
                "tracking_rmse_m": synth["tracking_rmse_m"],
                "position_rmse_m": synth["position_rmse_m"],
            },
        }
    )
