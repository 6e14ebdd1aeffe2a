"""What the controllers see: the true state with noise, bias, delay, dropouts and bad values.

The measurement is the 12-state of eq. (6), ``[p, v, eta, eta_dot]`` [m, m/s, rad, rad/s].
Groups of Gaussian noise and constant bias:

- position, velocity, attitude: added to p, v, eta;
- body rates: a gyroscope measures the body rates Omega, so the rate noise and bias are added
  to ``Omega = Psi(eta) eta_dot`` and the result is mapped back to Euler-angle rates with the
  *measured* attitude, ``eta_dot_m = Psi(eta_m)^-1 (Omega + n + b)`` (eq. 3) — what an estimator
  that holds an attitude estimate and a gyro would report. (With no attitude noise this is the
  true Psi; with attitude noise, the rates carry its effect too.)

A delay of d whole inner steps is exact: the measurement at step k is built from the true state
at step ``max(k - d, 0)`` (before the flight the vehicle sat at its initial state). A dropout
makes the whole measurement NaN; a fault (``[faults] nan_probability``) makes single channels
NaN or +-inf. The controllers' existing rejection path handles both (feed-forward only, the
observer holds; flag ``MEASUREMENT_REJECTED``).

All random numbers are drawn before the flight (:func:`sensor_noise`, :func:`dropouts`,
:func:`channel_faults`), so both engines see the same ones; :func:`measure` (and its twin)
only adds them up.
"""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import BoolArray, FloatArray
from cadc.errors import ShapeError
from cadc.models.rotation import body_rates_to_euler_rates, euler_rate_matrix

__all__ = [
    "channel_faults",
    "dropouts",
    "measure",
    "measure_nb",
    "measure_series",
    "sensor_noise",
    "sensor_reading",
    "sensor_reading_nb",
]


def sensor_noise(rng: np.random.Generator, n_steps: int, sigmas: FloatArray) -> FloatArray:
    """The noise of every step, drawn before the flight.

    Parameters
    ----------
    rng : numpy Generator — the flight's sensor-noise stream
    n_steps : int
    sigmas : (4,) ndarray — standard deviations [position m, velocity m/s, attitude rad,
        body rates rad/s]

    Returns
    -------
    (n_steps, 12) ndarray — columns [p (3), v (3), eta (3), Omega (3)] in SI units
    """
    noise = rng.standard_normal((n_steps, 12))
    noise *= np.repeat(np.asarray(sigmas, dtype=float), 3)  # in place: one array per flight
    return noise


def dropouts(rng: np.random.Generator, n_steps: int, probability: float) -> BoolArray:
    """(n_steps,) bool: the whole measurement of that step is missing (probability per step)."""
    return rng.random(n_steps) < probability


def channel_faults(rng: np.random.Generator, n_steps: int, probability: float) -> FloatArray:
    """Per step and channel: 0.0 (intact) or NaN, +inf, -inf (one third each), to be *added*.

    Parameters
    ----------
    rng : numpy Generator — the flight's fault stream
    n_steps : int
    probability : float — per step and channel, in [0, 1]

    Returns
    -------
    (n_steps, 12) ndarray
    """
    hit = rng.random((n_steps, 12)) < probability
    kind = rng.integers(0, 3, size=(n_steps, 12))
    bad = np.array([np.nan, np.inf, -np.inf])[kind]
    return np.where(hit, bad, 0.0)


def measure(x: FloatArray, noise: FloatArray, bias: FloatArray, dropped: bool) -> FloatArray:
    """One measurement from the (delayed) true state.

    Parameters
    ----------
    x : (12,) ndarray — true state of eq. (6) [m, m/s, rad, rad/s]
    noise : (12,) ndarray — this step's noise, columns [p, v, eta, Omega] (SI)
    bias : (12,) ndarray — constant bias, same columns
    dropped : bool — the whole measurement is missing

    Returns
    -------
    (12,) ndarray — measured state of eq. (6); all NaN when dropped
    """
    if dropped:
        return np.full(12, np.nan)
    x = np.asarray(x, dtype=float)
    out = np.empty(12)
    out[0:9] = x[0:9] + noise[0:9] + bias[0:9]
    omega = euler_rate_matrix(x[6:9]) @ x[9:12] + noise[9:12] + bias[9:12]
    if abs(math.cos(out[6])) < 1e-9:  # the Euler-rate map is singular at roll +-90 deg
        out[9:12] = np.nan
    else:
        out[9:12] = body_rates_to_euler_rates(out[6:9], omega)
    return out


@twin
def measure_nb(
    x: FloatArray, noise: FloatArray, bias: FloatArray, dropped: bool, out: FloatArray
) -> FloatArray:
    """Twin of :func:`measure` (Psi and its inverse written out, eq. 3), into ``out`` (12,)."""
    if dropped:
        out[:] = np.nan
        return out
    for i in range(9):
        out[i] = x[i] + noise[i] + bias[i]
    sf, cf = math.sin(x[6]), math.cos(x[6])
    ss, cs = math.sin(x[8]), math.cos(x[8])
    dphi, dth, dpsi = x[9], x[10], x[11]
    w0 = cs * dphi + cf * ss * dth + noise[9] + bias[9]
    w1 = -ss * dphi + cf * cs * dth + noise[10] + bias[10]
    w2 = -sf * dth + dpsi + noise[11] + bias[11]
    sf, cf = math.sin(out[6]), math.cos(out[6])
    ss, cs = math.sin(out[8]), math.cos(out[8])
    if abs(cf) < 1e-9:
        out[9:12] = np.nan
        return out
    out[9] = cs * w0 - ss * w1
    out[10] = (ss * w0 + cs * w1) / cf
    out[11] = w2 + sf * out[10]
    return out


def measure_series(
    x_true: FloatArray,
    noise: FloatArray,
    dropped: BoolArray,
    bias: FloatArray,
    delay_steps: int,
) -> FloatArray:
    """The measurements of a whole flight from its true states (tests, offline use).

    Parameters
    ----------
    x_true : (n, 12) ndarray — true states, one per inner step
    noise : (n, 12) ndarray — from :func:`sensor_noise`
    dropped : (n,) bool ndarray — from :func:`dropouts`
    bias : (12,) ndarray
    delay_steps : int — d >= 0

    Returns
    -------
    (n, 12) ndarray — row k measures ``x_true[max(k - d, 0)]``
    """
    x_true = np.asarray(x_true, dtype=float)
    n = x_true.shape[0]
    if x_true.shape != (n, 12) or np.shape(noise) != (n, 12) or np.shape(dropped) != (n,):
        raise ShapeError(
            f"x_true, noise, dropped: expected (n, 12), (n, 12), (n,), got {x_true.shape}, "
            f"{np.shape(noise)}, {np.shape(dropped)}"
        )
    out = np.empty((n, 12))
    for k in range(n):
        out[k] = measure(x_true[max(k - delay_steps, 0)], noise[k], bias, bool(dropped[k]))
    return out


def sensor_reading(
    k: int,
    x_true: FloatArray,
    history: FloatArray,
    noise: FloatArray,
    bias: FloatArray,
    dropped: BoolArray,
    faults: FloatArray,
    delay_steps: int,
) -> FloatArray:
    """What the controllers see at step ``k``: :func:`measure` of the true state ``delay_steps``
    earlier, with this step's noise, the bias, the dropout and the channel faults
    (docs/real-world.md).

    Parameters
    ----------
    k : int — inner step
    x_true : (12,) ndarray — true state of eq. (6) at step k
    history : (n, 12) ndarray — the true states of the steps before k (rows 0 .. k-1 used)
    noise : (n, 12) ndarray; bias : (12,); dropped : (n,) bool; faults : (n, 12) — 0, NaN or inf
    delay_steps : int — d >= 0: row k measures the state of step max(k - d, 0)

    Returns
    -------
    (12,) ndarray — NaN where missing
    """
    j = max(k - delay_steps, 0)
    x = x_true if j == k else history[j]
    return measure(x, noise[k], bias, bool(dropped[k])) + faults[k]


@twin
def sensor_reading_nb(
    k, x_true, history, noise, bias, dropped, faults, delay_steps, out
):  # pragma: no cover
    """Twin of :func:`sensor_reading`, into ``out`` (12,)."""
    j = max(k - delay_steps, 0)
    if j == k:
        measure_nb(x_true, noise[k], bias, dropped[k], out)
    else:
        measure_nb(history[j], noise[k], bias, dropped[k], out)
    for i in range(12):
        out[i] += faults[k, i]
