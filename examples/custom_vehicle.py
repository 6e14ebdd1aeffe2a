"""
A heavier vehicle, its own gains, a circle and a gust
=====================================================

Synthesise CHADC gains for a heavier vehicle (Theorem 5.1's LMIs) and fly a circle with a gust,
all from Python, then draw the flight.
"""

import cadc
from cadc.scenario import Scenario

params = cadc.QuadrotorParams(mass=0.8, max_rotor_speed=1500.0)
gains = cadc.synthesis.synthesize_chadc(params, gamma=0.5)
print(f"max |K| = {abs(gains.K).max():.1f}, H-infinity norm {gains.hinf_norm:.3f} <= 0.5")

scenario = Scenario(
    name="circle-gust",
    duration=12.0,
    vehicle=params.model_dump(),
    initial={"position": (3.0, 0.0, -2.0)},
    reference={"kind": "circle", "center": (0.0, 0.0, -2.0), "radius": 3.0, "period": 8.0},
    inner={"gains": "synthesize", "gamma": 0.5},
    disturbances=[{"kind": "gust", "start": 4.0, "duration": 2.0, "force": (1.5, 0.0, 0.0)}],
)
result = cadc.simulate(scenario)
print(f"{result.status.value}: tracking RMSE {result.metrics['tracking_rmse_m']:.3f} m")
fig = result.plot()
