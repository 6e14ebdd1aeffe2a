"""Metrics of a run (SPEC §7), computed from its time series."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from cadc._typing import FloatArray
from cadc.outer.mpc import constraint_violation
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

#: [m] a disturbance event has recovered when the tracking error is back below this
RECOVERY_THRESHOLD_M = 0.05


def _stats_us(times_s: FloatArray) -> dict[str, float]:
    if times_s.size == 0:
        return {"median": 0.0, "p99": 0.0, "max": 0.0}
    us = times_s * 1e6
    return {
        "median": float(np.median(us)),
        "p99": float(np.percentile(us, 99)),
        "max": float(np.max(us)),
    }


def disturbance_events(
    t: FloatArray, tracking_err: FloatArray, event_times: list[float]
) -> list[dict[str, float | None]]:
    """Per change of the disturbance: peak tracking error until the next change, and the time
    after the change until the error is back below :data:`RECOVERY_THRESHOLD_M` for good."""
    out = []
    edges = [*sorted(set(event_times)), float("inf")]
    for start, stop in itertools.pairwise(edges):
        sel = (t >= start) & (t < stop)
        if not np.any(sel):
            continue
        err, tt = tracking_err[sel], t[sel]
        above = np.nonzero(err > RECOVERY_THRESHOLD_M)[0]
        recovery = 0.0 if above.size == 0 else float(tt[above[-1]] - start + (t[1] - t[0]))
        recovered = above.size == 0 or above[-1] < err.size - 1
        out.append(
            {
                "time_s": float(start),
                "peak_tracking_error_m": float(err.max()),
                "recovery_time_s": recovery if recovered else None,  # not recovered
            }
        )
    return out


def compute_metrics(
    *,
    scenario: str,
    controller: str,
    status: str,
    t: FloatArray,
    x: FloatArray,
    x_ref: FloatArray,
    y_ref: FloatArray,
    ref_accel: FloatArray,
    u_applied: FloatArray,
    flags: np.ndarray,
    duration_s: float,
    mpc_solve_times_s: FloatArray,
    mpc_failures: int,
    wall_time_s: float,
    mpc_settings: MpcSettings,
    params: QuadrotorParams,
    event_times: list[float],
) -> dict[str, Any]:
    """The ``metrics.json`` dictionary (units in the key names, angles in degrees)."""
    pos_err = np.linalg.norm(x[:, 0:3] - y_ref[:, 0:3], axis=1)
    trk_err = np.linalg.norm(x[:, 0:3] - x_ref[:, 0:3], axis=1)
    deg = np.degrees
    att = np.abs(deg(x[:, 6:8]))
    ref_att = np.abs(deg(x_ref[:, 6:8]))
    att_trk = np.abs(deg(x[:, 6:8] - x_ref[:, 6:8]))
    tilt = mpc_settings.max_tilt_deg
    violation = constraint_violation(ref_accel, mpc_settings, params)
    sat = (flags & 4) != 0
    n = max(t.size, 1)
    simulated = float(t[-1] + (t[1] - t[0])) if t.size > 1 else 0.0
    return {
        "scenario": scenario,
        "controller": controller,
        "status": status,
        "duration_s": float(duration_s),
        "simulated_s": simulated,
        "position_rmse_m": float(np.sqrt(np.mean(pos_err**2))),
        "position_error_max_m": float(pos_err.max()),
        "final_position_error_m": float(pos_err[-1]),
        "tracking_rmse_m": float(np.sqrt(np.mean(trk_err**2))),
        "tracking_error_max_m": float(trk_err.max()),
        "attitude_max_deg": {"roll": float(att[:, 0].max()), "pitch": float(att[:, 1].max())},
        "reference_attitude_max_deg": {
            "roll": float(ref_att[:, 0].max()),
            "pitch": float(ref_att[:, 1].max()),
        },
        "reference_attitude_min_deg": {
            "roll": float(deg(x_ref[:, 6]).min()),
            "pitch": float(deg(x_ref[:, 7]).min()),
        },
        "attitude_tracking_error_max_deg": {
            "roll": float(att_trk[:, 0].max()),
            "pitch": float(att_trk[:, 1].max()),
        },
        "attitude_envelope_excess_deg": float(max(att.max() - tilt, 0.0)),
        "reference_constraint_violation": float(violation.max()),
        "thrust_range_n": [float(u_applied[:, 0].min()), float(u_applied[:, 0].max())],
        "rotor_saturation_fraction": float(np.count_nonzero(sat) / n),
        "mpc": {
            "solves": int(mpc_solve_times_s.size),
            "failures": int(mpc_failures),
            "solve_time_us": _stats_us(mpc_solve_times_s),
        },
        "disturbance_events": disturbance_events(t, trk_err, event_times),
        "wall_time_s": float(wall_time_s),
        "realtime_factor": float(simulated / wall_time_s) if wall_time_s > 0 else None,
    }
