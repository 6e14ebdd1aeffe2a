"""The geometric SE(3) tracking controller of Lee, Leok & McClamroch (2010), in cadc's world.

The community's baseline for quadrotor tracking ("Geometric tracking control of a quadrotor UAV
on SE(3)", CDC 2010), written for cadc's conventions: NED (z down), body FRD, thrust ``u``
along the body's ``-z`` axis, ``R = Ry(theta) Rx(phi) Rz(psi)`` (:mod:`cadc.models.rotation`).
With ``e3 = [0, 0, 1]``, the position and velocity errors ``e_x = p - p_ref``,
``e_v = v - v_ref`` and the gains of :class:`cadc.settings.Se3Settings` (normalised by the mass
and the inertia, as RotorPy's ``SE3Control``):

- desired force ``F = m (-kp e_x - kv e_v + a_ref - g e3)``: the force the rotors must give,
  ``-u R e3 = F``; thrust ``u = -F . R e3`` (Lee's ``f = -F . R e3`` with NED signs);
- commanded thrust axis ``b3c = -F / |F|``, and the commanded attitude
  ``R_c = R(phi_c, theta_c, psi_ref)`` with ``b3c = R_c e3 = [sin theta_c cos phi_c,
  -sin phi_c, cos theta_c cos phi_c]``. Lee's ``b1c`` projects a heading direction onto the
  plane normal to ``b3c``; cadc's yaw ``psi`` is a rotation about the body axis itself
  (``R e3`` does not depend on it), so ``R_c`` keeps the plan's ``psi_ref`` and equals the
  plan's attitude exactly when the errors vanish;
- attitude and rate errors ``e_R = (R_c^T R - R^T R_c)^v / 2``, ``e_Omega = Omega - R^T R_c
  Omega_c``, torque ``M = J (-kR e_R - kOmega e_Omega) + Omega x J Omega
  - J (Omega^ R^T R_c Omega_c - R^T R_c Omega_c_dot)``.

The feed-forward ``a_ref``, ``Omega_c``, ``Omega_c_dot`` is exact: it is the plan's flat maps
(eqs. 17-18), read off the reference pair the inner loop receives: ``a_ref = g e3 - (u_ref /
m) R_ref e3``, ``Omega_c = Psi(eta_ref) eta_dot_ref`` and ``Omega_c_dot = Psi(eta_ref)
u_bar_ref + Psi_dot eta_dot_ref`` (``u_bar_ref = eta_ddot_ref`` carries the plan's jerk and
snap). Like RotorPy and most implementations it omits the derivative of the feedback terms in
``b3c`` from ``Omega_c`` (Lee's ``Omega_c`` differentiates ``R_c``, which needs the
acceleration error).

The thrust and torques become cadc's pseudo-controls ``[u, u_phi, u_theta, u_psi]`` (eq. 5)
through :func:`cadc.models.actuators.wrench_to_pseudo`, the exact inverse of Remark 1's chain,
so the SE(3) command passes through the same actuator chain as CHADC's and the baseline's
(:class:`~cadc.inner.control.ActuatedController`): the same rotor limits, saturation flags and
rejected measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flags import StepFlag
from cadc.indices import ATT, DPHI, DPSI, DTHETA, PHI, POS, PSI, RATE, THETA, VEL, X, Y, Z
from cadc.inner.control import ActuatedController, InnerOutput
from cadc.models.actuators import wrench_to_pseudo, wrench_to_pseudo_nb
from cadc.models.rotation import euler_rate_matrix, euler_rate_matrix_dot, rotation_matrix
from cadc.params import P_GRAVITY, P_JX, P_JY, P_JZ, P_MASS, QuadrotorParams
from cadc.settings import Se3Settings

#: below this fraction of the hover force the thrust axis has no direction: hold the body's
_MIN_FORCE_FRACTION = 1e-6


@dataclass(frozen=True, slots=True)
class Se3Gains:
    """The SE(3) controller's gains, (3,) each, normalised (see :class:`Se3Settings`).

    ``kp`` [1/s^2], ``kv`` [1/s] per unit mass (NED axes); ``kR`` [1/s^2], ``kOmega`` [1/s]
    per unit inertia (body FRD axes).
    """

    kp: FloatArray
    kv: FloatArray
    kR: FloatArray
    kOmega: FloatArray

    @classmethod
    def from_settings(cls, s: Se3Settings) -> Se3Gains:
        return cls(*(np.array(v, dtype=float) for v in (s.kp, s.kv, s.kR, s.kOmega)))

    @property
    def matrix(self) -> FloatArray:
        """(4, 3) rows kp, kv, kR, kOmega: the compiled law's gain array."""
        return np.vstack([self.kp, self.kv, self.kR, self.kOmega])


def _hat(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def se3_wrench(
    x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, gains: Se3Gains, params: QuadrotorParams
) -> FloatArray:
    """Lee et al.'s thrust and body torques ``[u, M]`` (4,) [N, N m] (module docstring).

    Parameters
    ----------
    x : (12,) ndarray — measured state (eq. 6 layout)
    x_ref, u_ref : (12,), (4,) ndarray — the reference pair of the plan's flat maps
    gains : Se3Gains
    params : QuadrotorParams — the controller's model (m, g, J)
    """
    m, g, J = params.mass, params.gravity, params.J
    e3 = np.array([0.0, 0.0, 1.0])
    R = rotation_matrix(x[ATT])
    Psi = euler_rate_matrix(x[ATT])
    omega = Psi @ x[RATE]
    eta_r, eta_dot_r = x_ref[ATT], x_ref[RATE]
    R_r = rotation_matrix(eta_r)
    a_ref = g * e3 - (u_ref[0] / m) * (R_r @ e3)
    F = m * (-gains.kp * (x[POS] - x_ref[POS]) - gains.kv * (x[VEL] - x_ref[VEL]) + a_ref - g * e3)
    b3 = R @ e3
    thrust = -float(F @ b3)
    n = float(np.linalg.norm(F))
    b3c = -F / n if n > _MIN_FORCE_FRACTION * m * g else b3
    phi_c = math.asin(min(max(-b3c[1], -1.0), 1.0))
    theta_c = math.atan2(b3c[0], b3c[2])
    R_c = rotation_matrix(np.array([phi_c, theta_c, x_ref[PSI]]))
    Psi_r = euler_rate_matrix(eta_r)
    omega_c = Psi_r @ eta_dot_r
    omega_c_dot = Psi_r @ u_ref[1:4] + euler_rate_matrix_dot(eta_r, eta_dot_r) @ eta_dot_r
    Q = R.T @ R_c
    E = 0.5 * (R_c.T @ R - R.T @ R_c)
    e_R = np.array([E[2, 1], E[0, 2], E[1, 0]])
    e_omega = omega - Q @ omega_c
    M = (
        J @ (-gains.kR * e_R - gains.kOmega * e_omega)
        + np.cross(omega, J @ omega)
        - J @ (_hat(omega) @ Q @ omega_c - Q @ omega_c_dot)
    )
    return np.array([thrust, M[0], M[1], M[2]])


def se3_feedback(
    x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, gains: Se3Gains, params: QuadrotorParams
) -> FloatArray:
    """The SE(3) command as cadc's feedback ``u_fb = u_se3 - u_ref`` (4,) [N, rad/s^2]: the
    wrench of :func:`se3_wrench` turned into pseudo-controls by the inverse of Remark 1."""
    return wrench_to_pseudo(x, se3_wrench(x, x_ref, u_ref, gains, params), params) - u_ref


def se3_hover_gain(gains: Se3Gains, params: QuadrotorParams) -> FloatArray:
    """(4, 12) the SE(3) law linearised at hover (level, yaw 0): ``u_fb ~ K x_e``.

    In the units of CHADC's ``K`` (thrust [N] and pseudo-controls [rad/s^2] per state error),
    so the largest ``|K|`` entry is the SE(3) controller's gain budget read from its
    linearisation at hover. At hover ``u ~ m g + m (kp_z e_z + kv_z e_vz)``, the commanded tilt
    is ``theta_c ~ (kp_x e_x + kv_x e_vx) / g``, ``phi_c ~ -(kp_y e_y + kv_y e_vy) / g`` and
    ``u_bar ~ -kR (eta - eta_c) - kOmega eta_dot``. ``tests/test_se3.py`` checks it against
    central differences of :func:`se3_feedback`.
    """
    m, g = params.mass, params.gravity
    kp, kv, kR, kW = gains.kp, gains.kv, gains.kR, gains.kOmega
    K = np.zeros((4, 12))
    K[0, Z], K[0, Z + 3] = m * kp[2], m * kv[2]
    K[1, PHI], K[1, DPHI] = -kR[0], -kW[0]
    K[1, Y], K[1, Y + 3] = -kR[0] * kp[1] / g, -kR[0] * kv[1] / g
    K[2, THETA], K[2, DTHETA] = -kR[1], -kW[1]
    K[2, X], K[2, X + 3] = kR[1] * kp[0] / g, kR[1] * kv[0] / g
    K[3, PSI], K[3, DPSI] = -kR[2], -kW[2]
    return K


class Se3Controller(ActuatedController):
    """Lee, Leok & McClamroch's SE(3) controller behind cadc's inner-loop interface.

    Stateless: no observer (``d_hat`` is NaN) and no integral. The command goes through the
    same actuator chain as CHADC's (rotor limits, saturation and rejection flags).

    Parameters
    ----------
    gains : Se3Gains
    params : QuadrotorParams — the controller's model
    dt : float — [s] inner-loop step (unused: the law has no state)
    prioritised : bool — the envelope scheme's attitude-first rotor allocation
        (:func:`cadc.models.actuators.prioritised_rotors`) instead of plain clipping
    """

    def __init__(
        self, gains: Se3Gains, params: QuadrotorParams, dt: float, prioritised: bool = False
    ) -> None:
        super().__init__(params)
        self.prioritised = prioritised
        G = gains.matrix
        if G.shape != (4, 3) or not np.all(np.isfinite(G)) or np.any(G <= 0.0):
            raise ConfigError(f"inner.se3: gains must be positive and finite, got {G.tolist()}")
        self.gains = gains
        self.dt = dt
        self._nan6 = np.full(6, np.nan)

    def reset(self, x: FloatArray, x_ref: FloatArray) -> None:
        """Nothing to reset: the law has no state."""

    def step(self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> InnerOutput:
        """One step: the SE(3) command from the measurement (12,) and the reference pair."""
        if not np.all(np.isfinite(x)):
            u_cmd, u_app, r_cmd, r_app, flags = self._actuate(
                x, u_ref.copy(), int(StepFlag.MEASUREMENT_REJECTED)
            )
            return InnerOutput(u_cmd, u_app, r_cmd, r_app, self._nan6.copy(), flags)
        u_fb = se3_feedback(x, x_ref, u_ref, self.gains, self.params)
        u_cmd, u_app, r_cmd, r_app, flags = self._actuate(x, u_ref + u_fb, 0)
        return InnerOutput(u_cmd, u_app, r_cmd, r_app, self._nan6.copy(), flags)

    @property
    def hover_gain(self) -> FloatArray:
        """(4, 12) :func:`se3_hover_gain` of this controller."""
        return se3_hover_gain(self.gains, self.params)


# ---------------------------------------------------------------------------------------------
# Compiled twin
# ---------------------------------------------------------------------------------------------


@twin
def _rotation9_nb(phi, theta, psi, w, o):  # pragma: no cover - compiled
    """:func:`rotation_matrix` row-major into ``w[o:o+9]``."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    ss, cs = math.sin(psi), math.cos(psi)
    w[o + 0], w[o + 1], w[o + 2] = ct * cs + st * sf * ss, -ct * ss + sf * st * cs, st * cf
    w[o + 3], w[o + 4], w[o + 5] = cf * ss, cf * cs, -sf
    w[o + 6], w[o + 7], w[o + 8] = -st * cs + sf * ct * ss, st * ss + sf * ct * cs, ct * cf


@twin
def se3_feedback_nb(x, x_ref, u_ref, G, cp, u_fb, work):  # pragma: no cover - compiled
    """:func:`se3_feedback` into ``u_fb`` (4,): ``G`` (4, 3) rows kp, kv, kR, kOmega
    (:attr:`Se3Gains.matrix`), ``cp`` the packed model; ``work`` (>= 48,)."""
    m, g = cp[P_MASS], cp[P_GRAVITY]
    jx, jy, jz = cp[P_JX], cp[P_JY], cp[P_JZ]
    _rotation9_nb(x[PHI], x[THETA], x[PSI], work, 0)  # R
    _rotation9_nb(x_ref[PHI], x_ref[THETA], x_ref[PSI], work, 9)  # R_ref
    tr = u_ref[0] / m
    f0 = m * (-G[0, 0] * (x[0] - x_ref[0]) - G[1, 0] * (x[3] - x_ref[3]) - tr * work[11])
    f1 = m * (-G[0, 1] * (x[1] - x_ref[1]) - G[1, 1] * (x[4] - x_ref[4]) - tr * work[14])
    f2 = m * (-G[0, 2] * (x[2] - x_ref[2]) - G[1, 2] * (x[5] - x_ref[5]) + (g - tr * work[17]) - g)
    b0, b1, b2 = work[2], work[5], work[8]
    thrust = -(f0 * b0 + f1 * b1 + f2 * b2)
    n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if n > _MIN_FORCE_FRACTION * m * g:
        c0, c1, c2 = -f0 / n, -f1 / n, -f2 / n
    else:
        c0, c1, c2 = b0, b1, b2
    phi_c = math.asin(min(max(-c1, -1.0), 1.0))
    theta_c = math.atan2(c0, c2)
    _rotation9_nb(phi_c, theta_c, x_ref[PSI], work, 18)  # R_c
    # body rates of the vehicle and of the reference, the reference's angular acceleration
    phi, psi = x[PHI], x[PSI]
    cf, cs, ss = math.cos(phi), math.cos(psi), math.sin(psi)
    sf = math.sin(phi)
    p = cs * x[DPHI] + cf * ss * x[DTHETA]
    q = -ss * x[DPHI] + cf * cs * x[DTHETA]
    r = -sf * x[DTHETA] + x[DPSI]
    phr, psr = x_ref[PHI], x_ref[PSI]
    cfr, sfr, csr, ssr = math.cos(phr), math.sin(phr), math.cos(psr), math.sin(psr)
    dfr, dtr, dsr = x_ref[DPHI], x_ref[DTHETA], x_ref[DPSI]
    wc0 = csr * dfr + cfr * ssr * dtr
    wc1 = -ssr * dfr + cfr * csr * dtr
    wc2 = -sfr * dtr + dsr
    a0 = csr * u_ref[1] + cfr * ssr * u_ref[2]
    a1 = -ssr * u_ref[1] + cfr * csr * u_ref[2]
    a2 = -sfr * u_ref[2] + u_ref[3]
    a0 += -ssr * dsr * dfr + (-sfr * ssr * dfr + cfr * csr * dsr) * dtr
    a1 += -csr * dsr * dfr + (-sfr * csr * dfr - cfr * ssr * dsr) * dtr
    a2 += -cfr * dfr * dtr
    # Q = R^T R_c into work[27:36]
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += work[3 * k + i] * work[18 + 3 * k + j]
            work[27 + 3 * i + j] = acc
    e0 = 0.5 * (work[27 + 5] - work[27 + 7])
    e1 = 0.5 * (work[27 + 6] - work[27 + 2])
    e2 = 0.5 * (work[27 + 1] - work[27 + 3])
    qw0 = work[27] * wc0 + work[28] * wc1 + work[29] * wc2
    qw1 = work[30] * wc0 + work[31] * wc1 + work[32] * wc2
    qw2 = work[33] * wc0 + work[34] * wc1 + work[35] * wc2
    qa0 = work[27] * a0 + work[28] * a1 + work[29] * a2
    qa1 = work[30] * a0 + work[31] * a1 + work[32] * a2
    qa2 = work[33] * a0 + work[34] * a1 + work[35] * a2
    v0 = -G[2, 0] * e0 - G[3, 0] * (p - qw0)
    v1 = -G[2, 1] * e1 - G[3, 1] * (q - qw1)
    v2 = -G[2, 2] * e2 - G[3, 2] * (r - qw2)
    # Omega^ Q Omega_c
    h0 = q * qw2 - r * qw1
    h1 = r * qw0 - p * qw2
    h2 = p * qw1 - q * qw0
    w = work[36:40]
    w[0] = thrust
    w[1] = jx * v0 + (q * jz * r - r * jy * q) - jx * (h0 - qa0)
    w[2] = jy * v1 + (r * jx * p - p * jz * r) - jy * (h1 - qa1)
    w[3] = jz * v2 + (p * jy * q - q * jx * p) - jz * (h2 - qa2)
    wrench_to_pseudo_nb(x, w, cp, u_fb, work[40:43])
    for i in range(4):
        u_fb[i] -= u_ref[i]
