"""What flying in RotorPy costs cadc: the paper's square on RotorPy's Hummingbird.

The same controller (cadc's model of the Hummingbird from RotorPy's parameters, CHADC gains
synthesised for it, the paper's [mpc], 100 Hz) in four plants: cadc's own rigid body (no
disturbance), RotorPy without aerodynamics (X frame, motor lag), RotorPy with its drag and
rotor drag, and with RotorPy's ConstantWind. Prints the RMS distance to the reference and to the
MPC's plan (the inner loop's share) and the largest tilt. Needs ``pip install 'cadc[rotorpy]'``.
"""

import time

import numpy as np
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.wind.default_winds import ConstantWind

import cadc
from cadc.interop.rotorpy import fly, params_from_rotorpy


def _rms(e):
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


if __name__ == "__main__":
    sc = cadc.load_scenario("paper-square")
    raw = sc.model_dump()
    raw.update(name="hummingbird", disturbances=[], dt=0.01)
    raw["vehicle"] = params_from_rotorpy(quad_params).model_dump()
    raw["inner"]["gains"] = "synthesize"
    r = cadc.simulate(cadc.Scenario.model_validate(raw))
    tilt = np.degrees(np.max(np.arccos(np.cos(r.x[:, 6]) * np.cos(r.x[:, 7]))))
    to_ref, to_plan = _rms(r.x[:, :3] - r.y_ref[:, :3]), _rms(r.x[:, :3] - r.x_ref[:, :3])
    print(
        f"cadc rigid body, still air: {r.status.value}; RMSE {to_ref:.4f} m, to the plan "
        f"{to_plan:.4f} m, max tilt {tilt:.1f} deg"
    )
    for label, kw in [
        ("RotorPy, aero off, still air", {"aero": False}),
        ("RotorPy, drag on, still air", {}),
        ("RotorPy, drag on, ConstantWind(2, 1, 0) m/s", {"wind": ConstantWind(2.0, 1.0, 0.0)}),
    ]:
        start = time.perf_counter()
        f = fly(quad_params, sc.reference, sc.duration, sim_rate=100.0, mpc=sc.mpc, **kw)
        print(
            f"{label}: {f.exit_status}; RMSE {f.tracking_rmse_m:.4f} m, to the plan "
            f"{f.plan_rmse_m:.4f} m, max tilt {f.max_tilt_deg:.1f} deg, non-finite commands "
            f"{f.non_finite_commands}, failed re-plans {f.extras['mpc_failures']}, "
            f"wall {time.perf_counter() - start:.0f} s"
        )
