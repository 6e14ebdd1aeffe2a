"""Differential flatness of the quadrotor, eqs. (16)-(18) with the corrections of
docs/guide/paper.md, erratum 1.

Flat output ``sigma`` (4, 5): rows x, y, z, psi; columns the derivatives 0..4 (value .. snap) in
seconds. With ``f = g - z''`` and ``h = sqrt(x''^2 + f^2)``::

    theta = atan2(-x'', f)                 (17b)
    phi   = atan2(y'', h)                  (17a, missing in the paper's text)
    u     = m sqrt(x''^2 + y''^2 + f^2)    (18a)
    u_phi = phi'', u_theta = theta'', u_psi = psi''   (18b)

The attitude rates and accelerations are the analytic time derivatives (they need jerk and snap).
"""

from __future__ import annotations

import math

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import ShapeError, SingularityError
from cadc.params import QuadrotorParams

#: [m/s^2] below this ``|(x'', g - z'')|`` the thrust direction is undefined (free fall).
SINGULAR_ACCEL = 1e-3


def flat_to_state_input(
    sigma: FloatArray, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray]:
    """Eqs. (17)-(18): flat outputs and their derivatives -> state (12,) and input (4,).

    Parameters
    ----------
    sigma : (4, 5) ndarray — rows x, y, z [m], psi [rad]; columns d^0..d^4/dt^k
    params : QuadrotorParams

    Returns
    -------
    x : (12,) ndarray — state of eq. (6)
    u : (4,) ndarray — [thrust N, u_phi, u_theta, u_psi rad/s^2]

    Raises
    ------
    SingularityError
        When ``x''`` and ``g - z''`` both vanish (the plan is in free fall), where the attitude
        is undefined.
    """
    sigma = np.asarray(sigma, dtype=float)
    if sigma.shape != (4, 5):
        raise ShapeError(f"sigma: expected (4, 5) [x, y, z, psi] x [d0..d4], got {sigma.shape}")
    g = params.gravity
    _, _, ax, jx, sx = sigma[0]
    _, _, ay, jy, sy = sigma[1]
    _, _, az, jz, sz = sigma[2]
    f, fd, fdd = g - az, -jz, -sz
    h2 = ax * ax + f * f
    if h2 < SINGULAR_ACCEL**2:
        raise SingularityError(
            f"flat map undefined: |(x'', g - z'')| = {np.sqrt(h2):.3g} m/s^2 < {SINGULAR_ACCEL} "
            "(free fall: no thrust direction); keep z'' <= g - epsilon in the plan"
        )
    h = np.sqrt(h2)
    hd = (ax * jx + f * fd) / h
    hdd = (jx * jx + ax * sx + fd * fd + f * fdd - hd * hd) / h
    # pitch, eq. (17b)
    theta = np.arctan2(-ax, f)
    n_t = -f * jx + ax * fd
    dn_t = -f * sx + ax * fdd
    dd_t = 2.0 * (ax * jx + f * fd)
    theta_d = n_t / h2
    theta_dd = (dn_t * h2 - n_t * dd_t) / (h2 * h2)
    # roll, eq. (17a)
    q2 = ay * ay + h2
    phi = np.arctan2(ay, h)
    n_p = h * jy - ay * hd
    dn_p = h * sy - ay * hdd
    dq2 = 2.0 * (ay * jy + h * hd)
    phi_d = n_p / q2
    phi_dd = (dn_p * q2 - n_p * dq2) / (q2 * q2)

    x = np.array(
        [
            sigma[0, 0],
            sigma[1, 0],
            sigma[2, 0],
            sigma[0, 1],
            sigma[1, 1],
            sigma[2, 1],
            phi,
            theta,
            sigma[3, 0],
            phi_d,
            theta_d,
            sigma[3, 1],
        ]
    )
    u = np.array([params.mass * np.sqrt(q2), phi_dd, theta_dd, sigma[3, 2]])
    return x, u


def measured_flat_state(
    x: FloatArray, thrust: float, params: QuadrotorParams, order: int
) -> FloatArray:
    """Flat-output derivatives 0..``order`` read off a measured state (the paper's eq. 34 inputs).

    Position and velocity come from the state, the acceleration from the attitude and the
    thrust through eq. (6) without disturbance (what an accelerometer-free estimate gives);
    yaw and its rate from the state. Higher derivatives are not measurable and are returned as
    zero; the MPC fills them from its previous plan when it has one.

    Parameters
    ----------
    x : (12,) ndarray — state of eq. (6)
    thrust : float — [N] thrust applied last
    order : int — highest derivative wanted (2 or 4)

    Returns
    -------
    (4, order + 1) ndarray
    """
    phi, theta = x[6], x[7]
    a = thrust / params.mass
    out = np.zeros((4, order + 1))
    out[0:3, 0] = x[0:3]
    out[0:3, 1] = x[3:6]
    out[0, 2] = -a * np.cos(phi) * np.sin(theta)
    out[1, 2] = a * np.sin(phi)
    out[2, 2] = params.gravity - a * np.cos(phi) * np.cos(theta)
    out[3, 0] = x[8]
    out[3, 1] = x[11]
    return out


@twin
def flat_to_state_input_nb(sig, m, g, x, u):  # pragma: no cover - compiled
    """:func:`flat_to_state_input` into ``x`` (12,) and ``u`` (4,); returns False when singular.

    ``m`` [kg] and ``g`` [m/s^2] as scalars; nothing is written when singular.
    """
    ax, jx, sx = sig[0, 2], sig[0, 3], sig[0, 4]
    ay, jy, sy = sig[1, 2], sig[1, 3], sig[1, 4]
    az, jz, sz = sig[2, 2], sig[2, 3], sig[2, 4]
    f, fd, fdd = g - az, -jz, -sz
    h2 = ax * ax + f * f
    if h2 < SINGULAR_ACCEL**2:
        return False
    h = math.sqrt(h2)
    hd = (ax * jx + f * fd) / h
    hdd = (jx * jx + ax * sx + fd * fd + f * fdd - hd * hd) / h
    theta = math.atan2(-ax, f)
    n_t = -f * jx + ax * fd
    dn_t = -f * sx + ax * fdd
    dd_t = 2.0 * (ax * jx + f * fd)
    q2 = ay * ay + h2
    phi = math.atan2(ay, h)
    n_p = h * jy - ay * hd
    dn_p = h * sy - ay * hdd
    dq2 = 2.0 * (ay * jy + h * hd)
    x[0], x[1], x[2] = sig[0, 0], sig[1, 0], sig[2, 0]
    x[3], x[4], x[5] = sig[0, 1], sig[1, 1], sig[2, 1]
    x[6], x[7], x[8] = phi, theta, sig[3, 0]
    x[9] = n_p / q2
    x[10] = n_t / h2
    x[11] = sig[3, 1]
    u[0] = m * math.sqrt(q2)
    u[1] = (dn_p * q2 - n_p * dq2) / (q2 * q2)
    u[2] = (dn_t * h2 - n_t * dd_t) / (h2 * h2)
    u[3] = sig[3, 2]
    return True


# ---------------------------------------------------------------------------------------------
# The same map for an acceleration the vehicle must fly (the envelope inner loop)
# ---------------------------------------------------------------------------------------------


def thrust_acceleration(phi: float, theta: float, thrust: float, m: float, g: float) -> FloatArray:
    """Eq. (6)'s translational rows without disturbance: the acceleration (3,) [m/s^2] that a
    thrust ``thrust`` [N] along the body axis gives at roll ``phi`` and pitch ``theta`` [rad].

    ``[-(u/m) cos(phi) sin(theta), (u/m) sin(phi), g - (u/m) cos(phi) cos(theta)]``; yaw does not
    enter (R = Ry(theta) Rx(phi) Rz(psi) turns the body axis by pitch and roll only).
    """
    s = thrust / m
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    return np.array([-s * cf * st, s * sf, g - s * cf * ct])


def attitude_for_acceleration(
    a: FloatArray, g: float, tan_max: float, f_min: float
) -> tuple[float, float, FloatArray]:
    """Eqs. (17a)-(17b) for an acceleration ``a`` (3,) [m/s^2] the vehicle must fly, kept flyable.

    The specific force ``f = a - g e_z`` is the thrust per unit mass the attitude must point.
    Its vertical part is kept upward, ``-f_z >= f_min`` [m/s^2] (no inverted flight, no free
    fall), and its tilt within ``tan_max`` (``|f_xy| <= tan_max (-f_z)``, the horizontal part
    scaled down). Returns roll, pitch [rad] of that force (17a, 17b with ``g - z'' = -f_z``) and
    the force itself (3,).
    """
    fz = min(a[2] - g, -f_min)
    fx, fy = a[0], a[1]
    hor = math.sqrt(fx * fx + fy * fy)
    lim = tan_max * -fz
    if hor > lim:
        fx, fy = fx * (lim / hor), fy * (lim / hor)
    theta = math.atan2(-fx, -fz)
    phi = math.atan2(fy, math.sqrt(fx * fx + fz * fz))
    return phi, theta, np.array([fx, fy, fz])


@twin
def thrust_acceleration_nb(phi, theta, thrust, m, g, out):  # pragma: no cover - compiled
    """:func:`thrust_acceleration` into ``out`` (3,)."""
    s = thrust / m
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    out[0] = -s * cf * st
    out[1] = s * sf
    out[2] = g - s * cf * ct


@twin
def attitude_for_acceleration_nb(a, g, tan_max, f_min, f):  # pragma: no cover - compiled
    """:func:`attitude_for_acceleration`: the force into ``f`` (3,); returns (phi, theta)."""
    fz = min(a[2] - g, -f_min)
    fx, fy = a[0], a[1]
    hor = math.sqrt(fx * fx + fy * fy)
    lim = tan_max * -fz
    if hor > lim:
        fx, fy = fx * (lim / hor), fy * (lim / hor)
    f[0], f[1], f[2] = fx, fy, fz
    return math.atan2(fy, math.sqrt(fx * fx + fz * fz)), math.atan2(-fx, -fz)
