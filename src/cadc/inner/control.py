"""Inner-loop controllers with one stepping method: CHADC (section 5) and the integral H∞ baseline.

Both make the vehicle follow the MPC's reference pair (x_ref, u_ref) by ``u = u_ref + u_fb``
(eq. 11), run the actuator chain of Remark 1 and report what was commanded and what the rotors
applied. The observer is fed the input that was actually applied, after saturation.

The online step never raises: a non-finite measurement is rejected (the step flies the
feed-forward ``u_ref`` and the observer holds), a non-finite command becomes the hover thrust,
and the output's ``flags`` say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import finite_matrix
from cadc.flags import FLAG_RECOVERY, FLAG_SATURATED, StepFlag
from cadc.indices import PHI, PSI, THETA, X, Y, Z
from cadc.inner.envelope import (
    EnvelopeGains,
    envelope_feedback,
    envelope_feedback_nb,
    observer_mismatch,
    observer_mismatch_nb,
)
from cadc.inner.observer import (
    DisturbanceObserver,
    observer_correct_nb,
    observer_estimate_nb,
    observer_step_nb,
)
from cadc.models.actuators import actuate
from cadc.models.linearisation import hover_linearisation
from cadc.params import QuadrotorParams

#: Law kinds of the compiled twins (:func:`feedback_nb`; SE(3), :mod:`cadc.inner.se3`, is
#: dispatched beside it by :func:`cadc.inner.step.law_feedback_nb`)
LAW_CHADC, LAW_CHADC_NO_OBSERVER, LAW_INTEGRAL, LAW_SE3 = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class InnerOutput:
    """One inner-loop step. Arrays (4,) unless noted; ``d_hat`` (6,) is NaN without an observer."""

    u_commanded: FloatArray
    u_applied: FloatArray
    rotor_sq_commanded: FloatArray
    rotor_sq_applied: FloatArray
    d_hat: FloatArray
    flags: int


class InnerController(Protocol):
    params: QuadrotorParams

    def reset(self, x: FloatArray, x_ref: FloatArray) -> None: ...

    def step(self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> InnerOutput: ...


def wrap_angle(a: float) -> float:
    """Angle in (-pi, pi]."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


def error_state(x: FloatArray, x_ref: FloatArray) -> FloatArray:
    """``x_e = x - x_ref`` (12,) with the yaw difference wrapped to (-pi, pi]."""
    e = x - x_ref
    e[PSI] = wrap_angle(e[PSI])
    return e


def _check_gain(name: str, M: FloatArray, shape: tuple[int, int]) -> FloatArray:
    return finite_matrix(name, M, shape)


class _ActuatedController:
    """Shared part: the step itself, the actuator chain, rejection of bad data.

    A subclass supplies the feedback law (``_feedback``), what it learns from the applied input
    (``_update``) and the disturbance estimate it reports when a measurement is rejected.
    """

    def step(self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> InnerOutput:
        """One inner-loop step from the measured state (12,) and the reference pair."""
        if not np.all(np.isfinite(x)):
            u_cmd, u_app, r_cmd, r_app, flags = self._actuate(
                x, u_ref.copy(), int(StepFlag.MEASUREMENT_REJECTED)
            )
            return InnerOutput(u_cmd, u_app, r_cmd, r_app, self._held_estimate(), flags)
        x_e = error_state(x, x_ref)
        if self.envelope is None:
            u_fb, d_hat = self._feedback(x_e)
            flags = 0
        else:
            u_fb, d_hat, flags = self._envelope_feedback(x, x_ref, u_ref, x_e)
        u_cmd, u_app, r_cmd, r_app, flags = self._actuate(x, u_ref + u_fb, flags)
        # anti-windup (envelope scheme): no integration while the rotors or the recovery
        # mode hold the input away from what the law asked
        self._hold = self.envelope is not None and bool(flags & (FLAG_SATURATED | FLAG_RECOVERY))
        self._update(x_e, u_app - u_ref)
        if self.envelope is not None:
            self._correct(x, x_ref, u_ref, u_app)
        return InnerOutput(u_cmd, u_app, r_cmd, r_app, d_hat, flags)

    def _envelope_feedback(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, x_e: FloatArray
    ) -> tuple[FloatArray, FloatArray, int]:
        """(u_fb (4,), d_hat (6,), flags) of the envelope law (:mod:`cadc.inner.envelope`)."""
        raise NotImplementedError

    def _correct(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, u_app: FloatArray
    ) -> None:
        """The envelope scheme's correction of the controller's own state (the observer's
        exact velocity rows); nothing by default."""

    def _feedback(self, x_e: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(u_fb (4,), d_hat (6,)) from the error state."""
        raise NotImplementedError

    def _update(self, x_e: FloatArray, u_fb_applied: FloatArray) -> None:
        """Advance the controller's own state with the input the rotors applied."""
        raise NotImplementedError

    def _held_estimate(self) -> FloatArray:
        raise NotImplementedError

    def __init__(self, params: QuadrotorParams, envelope: EnvelopeGains | None = None) -> None:
        self.params = params
        self._hover = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
        #: the envelope scheme's gains (:func:`cadc.inner.envelope.envelope_gains`), or None
        #: for the paper's linear law with plain rotor clipping
        self.envelope = envelope
        #: attitude-first rotor allocation (the envelope scheme) instead of plain clipping
        self.prioritised = envelope is not None
        self._hold = False

    def _actuate(
        self, x: FloatArray, u_cmd: FloatArray, flags: int
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int]:
        if not np.all(np.isfinite(u_cmd)):
            u_cmd = self._hover.copy()
            flags |= StepFlag.COMMAND_REJECTED
        x_act = x if np.all(np.isfinite(x)) else np.zeros(12)
        out = actuate(x_act, u_cmd, self.params, prioritised=self.prioritised)
        if out.saturated:
            flags |= StepFlag.SATURATED
        return out.u_commanded, out.u_applied, out.rotor_sq_commanded, out.rotor_sq_applied, flags


#: the shared step for laws in other modules (the SE(3) controller, :mod:`cadc.inner.se3`)
ActuatedController = _ActuatedController


class CompositeController(_ActuatedController):
    """CHADC, eqs. (38)-(44): observer, coordinate shift, matched cancellation, H∞ feedback.

    ``u_fb = K x_n - B_u d_hat_1`` with ``theta_n = theta - d_hat_x / g``,
    ``phi_n = phi + d_hat_y / g`` (eqs. 41-42) and ``B_u = diag(-m, 1, 1, 1)`` acting on
    ``d_hat_1 = [d_z, d_phi, d_theta, d_psi]``. The shifted rates use the model-based estimate of
    ``d_hat'``, which is zero, so ``theta_n' = theta'`` (the paper leaves it open).

    Parameters
    ----------
    K : (4, 12) ndarray — state feedback
    L : (6, 12) ndarray — observer gain
    params : QuadrotorParams — the controller's model
    dt : float — [s] inner-loop step
    observer : bool — False switches the observer off (d_hat = 0: plain H∞ state feedback)
    """

    def __init__(
        self,
        K: FloatArray,
        L: FloatArray,
        params: QuadrotorParams,
        dt: float,
        observer: bool = True,
        envelope: EnvelopeGains | None = None,
    ) -> None:
        super().__init__(params, envelope)
        self.K = _check_gain("K", K, (4, 12))
        A, B, Bd = hover_linearisation(params)
        self.observer = DisturbanceObserver(_check_gain("L", L, (6, 12)), A, B, Bd, dt)
        self.use_observer = observer
        self._g = params.gravity
        self._m = params.mass
        self._d_hat: FloatArray = np.zeros(6)

    def reset(self, x: FloatArray, x_ref: FloatArray) -> None:
        self.observer.reset(error_state(x, x_ref))
        self._d_hat = np.zeros(6)

    def feedback(self, x_e: FloatArray, d_hat: FloatArray) -> FloatArray:
        """Eq. (44): ``u_fb = K x_n - B_u d_hat_1`` (4,)."""
        x_n = x_e.copy()
        x_n[THETA] -= d_hat[0] / self._g
        x_n[PHI] += d_hat[1] / self._g
        u = self.K @ x_n
        u[0] += self._m * d_hat[2]
        u[1:4] -= d_hat[3:6]
        return u

    def _feedback(self, x_e: FloatArray) -> tuple[FloatArray, FloatArray]:
        d_hat = self.observer.estimate(x_e) if self.use_observer else np.zeros(6)
        self._d_hat = d_hat
        return self.feedback(x_e, d_hat), d_hat

    def _update(self, x_e: FloatArray, u_fb_applied: FloatArray) -> None:
        self.observer.step(x_e, u_fb_applied)

    def _envelope_feedback(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, x_e: FloatArray
    ) -> tuple[FloatArray, FloatArray, int]:
        assert self.envelope is not None
        d_hat = self.observer.estimate(x_e) if self.use_observer else np.zeros(6)
        self._d_hat = d_hat
        u_fb, flags = envelope_feedback(
            x, x_ref, u_ref, x_e, d_hat, self.K, self.envelope, self._m, self._g
        )
        return u_fb, d_hat, flags

    def _correct(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, u_app: FloatArray
    ) -> None:
        if self.use_observer:
            delta = observer_mismatch(x, x_ref, u_ref, float(u_app[0]), self._m, self._g)
            self.observer.correct(delta)

    def _held_estimate(self) -> FloatArray:
        return self._d_hat.copy()


class IntegralHinfController(_ActuatedController):
    """The baseline of docs/guide/paper.md, erratum 8: ``u_fb = K [x_e; int e]`` with e the x, y,
    z, psi errors.

    The integral is advanced by forward Euler after each step; there is no observer.

    Parameters
    ----------
    K : (4, 16) ndarray — gain on [x_e (12), integrals of the x, y, z, psi errors (4)]
    params : QuadrotorParams
    dt : float — [s] inner-loop step
    """

    _OUT = np.array([X, Y, Z, PSI])

    def __init__(
        self,
        K: FloatArray,
        params: QuadrotorParams,
        dt: float,
        envelope: EnvelopeGains | None = None,
    ) -> None:
        super().__init__(params, envelope)
        self.K = _check_gain("K", K, (4, 16))
        self.dt = dt
        self.integral = np.zeros(4)
        self._xa = np.zeros(16)
        self._nan6 = np.full(6, np.nan)

    def reset(self, x: FloatArray, x_ref: FloatArray) -> None:
        self.integral = np.zeros(4)

    def _feedback(self, x_e: FloatArray) -> tuple[FloatArray, FloatArray]:
        self._xa[:12] = x_e
        self._xa[12:] = self.integral
        return self.K @ self._xa, self._nan6.copy()

    def _update(self, x_e: FloatArray, u_fb_applied: FloatArray) -> None:
        if not self._hold:
            self.integral += self.dt * x_e[self._OUT]

    def _envelope_feedback(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray, x_e: FloatArray
    ) -> tuple[FloatArray, FloatArray, int]:
        assert self.envelope is not None
        self._xa[:12] = x_e
        self._xa[12:] = self.integral
        m, g = self.params.mass, self.params.gravity
        u_fb, flags = envelope_feedback(
            x, x_ref, u_ref, self._xa, np.zeros(6), self.K, self.envelope, m, g
        )
        return u_fb, self._nan6.copy(), flags

    def _held_estimate(self) -> FloatArray:
        return self._nan6.copy()


# ---------------------------------------------------------------------------------------------
# Compiled twins
# ---------------------------------------------------------------------------------------------


@twin
def error_state_nb(x, x_ref, x_e):  # pragma: no cover - compiled
    """:func:`error_state` into ``x_e`` (12,)."""
    for i in range(12):
        x_e[i] = x[i] - x_ref[i]
    a = x_e[PSI]
    x_e[PSI] = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@twin
def chadc_feedback_nb(x_e, d_hat, K, m, g, u_fb, work):  # pragma: no cover - compiled
    """:meth:`CompositeController.feedback`, eq. (44), into ``u_fb`` (4,); ``work`` (12,)."""
    for i in range(12):
        work[i] = x_e[i]
    work[THETA] -= d_hat[0] / g
    work[PHI] += d_hat[1] / g
    for i in range(4):
        acc = 0.0
        for j in range(12):
            acc += K[i, j] * work[j]
        u_fb[i] = acc
    u_fb[0] += m * d_hat[2]
    u_fb[1] -= d_hat[3]
    u_fb[2] -= d_hat[4]
    u_fb[3] -= d_hat[5]


@twin
def integral_feedback_nb(x_e, integral, K, u_fb):  # pragma: no cover - compiled
    """The baseline's ``u_fb = K [x_e; int e]`` (:class:`IntegralHinfController`) into ``u_fb``."""
    for i in range(4):
        acc = 0.0
        for j in range(12):
            acc += K[i, j] * x_e[j]
        for j in range(4):
            acc += K[i, 12 + j] * integral[j]
        u_fb[i] = acc


@twin
def integral_update_nb(integral, x_e, dt):  # pragma: no cover - compiled
    """The baseline's forward-Euler integral of the x, y, z, psi errors, in place."""
    integral[0] += dt * x_e[X]
    integral[1] += dt * x_e[Y]
    integral[2] += dt * x_e[Z]
    integral[3] += dt * x_e[PSI]


@twin
def feedback_nb(law, x_e, xi, integral, K, L, m, g, u_fb, d_hat, work):  # pragma: no cover
    """The inner law's feedback (4,) and disturbance estimate (6,) for a law kind ``LAW_*``.

    ``d_hat`` is NaN for the baseline (no observer) and zero with the observer off.
    """
    if law == LAW_INTEGRAL:
        integral_feedback_nb(x_e, integral, K, u_fb)
        for i in range(6):
            d_hat[i] = np.nan
        return
    if law == LAW_CHADC:
        observer_estimate_nb(xi, L, x_e, d_hat)
    else:
        for i in range(6):
            d_hat[i] = 0.0
    chadc_feedback_nb(x_e, d_hat, K, m, g, u_fb, work)


@twin
def law_update_nb(law, x_e, u_fb_applied, xi, integral, Phi, Gamma, dt, work):  # pragma: no cover
    """Advance the law's own state with the applied feedback (4,): the observer (CHADC) or the
    integrals (baseline). ``work`` (6,)."""
    if law == LAW_CHADC:
        observer_step_nb(Phi, Gamma, xi, x_e, u_fb_applied, work)
    elif law == LAW_INTEGRAL:
        integral_update_nb(integral, x_e, dt)


@twin
def scheme_feedback_nb(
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
    m,
    g,
    u_fb,
    d_hat,
    work,
    ework,
):  # pragma: no cover - compiled
    """CHADC's or the baseline's feedback (4,) and estimate (6,) in either scheme; returns the
    law's flags (:func:`cadc.inner.step.law_feedback_nb` dispatches every kind).

    ``envelope`` False: :func:`feedback_nb` (the paper's law (44) or the baseline); True: the
    envelope law (:func:`~cadc.inner.envelope.envelope_feedback_nb`) on the same gains, with
    ``S`` (2, 2), ``pv`` (16,), ``E`` (4,) of :class:`~cadc.inner.envelope.EnvelopeGains`.
    ``work`` (12,), ``ework`` (64,) are work arrays.
    """
    if not envelope:
        feedback_nb(law, x_e, xi, integral, K, L, m, g, u_fb, d_hat, work)
        return 0
    xa = ework[0:16]
    dz = ework[44:50]
    for i in range(12):
        xa[i] = x_e[i]
    if law == LAW_INTEGRAL:
        for i in range(4):
            xa[12 + i] = integral[i]
        for i in range(6):
            dz[i] = 0.0
            d_hat[i] = np.nan
        return envelope_feedback_nb(x, x_ref, u_ref, xa, 16, dz, K, S, pv, E, m, g, u_fb,
                                    ework[16:32], ework[32:44])  # fmt: skip
    if law == LAW_CHADC:
        observer_estimate_nb(xi, L, x_e, d_hat)
    else:
        for i in range(6):
            d_hat[i] = 0.0
    return envelope_feedback_nb(x, x_ref, u_ref, xa, 12, d_hat, K, S, pv, E, m, g, u_fb,
                                ework[16:32], ework[32:44])  # fmt: skip


@twin
def law_advance_nb(
    envelope,
    law,
    x,
    x_ref,
    u_ref,
    thrust,
    x_e,
    u_fb_applied,
    xi,
    integral,
    Phi,
    Gamma,
    Gamma_d,
    dt,
    m,
    g,
    flags,
    work,
    ework,
):  # pragma: no cover - compiled
    """Advance the law's own state after a step in either scheme (:func:`law_update_nb`; the
    envelope scheme adds the observer's exact velocity rows and holds the baseline's
    integrals while ``flags`` say the rotors or the recovery mode limited the input)."""
    if envelope and law == LAW_INTEGRAL and (flags & (FLAG_SATURATED | FLAG_RECOVERY)) != 0:
        return
    law_update_nb(law, x_e, u_fb_applied, xi, integral, Phi, Gamma, dt, work)
    if envelope and law == LAW_CHADC:
        observer_mismatch_nb(x, x_ref, u_ref, thrust, m, g, ework[50:53], ework[53:56])
        observer_correct_nb(Gamma_d, xi, ework[50:53])
