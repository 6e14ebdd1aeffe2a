"""The actuator chain of Remark 1: pseudo-controls -> body torques -> rotor speeds, with limits.

``M_0 = J (Psi u_bar + Psi_dot eta_dot) + Omega x J Omega`` (docs/guide/conventions.md) turns the
pseudo-controls
``u_bar = [u_phi, u_theta, u_psi]`` of eq. (5) into real torques; the mixing matrix after eq. (2)
turns thrust and torques into squared rotor speeds, which are clipped to ``[0, omega_max^2]``.
What was commanded and what the rotors deliver are both reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.indices import PHI, PSI, THRUST, U_PHI, U_PSI, U_THETA
from cadc.models.rotation import (
    body_rates_nb,
    body_rates_to_euler_rates_nb,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rate_matrix_dot_times_nb,
)
from cadc.params import P_JX, P_JY, P_JZ, P_MIX, P_MIXINV, P_WMAX2, QuadrotorParams


def pseudo_to_wrench(x: FloatArray, u: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Remark 1, exact form: ``[u, u_phi, u_theta, u_psi]`` -> ``[u, u_p, u_q, u_r]``.

    Parameters
    ----------
    x : (12,) ndarray — state of eq. (6) (uses eta and eta_dot)
    u : (4,) ndarray — thrust [N] and pseudo-controls [rad/s^2]
    """
    eta, eta_dot = x[6:9], x[9:12]
    Psi = euler_rate_matrix(eta)
    omega = Psi @ eta_dot
    J = params.J
    wrench = np.empty(4)
    wrench[0] = u[0]
    wrench[1:4] = J @ (Psi @ u[1:4] + euler_rate_matrix_dot(eta, eta_dot) @ eta_dot) + np.cross(
        omega, J @ omega
    )
    return wrench


def wrench_to_pseudo(x: FloatArray, wrench: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Inverse of :func:`pseudo_to_wrench`: thrust and body torques -> pseudo-controls."""
    eta, eta_dot = x[6:9], x[9:12]
    Psi = euler_rate_matrix(eta)
    omega = Psi @ eta_dot
    J = params.J
    inner = np.linalg.solve(J, wrench[1:4] - np.cross(omega, J @ omega))
    u = np.empty(4)
    u[0] = wrench[0]
    u[1:4] = np.linalg.solve(Psi, inner - euler_rate_matrix_dot(eta, eta_dot) @ eta_dot)
    return u


def rotor_speeds_squared(wrench: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Squared rotor speeds (4,) [rad^2/s^2] that produce ``wrench`` (no limits applied)."""
    return params.mixing_inverse @ wrench


def wrench_from_rotors(rotor_sq: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Thrust and body torques (4,) from squared rotor speeds (4,) — the mixing of eq. (2)."""
    return params.mixing @ rotor_sq


@dataclass(frozen=True, slots=True)
class ActuatorOutput:
    """What the actuator chain was asked for and what the rotors deliver.

    All arrays are (4,): pseudo-inputs [N, rad/s^2], wrenches [N, N m], rotor speeds^2.
    """

    u_commanded: FloatArray
    u_applied: FloatArray
    wrench_commanded: FloatArray
    wrench_applied: FloatArray
    rotor_sq_commanded: FloatArray
    rotor_sq_applied: FloatArray
    saturated: bool


def prioritised_rotors(wrench: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Squared rotor speeds (4,) within ``[0, omega_max^2]`` that keep attitude authority first.

    The roll and pitch torques are kept whole if the rotors' range can hold them (else scaled
    down together until it does), then as much of the yaw torque as still fits, then the
    collective thrust is moved (down or up) into what is left. Where ``wrench`` (4,) [N, N m]
    needs no limit, this is :func:`rotor_speeds_squared` itself. The mixing after eq. (2) gives
    every rotor the same share of the thrust (``1 / (4 rho)``) and none of a torque from an
    equal change of all four, so a collective change moves no torque.
    """
    w_max = params.max_rotor_speed**2
    Minv = params.mixing_inverse
    rp = Minv[:, 1] * wrench[1] + Minv[:, 2] * wrench[2]
    yaw = Minv[:, 3] * wrench[3]
    e = Minv[0, 0]
    spread = float(rp.max() - rp.min())
    if spread > w_max:
        rp = rp * (w_max / spread)
    s = 1.0
    for i in range(4):
        for j in range(4):
            db = yaw[i] - yaw[j]
            if db > 1e-9:  # [rad^2/s^2]: yaw moves this pair apart
                s = min(s, max((w_max - (rp[i] - rp[j])) / db, 0.0))
    torque = rp + s * yaw
    c = wrench[0] * e
    c = min(max(c, -float(torque.min())), w_max - float(torque.max()))
    return np.clip(c + torque, 0.0, w_max)


def actuate(
    x: FloatArray, u: FloatArray, params: QuadrotorParams, prioritised: bool = False
) -> ActuatorOutput:
    """Run the full chain: pseudo-controls -> torques -> rotor speeds -> limits -> what is applied.

    Parameters
    ----------
    x : (12,) ndarray — measured state of eq. (6)
    u : (4,) ndarray — commanded thrust and pseudo-controls
    prioritised : bool — limit the rotors by :func:`prioritised_rotors` (attitude first)
        instead of clipping each rotor on its own
    """
    wrench_cmd = pseudo_to_wrench(x, u, params)
    rotor_cmd = rotor_speeds_squared(wrench_cmd, params)
    rotor_applied = np.clip(rotor_cmd, 0.0, params.max_rotor_speed**2)
    if prioritised and np.any(rotor_applied != rotor_cmd):
        rotor_applied = prioritised_rotors(wrench_cmd, params)
    saturated = bool(np.any(rotor_applied != rotor_cmd))
    if saturated:
        wrench_applied = wrench_from_rotors(rotor_applied, params)
        u_applied = wrench_to_pseudo(x, wrench_applied, params)
    else:
        wrench_applied = wrench_cmd
        u_applied = np.asarray(u, dtype=float).copy()
    return ActuatorOutput(
        u_commanded=np.asarray(u, dtype=float).copy(),
        u_applied=u_applied,
        wrench_commanded=wrench_cmd,
        wrench_applied=wrench_applied,
        rotor_sq_commanded=rotor_cmd,
        rotor_sq_applied=rotor_applied,
        saturated=saturated,
    )


# ---------------------------------------------------------------------------------------------
# Compiled twins; ``pp`` is :attr:`QuadrotorParams.packed`, ``tmp`` a (3,) work array
# ---------------------------------------------------------------------------------------------


@twin
def pseudo_to_wrench_nb(x, u, pp, w, tmp):  # pragma: no cover - compiled
    """:func:`pseudo_to_wrench` into ``w`` (4,)."""
    jx, jy, jz = pp[P_JX], pp[P_JY], pp[P_JZ]
    phi, psi = x[PHI], x[PSI]
    cf, sf, cs, ss = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
    body_rates_nb(x, tmp)
    p, q, r = tmp[0], tmp[1], tmp[2]
    euler_rate_matrix_dot_times_nb(x, tmp)
    a0 = cs * u[U_PHI] + cf * ss * u[U_THETA] + tmp[0]
    a1 = -ss * u[U_PHI] + cf * cs * u[U_THETA] + tmp[1]
    a2 = -sf * u[U_THETA] + u[U_PSI] + tmp[2]
    w[0] = u[THRUST]
    w[1] = jx * a0 + (q * jz * r - r * jy * q)
    w[2] = jy * a1 + (r * jx * p - p * jz * r)
    w[3] = jz * a2 + (p * jy * q - q * jx * p)


@twin
def wrench_to_pseudo_nb(x, w, pp, u, tmp):  # pragma: no cover - compiled
    """:func:`wrench_to_pseudo` into ``u`` (4,)."""
    jx, jy, jz = pp[P_JX], pp[P_JY], pp[P_JZ]
    body_rates_nb(x, tmp)
    p, q, r = tmp[0], tmp[1], tmp[2]
    i0 = (w[1] - (q * jz * r - r * jy * q)) / jx
    i1 = (w[2] - (r * jx * p - p * jz * r)) / jy
    i2 = (w[3] - (p * jy * q - q * jx * p)) / jz
    euler_rate_matrix_dot_times_nb(x, tmp)
    body_rates_to_euler_rates_nb(x[PHI], x[PSI], i0 - tmp[0], i1 - tmp[1], i2 - tmp[2], tmp)
    u[THRUST] = w[0]
    u[U_PHI], u[U_THETA], u[U_PSI] = tmp[0], tmp[1], tmp[2]


@twin
def _mix_nb(pp, offset, v, out):  # pragma: no cover - compiled
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += pp[offset + 4 * i + j] * v[j]
        out[i] = acc


@twin
def rotor_speeds_squared_nb(w, pp, out):  # pragma: no cover - compiled
    """:func:`rotor_speeds_squared` into ``out`` (4,)."""
    _mix_nb(pp, P_MIXINV, w, out)


@twin
def wrench_from_rotors_nb(rotor_sq, pp, out):  # pragma: no cover - compiled
    """:func:`wrench_from_rotors` into ``out`` (4,)."""
    _mix_nb(pp, P_MIX, rotor_sq, out)


@twin
def prioritised_rotors_nb(w, pp, out):  # pragma: no cover - compiled
    """:func:`prioritised_rotors` into ``out`` (4,) (``out`` must not alias ``w``)."""
    w_max = pp[P_WMAX2]
    m0 = P_MIXINV
    lo = math.inf
    hi = -math.inf
    for i in range(4):
        out[i] = pp[m0 + 4 * i + 1] * w[1] + pp[m0 + 4 * i + 2] * w[2]
        lo = min(lo, out[i])
        hi = max(hi, out[i])
    spread = hi - lo
    if spread > w_max:
        for i in range(4):
            out[i] = out[i] * (w_max / spread)
    s = 1.0
    for i in range(4):
        for j in range(4):
            db = pp[m0 + 4 * i + 3] * w[3] - pp[m0 + 4 * j + 3] * w[3]
            if db > 1e-9:  # [rad^2/s^2]: yaw moves this pair apart
                s = min(s, max((w_max - (out[i] - out[j])) / db, 0.0))
    lo = math.inf
    hi = -math.inf
    for i in range(4):
        out[i] = out[i] + s * (pp[m0 + 4 * i + 3] * w[3])
        lo = min(lo, out[i])
        hi = max(hi, out[i])
    c = w[0] * pp[m0]
    c = min(max(c, -lo), w_max - hi)
    for i in range(4):
        out[i] = min(max(c + out[i], 0.0), w_max)


@twin
def actuate_nb(
    x, u, pp, u_applied, rotor_cmd, rotor_applied, w, w_app, tmp, prioritised=False
):  # pragma: no cover
    """:func:`actuate`: fills the (4,) outputs; returns whether a rotor saturated.

    ``w``, ``w_app`` (4,) and ``tmp`` (3,) are work arrays (the wrenches commanded and applied).
    """
    pseudo_to_wrench_nb(x, u, pp, w, tmp)
    rotor_speeds_squared_nb(w, pp, rotor_cmd)
    saturated = False
    for i in range(4):
        v = rotor_cmd[i]
        if v < 0.0:
            v = 0.0
            saturated = True
        elif v > pp[P_WMAX2]:
            v = pp[P_WMAX2]
            saturated = True
        rotor_applied[i] = v
    if saturated and prioritised:
        prioritised_rotors_nb(w, pp, rotor_applied)
    if saturated:
        wrench_from_rotors_nb(rotor_applied, pp, w_app)
        wrench_to_pseudo_nb(x, w_app, pp, u_applied, tmp)
    else:
        for i in range(4):
            u_applied[i] = u[i]
    return saturated
