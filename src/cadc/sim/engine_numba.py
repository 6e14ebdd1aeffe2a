"""The compiled engine: the inner steps between two re-plans in one numba kernel.

The per-step path (plan evaluation, flatness maps, observer, control law, actuator chain, RK4
of the plant, logging) is the same mathematics as the Python blocks of cadc written out in
scalars, with no allocation in the loop. ``tests/test_engines.py`` holds the two engines to the
same trajectory. The MPC itself stays in Python (DAQP is called once per re-plan).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from cadc._typing import FloatArray
from cadc.flat.plan import plan_eval
from cadc.inner.control import CompositeController, InnerController, IntegralHinfController
from cadc.outer.mpc import FlatnessMPC
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.sim.result import SimStatus, StepLog

_jit = numba.njit(cache=True, fastmath=False, nogil=True)

# parameter vector layout: m, g, Jx, Jy, Jz, wmax^2, mixing (16), mixing_inverse (16)
_M, _G, _JX, _JY, _JZ, _WMAX2, _MIX, _MIXINV = 0, 1, 2, 3, 4, 5, 6, 22
STATUS_RUNNING, STATUS_DIVERGED, STATUS_NON_FINITE = 0, 1, 2
FLAG_MEAS, FLAG_SAT, FLAG_CMD, FLAG_SINGULAR = 2, 4, 8, 16
CTRL_CHADC, CTRL_CHADC_NO_OBSERVER, CTRL_INTEGRAL = 0, 1, 2


def pack_params(p: QuadrotorParams) -> FloatArray:
    """Flat parameter vector for the kernel."""
    out = np.empty(38)
    out[_M], out[_G] = p.mass, p.gravity
    out[_JX : _JZ + 1] = p.inertia
    out[_WMAX2] = p.max_rotor_speed**2
    out[_MIX : _MIX + 16] = p.mixing.ravel()
    out[_MIXINV : _MIXINV + 16] = p.mixing_inverse.ravel()
    return out


@_jit
def flat_map(sig, m, g, x, u):
    """Eqs. (17)-(18) as in cadc.flat.flatness.flat_to_state_input; returns False when singular."""
    ax, jx, sx = sig[0, 2], sig[0, 3], sig[0, 4]
    ay, jy, sy = sig[1, 2], sig[1, 3], sig[1, 4]
    az, jz, sz = sig[2, 2], sig[2, 3], sig[2, 4]
    f, fd, fdd = g - az, -jz, -sz
    h2 = ax * ax + f * f
    if h2 < 1e-6:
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


@_jit
def _psi_inv(phi, psi, v0, v1, v2, out):
    """out = Psi(eta)^-1 v (eq. 3)."""
    cs, ss = math.cos(psi), math.sin(psi)
    out[0] = cs * v0 - ss * v1
    out[1] = (ss * v0 + cs * v1) / math.cos(phi)
    out[2] = v2 + math.sin(phi) * out[1]


@_jit
def _omega(x, out):
    """Body rates Omega = Psi(eta) eta_dot."""
    phi, psi = x[6], x[8]
    cf, sf, cs, ss = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
    out[0] = cs * x[9] + cf * ss * x[10]
    out[1] = -ss * x[9] + cf * cs * x[10]
    out[2] = -sf * x[10] + x[11]


@_jit
def _psi_dot_eta_dot(x, out):
    """Psi_dot(eta, eta_dot) @ eta_dot."""
    phi, psi = x[6], x[8]
    dphi, dth, dpsi = x[9], x[10], x[11]
    cf, sf, cs, ss = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
    out[0] = -ss * dpsi * dphi + (-sf * ss * dphi + cf * cs * dpsi) * dth
    out[1] = -cs * dpsi * dphi + (-sf * cs * dphi - cf * ss * dpsi) * dth
    out[2] = -cf * dphi * dth


@_jit
def pseudo_to_wrench(x, u, pp, w, tmp):
    """Remark 1: M0 = J (Psi u_bar + Psi_dot eta_dot) + Omega x J Omega."""
    jx, jy, jz = pp[2], pp[3], pp[4]
    phi, psi = x[6], x[8]
    cf, sf, cs, ss = math.cos(phi), math.sin(phi), math.cos(psi), math.sin(psi)
    _omega(x, tmp)
    p, q, r = tmp[0], tmp[1], tmp[2]
    _psi_dot_eta_dot(x, tmp)
    a0 = cs * u[1] + cf * ss * u[2] + tmp[0]
    a1 = -ss * u[1] + cf * cs * u[2] + tmp[1]
    a2 = -sf * u[2] + u[3] + tmp[2]
    w[0] = u[0]
    w[1] = jx * a0 + (q * jz * r - r * jy * q)
    w[2] = jy * a1 + (r * jx * p - p * jz * r)
    w[3] = jz * a2 + (p * jy * q - q * jx * p)


@_jit
def wrench_to_pseudo(x, w, pp, u, tmp):
    """Inverse of pseudo_to_wrench."""
    jx, jy, jz = pp[2], pp[3], pp[4]
    _omega(x, tmp)
    p, q, r = tmp[0], tmp[1], tmp[2]
    i0 = (w[1] - (q * jz * r - r * jy * q)) / jx
    i1 = (w[2] - (r * jx * p - p * jz * r)) / jy
    i2 = (w[3] - (p * jy * q - q * jx * p)) / jz
    _psi_dot_eta_dot(x, tmp)
    _psi_inv(x[6], x[8], i0 - tmp[0], i1 - tmp[1], i2 - tmp[2], tmp)
    u[0] = w[0]
    u[1], u[2], u[3] = tmp[0], tmp[1], tmp[2]


@_jit
def _mat4(flat, off, v, out):
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += flat[off + 4 * i + j] * v[j]
        out[i] = acc


@_jit
def _rotate(phi, theta, psi, v0, v1, v2, out):
    """out = R_zxy(eta) v, R = Ry Rx Rz (section 2)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    ss, cs = math.sin(psi), math.cos(psi)
    out[0] = (ct * cs + st * sf * ss) * v0 + (-ct * ss + sf * st * cs) * v1 + st * cf * v2
    out[1] = cf * ss * v0 + cf * cs * v1 - sf * v2
    out[2] = (-st * cs + sf * ct * ss) * v0 + (st * ss + sf * ct * cs) * v1 + ct * cf * v2


@_jit
def rigid_deriv(s, w, F, M, pp, out, tmp):
    """Eqs. (1)-(3) as in cadc.models.rigid_body.rigid_body_dynamics."""
    m, g, jx, jy, jz = pp[0], pp[1], pp[2], pp[3], pp[4]
    phi, theta, psi = s[6], s[7], s[8]
    p, q, r = s[9], s[10], s[11]
    out[0], out[1], out[2] = s[3], s[4], s[5]
    _rotate(phi, theta, psi, F[0], F[1], F[2] - w[0], tmp)
    out[3] = tmp[0] / m
    out[4] = tmp[1] / m
    out[5] = tmp[2] / m + g
    _psi_inv(phi, psi, p, q, r, tmp)
    out[6], out[7], out[8] = tmp[0], tmp[1], tmp[2]
    out[9] = (w[1] + M[0] - (q * jz * r - r * jy * q)) / jx
    out[10] = (w[2] + M[1] - (r * jx * p - p * jz * r)) / jy
    out[11] = (w[3] + M[2] - (p * jy * q - q * jx * p)) / jz


@_jit
def nominal_deriv(x, u, d, m, g, out):
    """Eq. (6)."""
    phi, theta = x[6], x[7]
    a = u[0] / m
    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3] = -a * math.cos(phi) * math.sin(theta) + d[0]
    out[4] = a * math.sin(phi) + d[1]
    out[5] = -a * math.cos(phi) * math.cos(theta) + g + d[2]
    out[6], out[7], out[8] = x[9], x[10], x[11]
    out[9] = u[1] + d[3]
    out[10] = u[2] + d[4]
    out[11] = u[3] + d[5]


@_jit
def lumped_d(x, F, M, pp, d, tmp):
    """d = [R F / m, Phi J^-1 M] (cadc.models.rigid_body.lumped_disturbance)."""
    _rotate(x[6], x[7], x[8], F[0], F[1], F[2], tmp)
    d[0], d[1], d[2] = tmp[0] / pp[0], tmp[1] / pp[0], tmp[2] / pp[0]
    _psi_inv(x[6], x[8], M[0] / pp[2], M[1] / pp[3], M[2] / pp[4], tmp)
    d[3], d[4], d[5] = tmp[0], tmp[1], tmp[2]


@_jit
def run_segment(
    k0,
    k1,
    dt,
    rigid,
    s,
    ctrl_kind,
    cp,
    pp,
    K,
    L,
    Phi,
    Gamma,
    xi,
    integ,
    breaks,
    coeffs,
    mpc_flag,
    force,
    torque,
    log_x,
    log_xref,
    log_ucmd,
    log_uapp,
    log_dtrue,
    log_dhat,
    log_acc,
    log_flags,
    diverged_m,
    diverged_tilt,
    last_thrust,
):
    """Run inner steps k0 .. k1-1. Returns (status, steps done, thrust applied last).

    ``s`` is the plant state (rigid body: [p, v, eta, Omega]; nominal: eq. 6), updated in place;
    ``xi`` (observer) and ``integ`` (baseline integrals) likewise. ``cp`` / ``pp``: controller
    model and plant parameters (pack_params).
    """
    sig = np.empty((4, 5))
    x = np.empty(12)
    xr = np.empty(12)
    ur = np.empty(4)
    xe = np.empty(12)
    xn = np.empty(12)
    dh = np.zeros(6)
    ufb = np.empty(4)
    ucmd = np.empty(4)
    uapp = np.empty(4)
    wc = np.empty(4)
    wa = np.empty(4)
    rc = np.empty(4)
    ra = np.empty(4)
    xu = np.empty(16)
    xa = np.empty(16)
    tmp = np.empty(3)
    tmp2 = np.empty(3)
    k1v = np.empty(12)
    k2v = np.empty(12)
    k3v = np.empty(12)
    k4v = np.empty(12)
    st = np.empty(12)
    dn = np.empty(12)
    dtrue = np.empty(6)
    dpl = np.empty(6)
    upl = np.empty(4)
    wpl = np.empty(4)
    zero6 = np.zeros(6)
    m, g = cp[0], cp[1]
    wmax2, wmax2_plant = cp[5], pp[5]
    thrust = last_thrust
    for k in range(k0, k1):
        t = k * dt
        # -- measurement: the eq. (6) state of the plant
        for i in range(12):
            x[i] = s[i]
        if rigid:
            _psi_inv(s[6], s[8], s[9], s[10], s[11], tmp)
            x[9], x[10], x[11] = tmp[0], tmp[1], tmp[2]
        flags = mpc_flag
        # -- reference from the plan
        plan_eval(breaks, coeffs, t, sig)
        if not flat_map(sig, m, g, xr, ur):
            for i in range(12):
                xr[i] = 0.0
            xr[0], xr[1], xr[2], xr[8] = sig[0, 0], sig[1, 0], sig[2, 0], sig[3, 0]
            ur[0], ur[1], ur[2], ur[3] = m * g, 0.0, 0.0, 0.0
            flags |= FLAG_SINGULAR
        finite = True
        for i in range(12):
            if not math.isfinite(x[i]):
                finite = False
        # -- inner controller
        if finite:
            for i in range(12):
                xe[i] = x[i] - xr[i]
            a = xe[8]
            xe[8] = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))
            if ctrl_kind == CTRL_INTEGRAL:
                for i in range(12):
                    xa[i] = xe[i]
                for i in range(4):
                    xa[12 + i] = integ[i]
                for i in range(4):
                    acc = 0.0
                    for j in range(16):
                        acc += K[i, j] * xa[j]
                    ufb[i] = acc
                for i in range(6):
                    dh[i] = np.nan
            else:
                if ctrl_kind == CTRL_CHADC:
                    for i in range(6):
                        acc = xi[i]
                        for j in range(12):
                            acc += L[i, j] * xe[j]
                        dh[i] = acc
                else:
                    for i in range(6):
                        dh[i] = 0.0
                for i in range(12):
                    xn[i] = xe[i]
                xn[7] -= dh[0] / g
                xn[6] += dh[1] / g
                for i in range(4):
                    acc = 0.0
                    for j in range(12):
                        acc += K[i, j] * xn[j]
                    ufb[i] = acc
                ufb[0] += m * dh[2]
                ufb[1] -= dh[3]
                ufb[2] -= dh[4]
                ufb[3] -= dh[5]
            for i in range(4):
                ucmd[i] = ur[i] + ufb[i]
        else:
            flags |= FLAG_MEAS
            for i in range(4):
                ucmd[i] = ur[i]
        cmd_ok = True
        for i in range(4):
            if not math.isfinite(ucmd[i]):
                cmd_ok = False
        if not cmd_ok:
            ucmd[0], ucmd[1], ucmd[2], ucmd[3] = m * g, 0.0, 0.0, 0.0
            flags |= FLAG_CMD
        # -- actuator chain (controller's model; a rejected measurement acts as level hover)
        if not finite:
            for i in range(12):
                xu[i] = 0.0
            pseudo_to_wrench(xu, ucmd, cp, wc, tmp)
        else:
            pseudo_to_wrench(x, ucmd, cp, wc, tmp)
        _mat4(cp, 22, wc, rc)
        sat = False
        for i in range(4):
            v = rc[i]
            if v < 0.0:
                v = 0.0
                sat = True
            elif v > wmax2:
                v = wmax2
                sat = True
            ra[i] = v
        if sat:
            flags |= FLAG_SAT
            _mat4(cp, 6, ra, wa)
            if finite:
                wrench_to_pseudo(x, wa, cp, uapp, tmp)
            else:
                wrench_to_pseudo(xu, wa, cp, uapp, tmp)
        else:
            for i in range(4):
                uapp[i] = ucmd[i]
        # -- observer / integrator update with the applied input
        if finite:
            if ctrl_kind == CTRL_CHADC:
                for i in range(12):
                    xu[i] = xe[i]
                for i in range(4):
                    xu[12 + i] = uapp[i] - ur[i]
                for i in range(6):
                    acc = 0.0
                    for j in range(6):
                        acc += Phi[i, j] * xi[j]
                    for j in range(16):
                        acc += Gamma[i, j] * xu[j]
                    dpl[i] = acc
                for i in range(6):
                    xi[i] = dpl[i]
            elif ctrl_kind == CTRL_INTEGRAL:
                integ[0] += dt * xe[0]
                integ[1] += dt * xe[1]
                integ[2] += dt * xe[2]
                integ[3] += dt * xe[8]
        # -- plant: wrench from the rotors (plant's own limits and coefficients)
        for i in range(4):
            v = ra[i]
            if v > wmax2_plant:
                v = wmax2_plant
                flags |= FLAG_SAT
            upl[i] = v
        _mat4(pp, 6, upl, wpl)
        Fk = force[k]
        Mk = torque[k]
        # true lumped disturbance relative to the controller's eq. (6)
        nominal_deriv(x, uapp, zero6, m, g, dn)
        if rigid:
            rigid_deriv(s, wpl, Fk, Mk, pp, k1v, tmp)
            dtrue[0], dtrue[1], dtrue[2] = k1v[3] - dn[3], k1v[4] - dn[4], k1v[5] - dn[5]
            _psi_dot_eta_dot(x, tmp)
            _psi_inv(x[6], x[8], k1v[9] - tmp[0], k1v[10] - tmp[1], k1v[11] - tmp[2], tmp2)
            dtrue[3], dtrue[4], dtrue[5] = tmp2[0] - dn[9], tmp2[1] - dn[10], tmp2[2] - dn[11]
            for i in range(12):
                st[i] = s[i] + 0.5 * dt * k1v[i]
            rigid_deriv(st, wpl, Fk, Mk, pp, k2v, tmp)
            for i in range(12):
                st[i] = s[i] + 0.5 * dt * k2v[i]
            rigid_deriv(st, wpl, Fk, Mk, pp, k3v, tmp)
            for i in range(12):
                st[i] = s[i] + dt * k3v[i]
            rigid_deriv(st, wpl, Fk, Mk, pp, k4v, tmp)
        else:
            wrench_to_pseudo(x, wpl, pp, upl, tmp)
            lumped_d(x, Fk, Mk, pp, dpl, tmp)
            nominal_deriv(s, upl, dpl, pp[0], pp[1], k1v)
            for i in range(3):
                dtrue[i] = k1v[3 + i] - dn[3 + i]
                dtrue[3 + i] = k1v[9 + i] - dn[9 + i]
            for i in range(12):
                st[i] = s[i] + 0.5 * dt * k1v[i]
            nominal_deriv(st, upl, dpl, pp[0], pp[1], k2v)
            for i in range(12):
                st[i] = s[i] + 0.5 * dt * k2v[i]
            nominal_deriv(st, upl, dpl, pp[0], pp[1], k3v)
            for i in range(12):
                st[i] = s[i] + dt * k3v[i]
            nominal_deriv(st, upl, dpl, pp[0], pp[1], k4v)
        for i in range(12):
            s[i] = s[i] + (dt / 6.0) * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i])
        # -- log
        log_x[k, :] = x
        log_xref[k, :] = xr
        log_ucmd[k, :] = ucmd
        log_uapp[k, :] = uapp
        log_dtrue[k, :] = dtrue
        log_dhat[k, :] = dh
        log_acc[k, 0], log_acc[k, 1], log_acc[k, 2] = sig[0, 2], sig[1, 2], sig[2, 2]
        log_flags[k] = flags
        thrust = uapp[0]
        # -- health of the new state
        for i in range(12):
            if not math.isfinite(s[i]):
                return STATUS_NON_FINITE, k + 1, thrust
        ex, ey, ez = s[0] - xr[0], s[1] - xr[1], s[2] - xr[2]
        if math.sqrt(ex * ex + ey * ey + ez * ez) > diverged_m:
            return STATUS_DIVERGED, k + 1, thrust
        if abs(s[6]) > diverged_tilt or abs(s[7]) > diverged_tilt:
            return STATUS_DIVERGED, k + 1, thrust
    return STATUS_RUNNING, k1, thrust


_warm = False


def warm_up() -> None:
    """Load the kernel from numba's cache (or compile it) with a zero-step call."""
    global _warm
    if _warm:
        return
    z12, z6, z4 = np.zeros(12), np.zeros(6), np.zeros(4)
    pp = np.zeros(38)
    for rigid in (True, False):
        run_segment(
            0, 0, 1e-3, rigid, z12.copy(), CTRL_CHADC, pp, pp,
            np.zeros((4, 12)), np.zeros((6, 12)), np.zeros((6, 6)), np.zeros((6, 16)),
            z6.copy(), z4.copy(), np.array([0.0, 1.0]), np.zeros((1, 8, 4)), 0,
            np.zeros((1, 3)), np.zeros((1, 3)),
            np.zeros((1, 12)), np.zeros((1, 12)), np.zeros((1, 4)), np.zeros((1, 4)),
            np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((1, 3)), np.zeros(1, dtype=np.int64),
            1.0, 1.0, 0.0,
        )  # fmt: skip
    _warm = True


def run_compiled(
    scenario: Scenario,
    mpc: FlatnessMPC,
    inner: InnerController,
    force: FloatArray,
    torque: FloatArray,
    log: StepLog,
    progress: Callable[[float], None] | None,
) -> tuple[SimStatus, str, int]:
    """The closed loop with the compiled inner loop; same contract as the Python engine."""
    from cadc.models.rigid_body import from_flat_state
    from cadc.sim.simulator import DIVERGED_TILT_RAD, DIVERGED_TRACKING_M

    params = scenario.vehicle
    rigid = scenario.plant.model == "rigid-body"
    x0 = scenario.initial_state()
    s = from_flat_state(x0) if rigid else x0.copy()
    cp, pp = pack_params(params), pack_params(scenario.plant_params())
    dt, n_steps, per_replan = scenario.dt, scenario.n_steps, scenario.steps_per_replan
    dummy_l = np.zeros((6, 12))
    if isinstance(inner, CompositeController):
        kind = CTRL_CHADC if inner.use_observer else CTRL_CHADC_NO_OBSERVER
        K, L = inner.K, inner.observer.L
        Phi, Gamma = inner.observer.Phi, inner.observer.Gamma
        xi = inner.observer.xi
        integ = np.zeros(4)
    elif isinstance(inner, IntegralHinfController):
        kind = CTRL_INTEGRAL
        K, L, Phi, Gamma = inner.K, dummy_l, np.zeros((6, 6)), np.zeros((6, 16))
        xi = np.zeros(6)
        integ = inner.integral
    else:  # pragma: no cover - a new controller must get a kernel branch
        raise TypeError(f"no compiled kernel for {type(inner).__name__}; use engine='python'")
    thrust = params.hover_thrust
    k = 0
    x_meas = x0.copy()
    while k < n_steps:
        t = k * dt
        res = mpc.step(t, x_meas, thrust)
        plan = res.plan
        if k == 0:
            from cadc.sim.simulator import _reference_at

            inner.reset(x_meas, _reference_at(plan, t, params)[0])
            if isinstance(inner, CompositeController):
                xi = inner.observer.xi
            else:
                integ = inner.integral
        k_end = min(k + per_replan, n_steps)
        status, k, thrust = run_segment(
            k, k_end, dt, rigid, s, kind, cp, pp,
            np.ascontiguousarray(K), np.ascontiguousarray(L), Phi, Gamma, xi, integ,
            np.ascontiguousarray(plan.breaks), np.ascontiguousarray(plan.coeffs),
            1 if res.fallback else 0, force, torque,
            log.x, log.x_ref, log.u_cmd, log.u_applied, log.d_true, log.d_hat, log.ref_accel,
            log.flags, DIVERGED_TRACKING_M, DIVERGED_TILT_RAD, thrust,
        )  # fmt: skip
        x_meas = s.copy()
        if rigid:
            from cadc.models.rigid_body import to_flat_state

            x_meas = to_flat_state(s)
        if status == STATUS_NON_FINITE:
            return SimStatus.NON_FINITE, f"state became non-finite at t = {k * dt:.3f} s", k
        if status == STATUS_DIVERGED:
            xs = log.x[k - 1]
            return (
                SimStatus.DIVERGED,
                f"diverged at t = {k * dt:.3f} s (roll {np.degrees(xs[6]):.0f} deg, "
                f"pitch {np.degrees(xs[7]):.0f} deg)",
                k,
            )
        if progress is not None:
            progress(k / n_steps)
    if isinstance(inner, CompositeController):
        inner.observer.xi = xi
    return SimStatus.COMPLETED, "completed", n_steps
