"""One controller step compiled: reference pair from the plan, the law, the actuator chain, the
law's update (the compiled path of :meth:`cadc.Controller.update`).

:func:`control_step_nb` orchestrates the twins that the compiled engine's loop calls, in the
same order and with the same flags; :class:`LawArrays` carries what a law needs from a built
inner controller. Its Python counterpart is the stateful :class:`InnerController` stepped on
:func:`cadc.flat.plan.reference_at`; ``tests/test_controller.py`` holds the two to 1e-9.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cadc._numba import constant, twin
from cadc._typing import FloatArray
from cadc.flags import FLAG_COMMAND_REJECTED, FLAG_MEASUREMENT_REJECTED, FLAG_SATURATED
from cadc.flat.plan import reference_at_nb
from cadc.inner.control import (
    LAW_CHADC,
    LAW_CHADC_NO_OBSERVER,
    LAW_INTEGRAL,
    LAW_SE3,
    CompositeController,
    InnerController,
    IntegralHinfController,
    error_state_nb,
    law_advance_nb,
    scheme_feedback_nb,
)
from cadc.inner.se3 import Se3Controller, se3_feedback_nb
from cadc.models.actuators import actuate_nb, wrench_from_rotors_nb
from cadc.params import P_GRAVITY, P_MASS


class LawArrays(NamedTuple):
    """A law for the compiled twins: its kind (``LAW_*``), gains ``K`` (4, 12) or (4, 16)
    (SE(3): (4, 3), rows kp, kv, kR, kOmega), ``L`` (6, 12), the discretised observer ``Phi``
    (6, 6), ``Gamma`` (6, 16); the envelope scheme's ``envelope`` (False: the paper's linear
    law and plain rotor clipping; SE(3): its allocation only), ``S`` (2, 2), ``pv`` (16,), ``E``
    (4,) (:class:`~cadc.inner.envelope.EnvelopeGains`) and the observer's ``Gamma_d`` (6, 3)."""

    law: int
    K: FloatArray
    L: FloatArray
    Phi: FloatArray
    Gamma: FloatArray
    envelope: bool
    S: FloatArray
    pv: FloatArray
    E: FloatArray
    Gamma_d: FloatArray


def _envelope_arrays(inner: InnerController) -> tuple[bool, FloatArray, FloatArray, FloatArray]:
    eg = getattr(inner, "envelope", None)
    if eg is None:
        return False, constant(np.zeros((2, 2))), constant(np.zeros(16)), constant(np.zeros(4))
    pv = np.zeros(16)
    pv[: eg.pv.size] = eg.pv
    return True, constant(eg.S), constant(pv), constant(eg.e)


def law_arrays(inner: InnerController) -> LawArrays:
    """The :class:`LawArrays` of a built inner controller (TypeError for an unknown kind)."""
    env = _envelope_arrays(inner)
    if isinstance(inner, CompositeController):
        law = LAW_CHADC if inner.use_observer else LAW_CHADC_NO_OBSERVER
        obs = inner.observer
        return LawArrays(
            law, constant(inner.K), constant(obs.L), constant(obs.Phi), constant(obs.Gamma),
            *env, constant(obs.Gamma_d),
        )  # fmt: skip
    L, Phi, Gamma, Gamma_d = (
        constant(np.zeros(shape)) for shape in ((6, 12), (6, 6), (6, 16), (6, 3))
    )
    if isinstance(inner, IntegralHinfController):
        return LawArrays(LAW_INTEGRAL, constant(inner.K), L, Phi, Gamma, *env, Gamma_d)
    if isinstance(inner, Se3Controller):
        return LawArrays(
            LAW_SE3, constant(inner.gains.matrix), L, Phi, Gamma, inner.prioritised, *env[1:],
            Gamma_d,
        )  # fmt: skip
    raise TypeError(f"no compiled law for {type(inner).__name__}; use compiled=False")


@twin
def law_feedback_nb(  # pragma: no cover - compiled
    envelope,
    law,
    x,
    x_ref,
    u_ref,
    x_e,
    xi,
    integral,
    K,
    L,
    S,
    pv,
    E,
    cp,
    u_fb,
    d_hat,
    work,
    ework,
):
    """The feedback ``u_fb`` (4,) and the estimate ``d_hat`` (6,) of any law kind; returns the
    law's flags. SE(3) from the measurement and the reference pair
    (:func:`~cadc.inner.se3.se3_feedback_nb`; no estimate, NaN), the others in their scheme
    (:func:`~cadc.inner.control.scheme_feedback_nb`). ``work``, ``ework`` (64,)."""
    if law == LAW_SE3:
        se3_feedback_nb(x, x_ref, u_ref, K, cp, u_fb, work)
        for i in range(6):
            d_hat[i] = np.nan
        return 0
    return scheme_feedback_nb(envelope, law, x, x_ref, u_ref, x_e, xi, integral, K, L, S, pv, E,
                              cp[P_MASS], cp[P_GRAVITY], u_fb, d_hat, work, ework)  # fmt: skip


@twin
def control_step_nb(
    breaks,
    coeffs,
    t,
    x,
    law,
    K,
    L,
    Phi,
    Gamma,
    envelope,
    S,
    pv,
    E,
    Gamma_d,
    cp,
    dt,
    xi,
    integral,
    d_hat,
    out,
    sig,
    xe,
    ufb,
    xact,
    work,
    w_cmd,
    w_app,
    tmp,
    ework,
):  # pragma: no cover - compiled
    """One controller step at ``t`` from the measurement ``x`` (12,); returns the flags.

    ``xi`` (6,), ``integral`` (4,), ``d_hat`` (6,) are the law's state, advanced in place
    (``d_hat`` is held while a measurement is rejected). ``out`` (8, 12) receives: row 0
    ``x_ref``, row 1 ``u_ref`` (4), 2 ``u_commanded``, 3 ``u_applied``, 4 commanded squared rotor
    speeds (4) and the wrench [thrust N, torques N m] the applied ones give (4:8), 5 applied
    squared rotor speeds (4) and the rotor speeds [rad/s] (4:8), 6 ``d_hat`` (6), 7 the plan's
    acceleration (3); ``sig``
    (4, 5) the plan's flat outputs. Work arrays: ``xe``, ``xact`` (12,), ``ufb`` (4,), ``work``
    (64,), ``w_cmd``, ``w_app`` (4,), ``tmp`` (3,), ``ework`` (64,). ``envelope``, ``S``,
    ``pv``, ``E``, ``Gamma_d``: the scheme's arrays of :class:`LawArrays`.
    """
    m, g = cp[P_MASS], cp[P_GRAVITY]
    xr, ur, ucmd, uapp = out[0], out[1, :4], out[2, :4], out[3, :4]
    rc, ra = out[4, :4], out[5, :4]
    flags = reference_at_nb(breaks, coeffs, t, m, g, sig, xr, ur)
    finite = True
    for i in range(12):
        if not math.isfinite(x[i]):
            finite = False
    if finite:
        error_state_nb(x, xr, xe)
        flags |= law_feedback_nb(envelope, law, x, xr, ur, xe, xi, integral, K, L, S, pv, E, cp,
                                 ufb, d_hat, work, ework)  # fmt: skip
        for i in range(4):
            ucmd[i] = ur[i] + ufb[i]
    else:
        flags |= FLAG_MEASUREMENT_REJECTED
        for i in range(4):
            ucmd[i] = ur[i]
    cmd_ok = True
    for i in range(4):
        if not math.isfinite(ucmd[i]):
            cmd_ok = False
    if not cmd_ok:
        ucmd[0], ucmd[1], ucmd[2], ucmd[3] = m * g, 0.0, 0.0, 0.0
        flags |= FLAG_COMMAND_REJECTED
    # a rejected measurement acts as level hover in the actuator chain
    for i in range(12):
        xact[i] = x[i] if finite else 0.0
    if actuate_nb(xact, ucmd, cp, uapp, rc, ra, w_cmd, w_app, tmp, envelope):
        flags |= FLAG_SATURATED
    if finite:
        for i in range(4):
            ufb[i] = uapp[i] - ur[i]
        law_advance_nb(envelope, law, x, xr, ur, uapp[0], xe, ufb, xi, integral, Phi, Gamma,
                       Gamma_d, dt, m, g, flags, work, ework)  # fmt: skip
    for i in range(6):
        out[6, i] = d_hat[i]
    out[7, 0], out[7, 1], out[7, 2] = sig[0, 2], sig[1, 2], sig[2, 2]
    for i in range(4):
        out[5, 4 + i] = np.sqrt(ra[i])
    wrench_from_rotors_nb(ra, cp, out[4, 4:8])
    return flags
