"""The budgets inner-loop designs are compared under (docs/guide/fairness.md): gain and noise.

Both bind every family alike. The gain budget is the largest entry of the linear state feedback
``u_fb = K x_e`` a design amounts to at hover, in one set of units for all (thrust [N] and
pseudo-controls [rad/s^2] per unit of state error, the units of CHADC's ``K``); the noise budget
is the hover rotor-speed noise that sensor noise alone causes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cadc.errors import ConfigError
from cadc.inner.se3 import Se3Gains, se3_hover_gain
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains
from cadc.models.actuators import pseudo_to_wrench, rotor_speeds_squared
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.sim.simulator import simulate

Gains = ChadcGains | IntegralHinfGains | Se3Gains

#: The sensor noise the noise budget is measured with by default: windy-square's ``[sensors]``
#: (GNSS-RTK + IMU class estimate; see that scenario's notes), without its delay.
DEFAULT_NOISE: dict[str, float] = {
    "position_noise": 0.02,  # m
    "velocity_noise": 0.05,  # m/s
    "attitude_noise_deg": 0.3,  # deg
    "rate_noise_deg": 0.6,  # deg/s
}
#: [s] hover flown for the noise budget, and the start-up excluded from its RMS
NOISE_HOVER_S = 6.0
NOISE_SETTLE_S = 1.0


def gain_budget(gains: Gains, params: QuadrotorParams | None = None) -> float:
    """The largest gain entry ``max |K_ij|`` of the design's state feedback at hover.

    CHADC and the baseline: their ``K`` (for the baseline, feedback and integral gains). The
    observer gain ``L`` is not counted: it is bounded by the observer's pole regions and its
    noise shows in :func:`noise_budget`.

    SE(3): read from its linearisation at hover. Near hover (level, yaw 0) the law is, to first
    order, a linear state feedback ``u_fb = K x_e`` (4, 12) in the same units as CHADC's ``K``
    (:func:`cadc.inner.se3.se3_hover_gain`): thrust ``m (kp_z e_z + kv_z e_vz)``, the attitude
    loop ``-kR e_eta - kOmega e_eta_dot``, and the position loop through the commanded tilt,
    ``kR kp / g`` and ``kR kv / g``. The budget is its largest ``|K_ij|``; it depends on the
    vehicle's mass and gravity, hence ``params`` (docs/guide/conventions.md defaults when
    omitted).
    """
    if isinstance(gains, Se3Gains):
        p = QuadrotorParams() if params is None else params
        return float(np.max(np.abs(se3_hover_gain(gains, p))))
    return float(np.max(np.abs(gains.K)))


def noise_budget(
    gains: Gains,
    params: QuadrotorParams | None = None,
    *,
    sensors: dict[str, Any] | None = None,
    seed: int = 0,
    duration: float = NOISE_HOVER_S,
) -> float:
    """RMS [rad/s] of the commanded rotor speeds' deviation that sensor noise alone causes in hover.

    Flies a hover 5 m up (no disturbance, no wind, ideal motors, the exact model as plant) with
    the measurement noise ``sensors`` (a ``[sensors]`` table; :data:`DEFAULT_NOISE` when
    omitted), converts each commanded input to rotor speeds through Remark 1 and the mixing
    (eq. 2) at the measured state, and returns the RMS over the four rotors and the time after
    :data:`NOISE_SETTLE_S` of the deviation from each rotor's mean. Without noise the command
    in hover is constant, so all of the deviation is the noise's.

    Parameters
    ----------
    gains : ChadcGains, IntegralHinfGains or Se3Gains
    params : QuadrotorParams, optional
        Vehicle (model and plant); docs/guide/conventions.md defaults when omitted.
    sensors : dict, optional
        ``[sensors]`` keys (docs/real-world.md).
    seed : int
        The flight's seed (the noise's stream).
    duration : float
        [s] hover length, > NOISE_SETTLE_S.
    """
    params = QuadrotorParams() if params is None else params
    if not duration > NOISE_SETTLE_S:
        raise ConfigError(f"duration: expected > {NOISE_SETTLE_S} s, got {duration!r}")
    controller = (
        "chadc"
        if isinstance(gains, ChadcGains)
        else "se3"
        if isinstance(gains, Se3Gains)
        else "hinf-integral"
    )
    sc = Scenario.model_validate(
        {
            "name": "noise-budget-hover",
            "duration": duration,
            "seed": seed,
            "vehicle": params.model_dump(),
            "initial": {"position": [0.0, 0.0, -5.0]},
            "reference": {"kind": "step", "position": [0.0, 0.0, -5.0]},
            "inner": {"controller": controller, "gains": "paper"},
            "sensors": dict(DEFAULT_NOISE if sensors is None else sensors),
        }
    )
    result = simulate(sc, gains=gains)
    keep = result.t >= NOISE_SETTLE_S
    xs = np.where(np.isfinite(result.x_meas), result.x_meas, result.x)[keep]
    us = result.u_cmd[keep]
    omega = np.empty((len(us), 4))
    for i in range(len(us)):
        sq = rotor_speeds_squared(pseudo_to_wrench(xs[i], us[i], params), params)
        omega[i] = np.sqrt(np.maximum(sq, 0.0))
    dev = omega - omega.mean(axis=0)
    return float(np.sqrt(np.mean(dev**2)))
