"""
Quick start: the paper's square
===============================

Fly the paper's square with CHADC and print what happened (runs in a few seconds), then draw
the flight: position against the plan, attitude, thrust, and the lumped disturbance against the
observer's estimate.
"""

import cadc

scenario = cadc.load_scenario("paper-square")
result = cadc.simulate(scenario)
m = result.metrics
print(f"{m['scenario']}: {m['status']}, tracking RMSE {m['tracking_rmse_m']:.3f} m")
for event in m["disturbance_events"]:
    t, peak, back = event["time_s"], event["peak_tracking_error_m"], event["recovery_time_s"]
    print(f"  disturbance change at {t:4.1f} s: peak {peak:.2f} m, within 5 cm after {back:.1f} s")

fig = result.plot()
