"""
The paper's square in RotorPy
=============================

RotorPy's Hummingbird (0.5 kg, X frame, drag, motor lag) flies the paper's square with cadc
(pip install 'cadc[rotorpy]'): RotorPy's simulator, RotorPy's wind, cadc's MPC and CHADC.

cadc's vehicle model is built from RotorPy's parameter dict and the CHADC gains are
synthesised for it; the controller commands RotorPy in collective thrust and body moments
(``cmd_ctbm``), so RotorPy mixes them onto its own rotors. Takes about a minute.
"""

from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.wind.default_winds import ConstantWind

import cadc
from cadc.interop.rotorpy import fly

scenario = cadc.load_scenario("paper-square")  # its reference and [mpc]; the plant is RotorPy's
flight = fly(
    quad_params, scenario.reference, scenario.duration, wind=ConstantWind(2.0, 1.0, 0.0),
    sim_rate=100.0, mpc=scenario.mpc,
)  # fmt: skip
print(f"RotorPy: {flight.exit_status}")
print(
    f"paper-square in RotorPy, wind (2, 1, 0) m/s: tracking RMSE {flight.tracking_rmse_m:.3f} m "
    f"(to the plan {flight.plan_rmse_m:.3f} m), max tilt {flight.max_tilt_deg:.1f} deg, "
    f"{flight.extras['replans']} re-plans, {flight.extras['mpc_failures']} failed"
)
if flight.non_finite_commands:
    raise SystemExit(f"{flight.non_finite_commands} steps gave a non-finite command")
print(f"completed: {len(flight.t)} steps, every command finite")
