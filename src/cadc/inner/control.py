"""Inner-loop controllers with one stepping method: CHADC (section 5) and the integral H∞ baseline.

Both make the vehicle follow the MPC's reference pair (x_ref, u_ref) by ``u = u_ref + u_fb``
(eq. 11), run the actuator chain of Remark 1 and report what was commanded and what the rotors
applied. The observer is fed the input that was actually applied, after saturation.

The online step never raises: a non-finite measurement is rejected (the step flies the
feed-forward ``u_ref`` and the observer holds), a non-finite command becomes the hover thrust,
and the output's ``flags`` say so.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import finite_matrix
from cadc.indices import PHI, PSI, THETA, X, Y, Z
from cadc.inner.observer import DisturbanceObserver
from cadc.models.actuators import actuate
from cadc.models.linearisation import hover_linearisation
from cadc.params import QuadrotorParams


class StepFlag(enum.IntFlag):
    """Bits in the per-step ``flags`` column of the log."""

    NONE = 0
    MPC_FALLBACK = 1  # the MPC's last solve failed: flying the previous (or a hold) plan
    MEASUREMENT_REJECTED = 2  # non-finite measurement: feed-forward only, observer held
    SATURATED = 4  # a rotor hit 0 or omega_max: applied != commanded
    COMMAND_REJECTED = 8  # non-finite command: hover thrust applied
    REFERENCE_SINGULAR = 16  # the plan's flat map was singular: hold-hover reference used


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
        u_fb, d_hat = self._feedback(x_e)
        u_cmd, u_app, r_cmd, r_app, flags = self._actuate(x, u_ref + u_fb, 0)
        self._update(x_e, u_app - u_ref)
        return InnerOutput(u_cmd, u_app, r_cmd, r_app, d_hat, flags)

    def _feedback(self, x_e: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(u_fb (4,), d_hat (6,)) from the error state."""
        raise NotImplementedError

    def _update(self, x_e: FloatArray, u_fb_applied: FloatArray) -> None:
        """Advance the controller's own state with the input the rotors applied."""
        raise NotImplementedError

    def _held_estimate(self) -> FloatArray:
        raise NotImplementedError

    def __init__(self, params: QuadrotorParams) -> None:
        self.params = params
        self._hover = np.array([params.hover_thrust, 0.0, 0.0, 0.0])

    def _actuate(
        self, x: FloatArray, u_cmd: FloatArray, flags: int
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int]:
        if not np.all(np.isfinite(u_cmd)):
            u_cmd = self._hover.copy()
            flags |= StepFlag.COMMAND_REJECTED
        x_act = x if np.all(np.isfinite(x)) else np.zeros(12)
        out = actuate(x_act, u_cmd, self.params)
        if out.saturated:
            flags |= StepFlag.SATURATED
        return out.u_commanded, out.u_applied, out.rotor_sq_commanded, out.rotor_sq_applied, flags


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
    ) -> None:
        super().__init__(params)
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

    def _held_estimate(self) -> FloatArray:
        return self._d_hat.copy()


class IntegralHinfController(_ActuatedController):
    """The baseline of SPEC §4.8: ``u_fb = K [x_e; int e]`` with e the x, y, z, psi errors.

    The integral is advanced by forward Euler after each step; there is no observer.

    Parameters
    ----------
    K : (4, 16) ndarray — gain on [x_e (12), integrals of the x, y, z, psi errors (4)]
    params : QuadrotorParams
    dt : float — [s] inner-loop step
    """

    _OUT = np.array([X, Y, Z, PSI])

    def __init__(self, K: FloatArray, params: QuadrotorParams, dt: float) -> None:
        super().__init__(params)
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
        self.integral += self.dt * x_e[self._OUT]

    def _held_estimate(self) -> FloatArray:
        return self._nan6.copy()
