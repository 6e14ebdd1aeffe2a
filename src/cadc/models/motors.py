"""Rotor-speed dynamics: first order with time constant tau, speed limits, degraded rotors.

``tau omega' = omega_c - omega`` with the command held over the step is integrated exactly:
``omega+ = omega_c + (omega - omega_c) exp(-dt / tau)`` — stable and exact for any tau and dt,
including tau < dt; tau = 0 is the ideal motor (omega+ = omega_c, as before this model existed).
The command is first clipped to [min_speed, max_speed].

A per-rotor thrust scale s_i (a damaged propeller, a weak motor) multiplies what the rotor
produces, thrust and reaction torque alike: the wrench is ``mixing @ (s * omega^2)``. Rotor
faults (``[[faults.rotor]]``) multiply the scale from their instant on.
"""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray, IntArray

__all__ = [
    "motor_step",
    "motor_step_nb",
    "thrust_scales_at",
    "thrust_scales_at_nb",
]


def motor_step(
    speeds: FloatArray,
    commanded: FloatArray,
    time_constant: float,
    dt: float,
    min_speed: float,
    max_speed: float,
) -> FloatArray:
    """One exact step of the first-order rotor speeds.

    Parameters
    ----------
    speeds : (4,) ndarray — rotor speeds now [rad/s]
    commanded : (4,) ndarray — commanded speeds, held over the step [rad/s]
    time_constant : float — tau [s] (0: ideal)
    dt : float — step [s]
    min_speed, max_speed : float — limits of the command [rad/s]

    Returns
    -------
    (4,) ndarray — the speeds one step later [rad/s]
    """
    cmd = np.clip(np.asarray(commanded, dtype=float), min_speed, max_speed)
    if time_constant <= 0.0:
        return cmd
    a = math.exp(-dt / time_constant)
    return cmd + (np.asarray(speeds, dtype=float) - cmd) * a


@twin
def motor_step_nb(
    speeds: FloatArray,
    commanded: FloatArray,
    time_constant: float,
    dt: float,
    min_speed: float,
    max_speed: float,
    out: FloatArray,
) -> FloatArray:
    """Twin of :func:`motor_step`, into ``out`` (4,) (returned; may be ``speeds``)."""
    a = math.exp(-dt / time_constant) if time_constant > 0.0 else 0.0
    for i in range(4):
        c = min(max(commanded[i], min_speed), max_speed)
        out[i] = c + (speeds[i] - c) * a if time_constant > 0.0 else c
    return out


def thrust_scales_at(
    t: float,
    base: FloatArray,
    fault_rotor: IntArray,
    fault_at: FloatArray,
    fault_scale: FloatArray,
) -> FloatArray:
    """The per-rotor thrust scales at time t: ``base`` times every fault that has begun.

    Parameters
    ----------
    t : float — time [s]
    base : (4,) ndarray — ``[plant.motors] thrust_scale``
    fault_rotor : (m,) int ndarray — rotor of each fault, 0-based
    fault_at : (m,) ndarray — onset of each fault [s]
    fault_scale : (m,) ndarray — factor of each fault

    Returns
    -------
    (4,) ndarray
    """
    out = np.asarray(base, dtype=float).copy()
    for j in range(len(fault_at)):
        if t >= fault_at[j]:
            out[int(fault_rotor[j])] *= fault_scale[j]
    return out


@twin
def thrust_scales_at_nb(
    t: float,
    base: FloatArray,
    fault_rotor: FloatArray,
    fault_at: FloatArray,
    fault_scale: FloatArray,
    out: FloatArray,
) -> FloatArray:
    """Twin of :func:`thrust_scales_at`, into ``out`` (4,) (returned)."""
    for i in range(4):
        out[i] = base[i]
    for j in range(fault_at.shape[0]):
        if t >= fault_at[j]:
            out[fault_rotor[j]] *= fault_scale[j]
    return out
