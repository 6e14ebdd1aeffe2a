"""The envelope inner loop: CHADC's (or the baseline's) feedback through the exact flatness inverse.

The paper's law (44) is linear about hover: it shifts the attitude by ``d_hat_x / g`` for the
mismatched disturbance (eqs. 41-42), adds ``m d_hat_z`` to the thrust and lets the position
feedback act on the pseudo-controls directly. Forty degrees from hover these small-angle
readings are wrong, and nothing bounds the tilt the feedback asks for. The envelope law keeps
every block of the scheme (observer, shift, matched cancellation, the synthesised ``K``) and
maps them through eqs. (17)-(18) instead, as geometric controllers map a desired force:

1. ``a_ref`` is the acceleration the reference pair flies (eq. 6 without disturbance);
   ``a_0 = a_ref - d_hat_xyz`` is what the vehicle must fly to cancel the estimated force.
2. The attitude of ``a_0`` (eq. 17) replaces the plan's attitude: the exact shift.
3. The position and velocity (and integral) columns of ``K``'s roll and pitch rows ask for an
   attitude offset ``-K_att^-1 K_pv x_n``; read through the hover linearisation it is a
   horizontal acceleration ``[-g dtheta, g dphi]``, and the thrust row a vertical one
   ``-K_0 x_n / m``. They are added to ``a_0``.
4. That acceleration's force is kept flyable (upward, tilt within ``max_tilt_deg``); its
   attitude (eq. 17) is the attitude target, and the thrust is the force projected on the
   measured body axis, ``u = -m f . b_3`` (the vehicle does not push where it does not point).
5. The roll and pitch rows act on the attitude error to that target and on the rates, the yaw
   row as before; the matched rotational estimate is cancelled (eq. 44).

At hover, to first order, steps 1-5 are law (44) itself, so the H-infinity certificate of the
synthesis holds there; away from it the maps are exact, so the linearisation error that the
observer must absorb is what the model leaves out, not the model's own small-angle terms.

Beyond ``recovery_tilt_deg`` the vehicle is levelled first: the attitude target is level and
the rate target zero, until it is back inside (flag ``RECOVERY``).

The observer's velocity rows use the same exact map (:func:`observer_mismatch`): what the
hover model of eq. (38) predicts for ``x_e''`` is corrected by what eq. (6) gives for the
measured attitude and the applied thrust.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import SynthesisError
from cadc.flags import FLAG_RECOVERY
from cadc.flat.flatness import (
    attitude_for_acceleration,
    attitude_for_acceleration_nb,
    thrust_acceleration,
    thrust_acceleration_nb,
)
from cadc.indices import DPHI, DPSI, DTHETA, PHI, PSI, THETA

#: columns of a gain row that act on the attitude and the rates (the rest act through them)
ATTITUDE_COLUMNS = (PHI, THETA, PSI, DPHI, DTHETA, DPSI)

#: the envelope law's settings for the twins: tan(max tilt), thrust floor [m/s^2],
#: cos(recovery tilt), thrust floor of the projection [m/s^2]
E_TAN, E_FMIN, E_COS_RECOVERY, E_PROJ_MIN = range(4)
E_SIZE = 4


class EnvelopeGains(NamedTuple):
    """What the envelope law needs besides ``K``: ``S`` (2, 2), the inverse of the roll and
    pitch rows' attitude block; ``pv`` (n,) 1.0 on the columns that act through the attitude
    (position, velocity, integrals), else 0.0; ``e`` (:data:`E_SIZE`,) the settings."""

    S: FloatArray
    pv: FloatArray
    e: FloatArray


def envelope_gains(
    K: FloatArray, max_tilt_deg: float, recovery_tilt_deg: float, thrust_floor: float
) -> EnvelopeGains:
    """The :class:`EnvelopeGains` of a gain ``K`` (4, 12) or (4, 16).

    Parameters
    ----------
    K : (4, n) ndarray — the law's gain; rows thrust, u_phi, u_theta, u_psi
    max_tilt_deg : float — [deg] the largest tilt the law may ask for
    recovery_tilt_deg : float — [deg] beyond this measured tilt the vehicle is levelled first
    thrust_floor : float — [m/s^2] the smallest upward specific force asked for

    Raises
    ------
    SynthesisError — when the attitude block of ``K``'s roll and pitch rows is singular (a
    gain with no attitude feedback cannot be mapped through the attitude).
    """
    K = np.asarray(K, dtype=float)
    block = K[1:3][:, [PHI, THETA]]
    if abs(np.linalg.det(block)) < 1e-9 * max(1.0, float(np.abs(block).max()) ** 2):
        raise SynthesisError(
            f"K: the roll/pitch rows' attitude block {block.tolist()} is singular; the "
            'envelope law needs attitude feedback (use inner.scheme = "linear")'
        )
    pv = np.ones(K.shape[1])
    pv[list(ATTITUDE_COLUMNS)] = 0.0
    e = np.empty(E_SIZE)
    e[E_TAN] = math.tan(math.radians(max_tilt_deg))
    e[E_FMIN] = thrust_floor
    e[E_COS_RECOVERY] = math.cos(math.radians(recovery_tilt_deg))
    e[E_PROJ_MIN] = 0.5 * thrust_floor
    return EnvelopeGains(np.linalg.inv(block), pv, e)


def envelope_feedback(
    x: FloatArray,
    x_ref: FloatArray,
    u_ref: FloatArray,
    xa: FloatArray,
    d_hat: FloatArray,
    K: FloatArray,
    eg: EnvelopeGains,
    m: float,
    g: float,
) -> tuple[FloatArray, int]:
    """The envelope law (steps 1-5 of the module's docstring): ``(u_fb (4,), flags)``.

    Parameters
    ----------
    x : (12,) ndarray — measured state [m, m/s, rad, rad/s]
    x_ref, u_ref : (12,), (4,) ndarray — the reference pair
    xa : (n,) ndarray — the law's feedback vector: the error state (12,) [and the integrals]
    d_hat : (6,) ndarray — disturbance estimate [m/s^2, rad/s^2] (zeros without an observer)
    K : (4, n) ndarray — the gain
    eg : EnvelopeGains
    m, g : float — [kg], [m/s^2] the controller's model

    Returns
    -------
    u_fb : (4,) ndarray — added to ``u_ref`` (thrust [N], pseudo-controls [rad/s^2])
    flags : int — ``FLAG_RECOVERY`` while the vehicle is levelled first
    """
    e = eg.e
    a_ref = thrust_acceleration(x_ref[PHI], x_ref[THETA], u_ref[0], m, g)
    a0 = a_ref - d_hat[0:3]
    phi0, theta0, _ = attitude_for_acceleration(a0, g, e[E_TAN], e[E_FMIN])
    xn = np.array(xa, dtype=float)
    xn[PHI] = x[PHI] - phi0
    xn[THETA] = x[THETA] - theta0
    w = K[1:3] @ (eg.pv * xn)
    dphi = -(eg.S[0, 0] * w[0] + eg.S[0, 1] * w[1])
    dtheta = -(eg.S[1, 0] * w[0] + eg.S[1, 1] * w[1])
    v0 = float(K[0] @ xn)
    a_des = a0 + np.array([-g * dtheta, g * dphi, -v0 / m])
    phid, thetad, f = attitude_for_acceleration(a_des, g, e[E_TAN], e[E_FMIN])
    flags = 0
    cf, sf, ct, st = math.cos(x[PHI]), math.sin(x[PHI]), math.cos(x[THETA]), math.sin(x[THETA])
    if cf * ct < e[E_COS_RECOVERY]:  # level first: level target, no rotation
        flags = FLAG_RECOVERY
        phid, thetad = 0.0, 0.0
        f = np.array([0.0, 0.0, min(a0[2] - g, -e[E_FMIN])])
        xn[DPHI], xn[DTHETA] = x[DPHI], x[DTHETA]
    thrust = max(-m * (f[0] * cf * st - f[1] * sf + f[2] * cf * ct), m * e[E_PROJ_MIN])
    xn[PHI] = x[PHI] - phid
    xn[THETA] = x[THETA] - thetad
    att = np.zeros_like(xn)
    att[list(ATTITUDE_COLUMNS)] = xn[list(ATTITUDE_COLUMNS)]
    u_fb = np.empty(4)
    u_fb[0] = thrust - u_ref[0]
    u_fb[1] = float(K[1] @ att) - d_hat[3]
    u_fb[2] = float(K[2] @ att) - d_hat[4]
    u_fb[3] = float(K[3] @ xn) - d_hat[5]
    return u_fb, flags


def observer_mismatch(
    x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, thrust: float, m: float, g: float
) -> FloatArray:
    """What eq. (6) gives for ``x_e''`` minus what the hover model of eq. (38) predicts (3,).

    ``a(phi, theta, u_applied) - a_ref - [-g theta_e, g phi_e, -(u - u_ref) / m]`` [m/s^2], with
    ``a`` :func:`~cadc.flat.flatness.thrust_acceleration`: zero to first order at hover; the
    observer's velocity rows add it to their model (:meth:`DisturbanceObserver.step`).
    """
    a = thrust_acceleration(x[PHI], x[THETA], thrust, m, g)
    a_ref = thrust_acceleration(x_ref[PHI], x_ref[THETA], u_ref[0], m, g)
    lin = np.array(
        [
            -g * (x[THETA] - x_ref[THETA]),
            g * (x[PHI] - x_ref[PHI]),
            -(thrust - u_ref[0]) / m,
        ]
    )
    return a - a_ref - lin


# ---------------------------------------------------------------------------------------------
# Compiled twins
# ---------------------------------------------------------------------------------------------


@twin
def envelope_feedback_nb(
    x, x_ref, u_ref, xa, n, d_hat, K, S, pv, e, m, g, u_fb, xn, work
):  # pragma: no cover
    """:func:`envelope_feedback` into ``u_fb`` (4,); returns the flags.

    ``n`` is the length of ``xa`` (12 or 16); ``xn`` (16,) and ``work`` (12,) are work arrays.
    """
    thrust_acceleration_nb(x_ref[PHI], x_ref[THETA], u_ref[0], m, g, work[0:3])
    for i in range(3):
        work[i] -= d_hat[i]  # a0
    phi0, theta0 = attitude_for_acceleration_nb(work[0:3], g, e[E_TAN], e[E_FMIN], work[3:6])
    for j in range(n):
        xn[j] = xa[j]
    xn[PHI] = x[PHI] - phi0
    xn[THETA] = x[THETA] - theta0
    w0 = 0.0
    w1 = 0.0
    v0 = 0.0
    for j in range(n):
        w0 += K[1, j] * (pv[j] * xn[j])
        w1 += K[2, j] * (pv[j] * xn[j])
        v0 += K[0, j] * xn[j]
    dphi = -(S[0, 0] * w0 + S[0, 1] * w1)
    dtheta = -(S[1, 0] * w0 + S[1, 1] * w1)
    work[6] = work[0] + -g * dtheta
    work[7] = work[1] + g * dphi
    work[8] = work[2] + -v0 / m
    phid, thetad = attitude_for_acceleration_nb(work[6:9], g, e[E_TAN], e[E_FMIN], work[9:12])
    flags = 0
    cf, sf, ct, st = math.cos(x[PHI]), math.sin(x[PHI]), math.cos(x[THETA]), math.sin(x[THETA])
    if cf * ct < e[E_COS_RECOVERY]:
        flags = FLAG_RECOVERY
        phid, thetad = 0.0, 0.0
        work[9], work[10], work[11] = 0.0, 0.0, min(work[2] - g, -e[E_FMIN])
        xn[DPHI], xn[DTHETA] = x[DPHI], x[DTHETA]
    thrust = -m * (work[9] * cf * st - work[10] * sf + work[11] * cf * ct)
    if thrust < m * e[E_PROJ_MIN]:
        thrust = m * e[E_PROJ_MIN]
    xn[PHI] = x[PHI] - phid
    xn[THETA] = x[THETA] - thetad
    u1 = 0.0
    u2 = 0.0
    u3 = 0.0
    for j in range(n):
        a = 0.0 if pv[j] == 1.0 else xn[j]
        u1 += K[1, j] * a
        u2 += K[2, j] * a
        u3 += K[3, j] * xn[j]
    u_fb[0] = thrust - u_ref[0]
    u_fb[1] = u1 - d_hat[3]
    u_fb[2] = u2 - d_hat[4]
    u_fb[3] = u3 - d_hat[5]
    return flags


@twin
def observer_mismatch_nb(x, x_ref, u_ref, thrust, m, g, out, tmp):  # pragma: no cover - compiled
    """:func:`observer_mismatch` into ``out`` (3,); ``tmp`` (3,) work."""
    thrust_acceleration_nb(x[PHI], x[THETA], thrust, m, g, out)
    thrust_acceleration_nb(x_ref[PHI], x_ref[THETA], u_ref[0], m, g, tmp)
    out[0] = out[0] - tmp[0] - -g * (x[THETA] - x_ref[THETA])
    out[1] = out[1] - tmp[1] - g * (x[PHI] - x_ref[PHI])
    out[2] = out[2] - tmp[2] - -(thrust - u_ref[0]) / m
