"""The start of a re-plan: its initial condition, and that start projected onto set (20).

:func:`initial_condition` is what :meth:`cadc.outer.mpc.FlatnessMPC.initial_condition` computes
(the previous plan's flat outputs, or the measured state through eq. (6) with the higher
derivatives from the previous plan), and :func:`cadc.outer.recovery.projected` pulls its
acceleration back inside set (20) when it lies outside. :func:`start_nb` is both in one compiled
call, the twin the MPC's compiled re-plan uses (the same numbers, bit for bit).
"""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.flat.flatness import measured_flat_state
from cadc.flat.plan import Plan, plan_eval
from cadc.params import QuadrotorParams


def initial_condition(
    prev: Plan | None,
    from_plan: bool,
    t: float,
    x: FloatArray,
    thrust: float,
    params: QuadrotorParams,
    c: int,
) -> FloatArray:
    """The initial condition (4, c) of the plan starting at ``t`` after ``prev`` (or none).

    ``from_plan`` (``initial_condition = "plan"``): the previous plan's flat outputs at ``t`` (a
    continuous reference). Otherwise, or with no previous plan: position, velocity, yaw and yaw
    rate from the state ``x`` (12,), the acceleration from the attitude and the applied
    ``thrust`` [N] through eq. (6) (:func:`~cadc.flat.flatness.measured_flat_state`), and the
    higher derivatives from the previous plan (zero before the first plan).
    """
    prev_sig = prev.evaluate(t)[:, :c] if prev is not None else None
    if from_plan and prev_sig is not None:
        return prev_sig
    sigma0 = measured_flat_state(x, thrust, params, c - 1)
    if prev_sig is not None and c > 3:
        sigma0[:, 3:] = prev_sig[:, 3:]
    if prev_sig is not None:
        sigma0[3, 2:] = prev_sig[3, 2:]
    return sigma0


@twin
def start_nb(
    breaks, coeffs, has_prev, from_plan, t, x, thrust, m, g, C, b, margin, sigma0, sig
):  # pragma: no cover - compiled
    """:func:`initial_condition` then :func:`cadc.outer.recovery.projected` into ``sigma0``
    (4, c), c >= 3; returns how far outside set (20) the start was [m/s^2].

    ``breaks``, ``coeffs``: the previous plan (read when ``has_prev``); ``m`` [kg], ``g``
    [m/s^2]: the controller's model; ``C`` (6, 4), ``b`` (6,): set (20)'s rows as the MPC holds
    them (shifted or not); ``margin`` [m/s^2]: how far inside a projected start lands; ``sig``
    (4, 5): work.
    """
    c = sigma0.shape[1]
    if has_prev:
        plan_eval(breaks, coeffs, t, sig)
    if from_plan and has_prev:
        for j in range(4):
            for k in range(c):
                sigma0[j, k] = sig[j, k]
    else:
        for j in range(4):
            for k in range(c):
                sigma0[j, k] = 0.0
        phi, theta = x[6], x[7]
        a = thrust / m
        for j in range(3):
            sigma0[j, 0] = x[j]
            sigma0[j, 1] = x[3 + j]
        sigma0[0, 2] = -a * math.cos(phi) * math.sin(theta)
        sigma0[1, 2] = a * math.sin(phi)
        sigma0[2, 2] = g - a * math.cos(phi) * math.cos(theta)
        sigma0[3, 0] = x[8]
        sigma0[3, 1] = x[11]
        if has_prev:
            for k in range(3, c):
                for j in range(3):
                    sigma0[j, k] = sig[j, k]
            for k in range(2, c):
                sigma0[3, k] = sig[3, k]
    a0, a1, a2 = sigma0[0, 2], sigma0[1, 2], sigma0[2, 2]
    if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2)):
        return 0.0
    violation = -np.inf
    scale = np.inf
    over = False
    for r in range(C.shape[0]):
        lhs = C[r, 0] * a0 + C[r, 1] * a1 + C[r, 2] * a2
        violation = max(violation, lhs - b[r])
        if lhs > b[r] - margin:
            over = True
            scale = min(scale, (b[r] - margin) / lhs)
    violation = max(violation, 0.0)
    if violation > 0.0 and over:
        s = min(max(scale, 0.0), 1.0)
        sigma0[0, 2], sigma0[1, 2], sigma0[2, 2] = a0 * s, a1 * s, a2 * s
        for j in range(3):
            for k in range(3, c):
                sigma0[j, k] = 0.0
    return violation
