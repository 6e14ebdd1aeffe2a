"""Tracking RMSE of the non-paper built-ins: the old default gains ("paper"), the new ("cadc").

Usage: python docs/scripts/defaults_before_after.py
"""

from cadc.scenario import load_scenario
from cadc.sim.simulator import simulate

for name in ("smooth-step20", "smooth-step25", "windy-square", "gusty-hover"):
    base = load_scenario(name)
    for gains in ("paper", "cadc"):
        raw = base.model_dump()
        raw["inner"]["gains"] = gains
        sc = type(base).model_validate(raw)
        for ctl in ("chadc", "hinf-integral"):
            r = simulate(sc, controller=ctl)
            m = r.metrics
            print(
                f"| {name} | {gains} | {ctl} | {m['tracking_rmse_m']:.4f} | "
                f"{m['position_rmse_m']:.3f} | {m['rotor_saturation_fraction']:.3f} | "
                f"{r.status.value} |",
                flush=True,
            )
