"""Wind: a mean wind with a log shear profile and MIL-F-8785C low-altitude Dryden turbulence.

Everything here is a pure function of arrays and floats; each function that runs inside the
flight loop has a numba twin (suffix ``_nb``) right below it, with its own equivalence test.

The turbulence model (MIL-F-8785C, §3.7.2 and §3.7.3.3; the low-altitude form, h < 1000 ft)
-------------------------------------------------------------------------------------------------
With h the height above ground in feet and W20 the wind speed at 20 ft (light 15 kt, moderate
30 kt, severe 45 kt):

- length scales ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` [ft];
- intensities ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``.

h is clipped to [10, 1000] ft (10 ft is the floor of MATLAB's Dryden blocks; 1000 ft is where the
low-altitude form ends). The three components are generated in mean-wind axes (u along the
horizontal direction of the mean wind, v horizontal to its right, w down) and rotated to NED.

Spectra, one-sided in temporal angular frequency omega [rad/s], at airspeed V::

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2

(w like v with L_w, sigma_w). Each integrates to sigma^2 over [0, inf).

Exact discretisation
--------------------
With ``b = V / L`` the u filter is the Gauss-Markov process ``du = -b u dt + sigma sqrt(2 b) dW``
and the v (w) filter the second-order system ``G(s) = sigma (b^1.5 + sqrt(3) b^0.5 s) /
(s + b)^2`` driven by unit white noise. Both are written in a *normalised* state z whose
stationary covariance is the identity (z = P^-1/2 x, with P the continuous stationary
covariance); the output is then ``u = sigma_u z_u`` and ``v = sigma_v (z_1 + sqrt(3) z_2) / 2``.
Over a step dt, with ``x = b dt``, the state transition is exactly ``Phi = exp(-x)`` (u) and
``Phi = exp(-x) [[1 + x, x], [-x, 1 - x]]`` (v, w), and the discrete noise covariance is
``Q = I - Phi Phi^T`` — the exact integral of the continuous noise over the step (it keeps
P = I stationary). So the sampled process has exactly the continuous autocovariance at every lag
k dt, its variance is exactly sigma^2 for any dt, and because ``Cov(z) = I`` is preserved by
every step whatever b is, it stays sigma^2 when altitude and airspeed (hence b and sigma) change
along the flight. The first state is drawn from the stationary law N(0, I): no transient.

Airspeed floor
--------------
The Dryden form is a frozen field convected past the vehicle at airspeed V (Taylor's
hypothesis); at hover in calm mean air V -> 0 would freeze the turbulence and put every
timescale L / V at infinity. V is floored at ``min_airspeed`` (default 1 m/s: then the slowest
timescale at 5 m up, L_u / V = 36 s, is still shorter than a flight, and a faster-moving vehicle
is not affected).

The noise is drawn outside any compiled loop (:func:`turbulence_noise`), so both engines fly
the same numbers.
"""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import kernel, twin
from cadc._typing import FloatArray
from cadc.errors import ShapeError

__all__ = [
    "FT",
    "KNOT",
    "MAX_ALTITUDE_FT",
    "MIN_ALTITUDE_FT",
    "SHEAR_Z0_FT",
    "TURBULENCE_W20",
    "dryden_parameters",
    "dryden_parameters_nb",
    "dryden_psd",
    "dryden_series",
    "dryden_series_nb",
    "dryden_step",
    "dryden_step_nb",
    "mean_wind_at",
    "mean_wind_at_nb",
    "turbulence_ned",
    "turbulence_ned_nb",
    "turbulence_noise",
    "wind_airspeed",
    "wind_airspeed_nb",
]

FT = 0.3048
"""[m] one foot."""
KNOT = 1852.0 / 3600.0
"""[m/s] one knot."""
MIN_ALTITUDE_FT = 10.0
"""[ft] floor on the height used for the Dryden scales (as MATLAB's Dryden blocks)."""
MAX_ALTITUDE_FT = 1000.0
"""[ft] top of MIL-F-8785C's low-altitude model; heights above it are clipped."""
SHEAR_Z0_FT = 0.15
"""[ft] surface roughness of the MIL-F-8785C log wind profile (its terminal-flight value)."""
TURBULENCE_W20: dict[str, float] = {
    "none": 0.0,
    "light": 15.0 * KNOT,
    "moderate": 30.0 * KNOT,
    "severe": 45.0 * KNOT,
}
"""[m/s] wind speed at 20 ft of MIL-F-8785C's named intensities (7.7 / 15.4 / 23.2 m/s)."""

N_STATE = 5
"""Normalised filter state: [u, v_1, v_2, w_1, w_2]; each noise row has this many numbers."""

_SQRT3_2 = 0.5 * math.sqrt(3.0)


# -- scales --------------------------------------------------------------------------------------


def dryden_parameters(height_m: float, w20: float) -> FloatArray:
    """MIL-F-8785C low-altitude Dryden intensities and length scales at a height.

    Parameters
    ----------
    height_m : float — height above ground [m] (clipped to [10, 1000] ft)
    w20 : float — wind speed at 20 ft [m/s] (:data:`TURBULENCE_W20` for the named ones)

    Returns
    -------
    (6,) ndarray
        ``[sigma_u, sigma_v, sigma_w, L_u, L_v, L_w]`` [m/s, m].
    """
    h = min(max(height_m / FT, MIN_ALTITUDE_FT), MAX_ALTITUDE_FT)
    base = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / base**0.4
    L_uv = h / base**1.2 * FT
    return np.array([sigma_uv, sigma_uv, sigma_w, L_uv, L_uv, h * FT])


@twin
def dryden_parameters_nb(height_m: float, w20: float, out: FloatArray) -> FloatArray:
    """Twin of :func:`dryden_parameters`, into ``out`` (6,) (returned)."""
    h = min(max(height_m / FT, MIN_ALTITUDE_FT), MAX_ALTITUDE_FT)
    base = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / base**0.4
    L_uv = h / base**1.2 * FT
    out[0] = sigma_uv
    out[1] = sigma_uv
    out[2] = sigma_w
    out[3] = L_uv
    out[4] = L_uv
    out[5] = h * FT
    return out


def dryden_psd(
    freq_hz: FloatArray, sigma: float, length: float, airspeed: float, axis: str
) -> FloatArray:
    """The analytic Dryden spectrum, one-sided in Hz (what ``scipy.signal.welch`` estimates).

    ``P(f) = 2 pi Phi(2 pi f)`` with the MIL-F-8785C forms of the module docstring; it integrates
    to sigma^2 over [0, inf).

    Parameters
    ----------
    freq_hz : (n,) ndarray — frequencies [Hz]
    sigma : float — intensity [m/s]
    length : float — length scale [m]
    airspeed : float — V [m/s] (already floored)
    axis : "u" (longitudinal, first order) or "v" / "w" (second order)

    Returns
    -------
    (n,) ndarray — [(m/s)^2 / Hz]
    """
    f = np.asarray(freq_hz, dtype=float)
    a = length / airspeed
    s2 = (2.0 * math.pi * f * a) ** 2
    if axis == "u":
        phi = sigma**2 * 2.0 * a / math.pi / (1.0 + s2)
    elif axis in ("v", "w"):
        phi = sigma**2 * a / math.pi * (1.0 + 3.0 * s2) / (1.0 + s2) ** 2
    else:
        raise ValueError(f"axis: expected 'u', 'v' or 'w', got {axis!r}")
    return 2.0 * math.pi * phi


# -- mean wind and airspeed ------------------------------------------------------------------------


def mean_wind_at(mean20: FloatArray, height_m: float, shear: bool) -> FloatArray:
    """The mean wind at a height: ``mean20`` (given at 20 ft) scaled by the log profile.

    MIL-F-8785C §3.7.3.3: ``W(h) = W20 ln(h / z0) / ln(20 / z0)``, z0 = 0.15 ft, h clipped to
    [10, 1000] ft as for the turbulence (so the vehicle on the ground feels 0.86 of W20).

    Parameters
    ----------
    mean20 : (3,) ndarray — mean wind at 20 ft, NED [m/s]
    height_m : float — height above ground [m]
    shear : bool — False: the same wind at every height

    Returns
    -------
    (3,) ndarray — NED [m/s]
    """
    m = np.asarray(mean20, dtype=float)
    if not shear:
        return m.copy()
    h = min(max(height_m / FT, MIN_ALTITUDE_FT), MAX_ALTITUDE_FT)
    return m * (math.log(h / SHEAR_Z0_FT) / math.log(20.0 / SHEAR_Z0_FT))


@twin
def mean_wind_at_nb(
    mean20: FloatArray, height_m: float, shear: bool, out: FloatArray
) -> FloatArray:
    """Twin of :func:`mean_wind_at`, into ``out`` (3,) (returned)."""
    f = 1.0
    if shear:
        h = min(max(height_m / FT, MIN_ALTITUDE_FT), MAX_ALTITUDE_FT)
        f = math.log(h / SHEAR_Z0_FT) / math.log(20.0 / SHEAR_Z0_FT)
    for i in range(3):
        out[i] = mean20[i] * f
    return out


def wind_airspeed(velocity: FloatArray, mean_wind: FloatArray, min_airspeed: float) -> float:
    """The airspeed V of the Dryden scales: ``max(|v - w_mean|, min_airspeed)`` [m/s].

    Parameters
    ----------
    velocity : (3,) ndarray — vehicle velocity, NED [m/s]
    mean_wind : (3,) ndarray — mean wind at the vehicle, NED [m/s]
    min_airspeed : float — the floor [m/s] (see the module docstring)
    """
    d = np.asarray(velocity, float) - np.asarray(mean_wind, float)
    return max(math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]), min_airspeed)


@twin
def wind_airspeed_nb(velocity: FloatArray, mean_wind: FloatArray, min_airspeed: float) -> float:
    """Twin of :func:`wind_airspeed`."""
    d0 = velocity[0] - mean_wind[0]
    d1 = velocity[1] - mean_wind[1]
    d2 = velocity[2] - mean_wind[2]
    return max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), min_airspeed)


# -- the filters -----------------------------------------------------------------------------------


def _p3(y: float) -> float:
    """``1 - exp(-y) (1 + y + y^2 / 2)`` without cancellation (the regularised gamma P(3, y))."""
    if y < 1.0:
        term = y * y * y / 6.0
        total = term
        k = 3
        while term > 1e-18 * total:
            k += 1
            term *= y / k
            total += term
        return math.exp(-y) * total
    return 1.0 - math.exp(-y) * (1.0 + y + 0.5 * y * y)


@twin
def _p3_nb(y: float) -> float:
    """Twin of :func:`_p3` (written out: mutation testing wraps ``_p3``, which numba cannot
    compile)."""
    if y < 1.0:
        term = y * y * y / 6.0
        total = term
        k = 3
        while term > 1e-18 * total:
            k += 1
            term *= y / k
            total += term
        return math.exp(-y) * total
    return 1.0 - math.exp(-y) * (1.0 + y + 0.5 * y * y)


def dryden_step(
    z: FloatArray, xi: FloatArray, lengths: FloatArray, airspeed: float, dt: float
) -> FloatArray:
    """One exact step of the normalised Dryden filters (module docstring).

    Parameters
    ----------
    z : (5,) ndarray — normalised state [u, v_1, v_2, w_1, w_2] (stationary covariance I)
    xi : (5,) ndarray — independent standard normal numbers for this step
    lengths : (3,) ndarray — [L_u, L_v, L_w] [m]
    airspeed : float — V [m/s], already floored (> 0)
    dt : float — step [s]

    Returns
    -------
    (5,) ndarray — the state one step later
    """
    out = np.empty(N_STATE)
    x = airspeed * dt / lengths[0]
    out[0] = math.exp(-x) * z[0] + math.sqrt(-math.expm1(-2.0 * x)) * xi[0]
    for axis in (1, 2):
        i = 2 * axis - 1
        x = airspeed * dt / lengths[axis]
        e = math.exp(-x)
        y = 2.0 * x
        q00 = _p3(y)
        q01 = 2.0 * x * x * math.exp(-y)
        q11 = -math.expm1(-y) + math.exp(-y) * (y - 0.5 * y * y)
        l00 = math.sqrt(q00)
        l10 = q01 / l00 if l00 > 0.0 else 0.0
        l11 = math.sqrt(max(q11 - l10 * l10, 0.0))
        z1, z2 = z[i], z[i + 1]
        out[i] = e * ((1.0 + x) * z1 + x * z2) + l00 * xi[i]
        out[i + 1] = e * (-x * z1 + (1.0 - x) * z2) + l10 * xi[i] + l11 * xi[i + 1]
    return out


@twin
def dryden_step_nb(
    z: FloatArray, xi: FloatArray, lengths: FloatArray, airspeed: float, dt: float, out: FloatArray
) -> FloatArray:
    """Twin of :func:`dryden_step`, into ``out`` (5,) (returned; may not be ``z``)."""
    x = airspeed * dt / lengths[0]
    out[0] = math.exp(-x) * z[0] + math.sqrt(-math.expm1(-2.0 * x)) * xi[0]
    for axis in range(1, 3):
        i = 2 * axis - 1
        x = airspeed * dt / lengths[axis]
        e = math.exp(-x)
        y = 2.0 * x
        q00 = _p3_nb(y)
        q01 = 2.0 * x * x * math.exp(-y)
        q11 = -math.expm1(-y) + math.exp(-y) * (y - 0.5 * y * y)
        l00 = math.sqrt(q00)
        l10 = q01 / l00 if l00 > 0.0 else 0.0
        l11 = math.sqrt(max(q11 - l10 * l10, 0.0))
        z1 = z[i]
        z2 = z[i + 1]
        out[i] = e * ((1.0 + x) * z1 + x * z2) + l00 * xi[i]
        out[i + 1] = e * (-x * z1 + (1.0 - x) * z2) + l10 * xi[i] + l11 * xi[i + 1]
    return out


def turbulence_ned(z: FloatArray, sigmas: FloatArray, mean_wind: FloatArray) -> FloatArray:
    """The turbulence velocity in NED from the normalised state.

    Mean-wind axes: u along the horizontal direction of ``mean_wind`` (north when it has no
    horizontal part), v horizontal 90 deg clockwise from it (seen from above), w down.

    Parameters
    ----------
    z : (5,) ndarray — normalised filter state
    sigmas : (3,) ndarray — [sigma_u, sigma_v, sigma_w] [m/s]
    mean_wind : (3,) ndarray — mean wind, NED [m/s] (only its direction is used)

    Returns
    -------
    (3,) ndarray — NED [m/s]
    """
    u = sigmas[0] * z[0]
    v = sigmas[1] * (0.5 * z[1] + _SQRT3_2 * z[2])
    w = sigmas[2] * (0.5 * z[3] + _SQRT3_2 * z[4])
    hn = math.hypot(mean_wind[0], mean_wind[1])
    c, s = (mean_wind[0] / hn, mean_wind[1] / hn) if hn > 0.0 else (1.0, 0.0)
    return np.array([c * u - s * v, s * u + c * v, w])


@twin
def turbulence_ned_nb(
    z: FloatArray, sigmas: FloatArray, mean_wind: FloatArray, out: FloatArray
) -> FloatArray:
    """Twin of :func:`turbulence_ned`, into ``out`` (3,) (returned)."""
    u = sigmas[0] * z[0]
    v = sigmas[1] * (0.5 * z[1] + _SQRT3_2 * z[2])
    w = sigmas[2] * (0.5 * z[3] + _SQRT3_2 * z[4])
    hn = math.hypot(mean_wind[0], mean_wind[1])
    c = 1.0
    s = 0.0
    if hn > 0.0:
        c = mean_wind[0] / hn
        s = mean_wind[1] / hn
    out[0] = c * u - s * v
    out[1] = s * u + c * v
    out[2] = w
    return out


def turbulence_noise(rng: np.random.Generator, n_steps: int) -> FloatArray:
    """The white noise of a flight's turbulence, drawn before the flight.

    Row 0 is the initial normalised state (drawn from its stationary law N(0, I)); row k + 1
    drives step k.

    Parameters
    ----------
    rng : numpy Generator — the flight's turbulence stream
    n_steps : int — inner steps of the flight

    Returns
    -------
    (n_steps + 1, 5) ndarray of standard normal numbers
    """
    return rng.standard_normal((n_steps + 1, N_STATE))


# -- a whole series (tests, figures, offline use) --------------------------------------------------


def _check_series_args(noise: FloatArray, heights: FloatArray, airspeeds: FloatArray) -> int:
    if noise.ndim != 2 or noise.shape[1] != N_STATE:
        raise ShapeError(f"noise: expected (n + 1, {N_STATE}), got {noise.shape}")
    n = noise.shape[0] - 1
    for name, arr in (("heights", heights), ("airspeeds", airspeeds)):
        if arr.shape != (n,):
            raise ShapeError(f"{name}: expected ({n},) to match noise, got {arr.shape}")
    return n


def dryden_series(
    noise: FloatArray,
    dt: float,
    heights: FloatArray,
    airspeeds: FloatArray,
    w20: float,
    mean_wind: FloatArray,
) -> FloatArray:
    """Turbulence along a prescribed height and airspeed profile (Python reference).

    Sample k is the output of the state after k steps (sample 0: the stationary initial state),
    with the scales of ``heights[k]`` and the airspeed ``airspeeds[k]`` (floored by the caller).

    Parameters
    ----------
    noise : (n + 1, 5) ndarray — from :func:`turbulence_noise`
    dt : float — step [s]
    heights : (n,) ndarray — height above ground [m] at each sample
    airspeeds : (n,) ndarray — V [m/s] at each sample (> 0)
    w20 : float — [m/s]
    mean_wind : (3,) ndarray — NED [m/s] (sets the mean-wind axes)

    Returns
    -------
    (n, 3) ndarray — NED turbulence [m/s]
    """
    noise = np.asarray(noise, dtype=float)
    heights = np.asarray(heights, dtype=float)
    airspeeds = np.asarray(airspeeds, dtype=float)
    n = _check_series_args(noise, heights, airspeeds)
    mean = np.asarray(mean_wind, dtype=float)
    out = np.empty((n, 3))
    z = noise[0].copy()
    for k in range(n):
        par = dryden_parameters(float(heights[k]), w20)
        out[k] = turbulence_ned(z, par[0:3], mean)
        z = dryden_step(z, noise[k + 1], par[3:6], float(airspeeds[k]), dt)
    return out


@kernel  # allocates its output: compiled with numba's runtime
def _dryden_series_kernel(
    noise: FloatArray,
    dt: float,
    heights: FloatArray,
    airspeeds: FloatArray,
    w20: float,
    mean_wind: FloatArray,
) -> FloatArray:
    n = noise.shape[0] - 1
    out = np.empty((n, 3))
    z = noise[0].copy()
    z_next = np.empty(N_STATE)
    par = np.empty(6)
    for k in range(n):
        dryden_parameters_nb(heights[k], w20, par)
        turbulence_ned_nb(z, par[0:3], mean_wind, out[k])
        dryden_step_nb(z, noise[k + 1], par[3:6], airspeeds[k], dt, z_next)
        z[:] = z_next
    return out


def dryden_series_nb(
    noise: FloatArray,
    dt: float,
    heights: FloatArray,
    airspeeds: FloatArray,
    w20: float,
    mean_wind: FloatArray,
) -> FloatArray:
    """Twin of :func:`dryden_series`: the same loop, compiled (for long series)."""
    noise = np.ascontiguousarray(noise, dtype=float)
    heights = np.ascontiguousarray(heights, dtype=float)
    airspeeds = np.ascontiguousarray(airspeeds, dtype=float)
    _check_series_args(noise, heights, airspeeds)
    mean = np.ascontiguousarray(mean_wind, dtype=float)
    return _dryden_series_kernel(noise, float(dt), heights, airspeeds, float(w20), mean)
