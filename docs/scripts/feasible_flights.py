"""Random feasible flights: do re-plans ever fail? (issue 14, docs/recursive-feasibility.md)

Draws ``--flights`` scenarios from ``--seed``: long steps (20-300 m, any direction, up to 30 m
of climb or descent, random yaw) and waypoint tours whose legs are too fast for the vehicle
(the plan rides the tilt and thrust bounds), and flies each with the default MPC. Prints per
mode the flights, the MPC failures, the relaxed re-plans (largest slack), the eased starts, the
fallbacks, the largest constraint violation of the flown plan on the dt grid, that of every
plan a re-plan returned over its whole horizon (``horizon_violation_max``: what a fallback
would fly) and the statuses; ``--json`` writes the per-flight rows.

    python docs/scripts/feasible_flights.py --flights 500 --workers 2
    python docs/scripts/feasible_flights.py --flights 500 --mode measured --noise
    python docs/scripts/feasible_flights.py --flights 500 --mode measured --noise --gains paper
    python docs/scripts/feasible_flights.py --flights 100 --nan-probability 1e-3
    python docs/scripts/feasible_flights.py --flights 100 --qp-failures 0.3 --json faulty.json
    python docs/scripts/feasible_flights.py --flights 100 --rotor-scale 0.7
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

#: the sensors of the built-in windy-square: "realistic" noise and a 5 ms delay
REALISTIC_SENSORS = {
    "position_noise": 0.02,
    "velocity_noise": 0.05,
    "attitude_noise_deg": 0.3,
    "rate_noise_deg": 0.6,
    "delay_steps": 5,
}


def draw_flight(
    i: int,
    seed: int,
    mode: str,
    noise: bool = False,
    nan_probability: float = 0.0,
    qp_failures: float = 0.0,
    rotor_scale: float | None = None,
    gains: str | None = None,
) -> dict[str, Any]:
    """The raw scenario of flight ``i`` (a plain dict for :meth:`Scenario.model_validate`)."""
    rng = np.random.default_rng([seed, i])
    yaw = float(rng.uniform(-180.0, 180.0))
    if i % 2 == 0:  # a long step
        dist = float(rng.uniform(20.0, 300.0))
        heading = float(rng.uniform(0.0, 2.0 * math.pi))
        target = [dist * math.cos(heading), dist * math.sin(heading), float(rng.uniform(-30, 10))]
        duration = 12.0 + dist / 12.0
        reference: dict[str, Any] = {"kind": "step", "position": target, "yaw_deg": yaw}
    else:  # waypoints too fast to follow: the plan rides the tilt and thrust bounds
        n = int(rng.integers(3, 7))
        gaps = rng.uniform(1.5, 4.0, n)
        times = [0.0, *np.cumsum(gaps).tolist()]
        points = [[0.0, 0.0, 0.0]]
        for _ in range(n):
            step = rng.normal(0.0, 1.0, 3) * np.array([25.0, 25.0, 8.0])
            points.append((np.array(points[-1]) + step).tolist())
        duration = times[-1] + 8.0
        reference = {"kind": "waypoints", "times": times, "points": points, "yaw_deg": yaw}
    raw: dict[str, Any] = {
        "name": f"flight-{i}",
        "duration": round(duration, 3),
        "reference": reference,
        # set (20) on the plan itself, which `reference_constraint_violation` checks: the
        # disturbance-aware rows bound the plan minus the estimate instead (tests/test_envelope.py)
        "mpc": {"initial_condition": mode, "disturbance_rows": False},
        "seed": seed * 100_000 + i,
    }
    if gains is not None:
        raw["inner"] = {"gains": gains}
    if noise:
        raw["sensors"] = dict(REALISTIC_SENSORS)
    faults: dict[str, Any] = {}
    if nan_probability > 0.0:
        faults["nan_probability"] = nan_probability
    if qp_failures > 0.0:
        faults["qp_failure_probability"] = qp_failures
    if rotor_scale is not None:
        faults["rotor"] = [{"rotor": 1 + i % 4, "at": 2.0, "thrust_scale": rotor_scale}]
    if faults:
        raw["faults"] = faults
    return raw


def fly(args: tuple[Any, ...]) -> dict[str, Any]:
    from cadc.outer.mpc import FlatnessMPC
    from cadc.outer.recovery import plan_violation
    from cadc.scenario import Scenario
    from cadc.sim.simulator import simulate

    # every plan a re-plan returns (new, relaxed, eased, previous or hold), checked on the dt
    # grid of its whole horizon [m/s^2]: what a fallback would fly
    horizon: list[float] = []
    step = FlatnessMPC.step

    def watched(self: Any, t: float, x: Any, thrust: float) -> Any:
        res = step(self, t, x, thrust)
        grid = t + np.arange(0.0, res.plan.t_end - t, self.grid_dt)
        horizon.append(plan_violation(res.plan, grid, self._C6, self._b6))
        return res

    i, seed, mode, *world = args
    raw = draw_flight(i, seed, mode, *world)
    FlatnessMPC.step = watched  # type: ignore[method-assign]
    try:
        r = simulate(Scenario.model_validate(raw))
    finally:
        FlatnessMPC.step = step  # type: ignore[method-assign]
    m = r.metrics
    commands = np.concatenate([r.u_cmd.ravel(), r.u_applied.ravel(), r.rotor_speeds.ravel()])
    return {
        "nonfinite_measurements": int(np.count_nonzero(~np.isfinite(r.x_meas))),
        "nonfinite_commands": int(np.count_nonzero(~np.isfinite(commands))),
        "tracking_rmse_m": m.tracking_rmse_m,
        "position_rmse_m": m.position_rmse_m,
        "flight": i,
        "kind": raw["reference"]["kind"],
        "status": m.status,
        "failures": m.mpc.failures,
        "relaxed": m.mpc.relaxed,
        "slack_max": m.mpc.slack_max,
        "eased": m.mpc.eased,
        "fallbacks": m.mpc.fallbacks.previous + m.mpc.fallbacks.hold,
        "start_violation_max": m.mpc.start_violation_max,
        "violation": m.reference_constraint_violation,
        "horizon_violation": max(horizon, default=0.0),
        "tilt_max_deg": max(m.reference_attitude_max_deg.roll, m.reference_attitude_max_deg.pitch),
        "events": [(e.time_s, e.status, e.detail) for e in m.mpc.events],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=500)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--mode", choices=["plan", "measured"], default="plan")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--noise", action="store_true", help="windy-square's sensors (noise, delay)")
    ap.add_argument("--nan-probability", type=float, default=0.0, help="[faults] per channel")
    ap.add_argument("--qp-failures", type=float, default=0.0, help="[faults] per re-plan")
    ap.add_argument("--rotor-scale", type=float, default=None, help="one rotor from t = 2 s")
    ap.add_argument("--gains", default=None, help="inner.gains (default: the scenario default)")
    ap.add_argument("--json", default=None, help="write the per-flight rows here")
    a = ap.parse_args()
    world = (a.noise, a.nan_probability, a.qp_failures, a.rotor_scale, a.gains)
    jobs = [(i, a.seed, a.mode, *world) for i in range(a.flights)]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as pool:
            rows = list(pool.map(fly, jobs, chunksize=4))
    else:
        rows = [fly(j) for j in jobs]
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    print(
        f"mode={a.mode} flights={len(rows)} statuses={statuses} "
        f"mpc_failures={sum(r['failures'] for r in rows)} "
        f"relaxed={sum(r['relaxed'] for r in rows)} "
        f"slack_max={max(r['slack_max'] for r in rows):.3g} "
        f"eased={sum(r['eased'] for r in rows)} "
        f"fallbacks={sum(r['fallbacks'] for r in rows)} "
        f"violation_max={max(r['violation'] for r in rows):.3g} "
        f"flights_with_violation={sum(r['violation'] > 0 for r in rows)} "
        f"horizon_violation_max={max(r['horizon_violation'] for r in rows):.3g} "
        f"tilt_max_deg={max(r['tilt_max_deg'] for r in rows):.2f} "
        f"start_violation_max={max(r['start_violation_max'] for r in rows):.3g} "
        f"nonfinite_measurements={sum(r['nonfinite_measurements'] for r in rows)} "
        f"nonfinite_commands={sum(r['nonfinite_commands'] for r in rows)}"
    )
    bad = [r for r in rows if r["failures"] or r["violation"] > 0 or r["status"] != "completed"]
    for r in bad[:10]:
        print("  ", {k: r[k] for k in ("flight", "kind", "status", "failures", "violation")},
              r["events"][:2])  # fmt: skip
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
