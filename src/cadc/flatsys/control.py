"""Inner loops for any :class:`~cadc.flatsys.system.LinearModel`: CHADC and an integral baseline.

Both act on the error ``e = x - x_ref`` from the flat maps and add feedback to the plan's
feed-forward ``u_ref``.

- :class:`CompositeController` (CHADC): the disturbance observer of eq. (38) on the error model,
  exactly discretised (:func:`cadc.inner.observer.discretise_observer`), and the composite law
  ``u = u_ref + K e + Kd d_hat``. ``Kd`` (:func:`compensation_gain`) cancels matched channels
  and, for mismatched ones, removes their steady-state effect on the tracked outputs ``C x``
  (the role the coordinate shift (41)-(42) plays for the quadrotor; for a matched channel it is
  ``-B^+ Bd``).
- :class:`IntegralController` (the baseline): ``u = u_ref + K e + Ki int(C e) dt``, an LQR design
  on the error model augmented with the output integrals (:func:`integral_lqr`), no observer.

Both are one linear law (:class:`LinearLaw`), ``du = K e + Kd d_hat + Ki z`` with
``d_hat = xi + L e``, ``xi+ = Phi xi + Gamma [e; du]``, ``z+ = z + h C e``: CHADC has no
integrals (``p = 0``), the baseline no observer (zero ``L``, ``Phi``, ``Gamma``, ``Kd``). The
compiled engine (:mod:`cadc.sim.flatsys_numba`) steps either through :func:`linear_law_step_nb`,
the compiled twin of their ``step``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_continuous_are

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flatsys.system import LinearModel
from cadc.inner.observer import discretise_observer


def compensation_gain(model: LinearModel, K: FloatArray) -> FloatArray:
    """(m, l) ``Kd = -[C (A + BK)^-1 B]^-1 C (A + BK)^-1 Bd``.

    With ``u = K x + Kd d`` and a constant ``d`` the closed loop's equilibrium
    ``x* = -(A + BK)^-1 (B Kd + Bd) d`` has ``C x* = 0``: the disturbance leaves no offset on the
    tracked outputs (needs as many outputs as inputs, ``C (A + BK)^-1 B`` invertible).

    Parameters
    ----------
    model : LinearModel
    K : (m, n) ndarray — stabilising feedback
    """
    A, B, Bd, C = model.A, model.B, model.Bd, model.C
    if C.shape[0] != B.shape[1]:
        raise ConfigError(
            f"compensation gain: needs as many outputs as inputs, got C {C.shape}, B {B.shape}"
        )
    Acl = A + B @ K
    G = C @ np.linalg.solve(Acl, B)
    return np.asarray(-np.linalg.solve(G, C @ np.linalg.solve(Acl, Bd)))


def lqr(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray) -> FloatArray:
    """(m, n) ``K = -R^-1 B^T P`` with ``P`` the stabilising solution of the continuous
    algebraic Riccati equation ``A^T P + P A - P B R^-1 B^T P + Q = 0`` (so ``u = K x``).

    Parameters
    ----------
    A, B : (n, n), (n, m) ndarray
    Q, R : (n, n), (m, m) ndarray — weights, ``Q >= 0``, ``R > 0``
    """
    P = solve_continuous_are(A, B, Q, R)
    return np.asarray(-np.linalg.solve(R, B.T @ P))


def integral_lqr(
    model: LinearModel, Q: FloatArray, R: FloatArray, Qi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The baseline's gains ``(K (m, n), Ki (m, p))``: LQR on ``[e; int C e]`` with weights
    ``blockdiag(Q, Qi)`` and ``R``.

    Parameters
    ----------
    model : LinearModel
    Q : (n, n) ndarray — state weight
    R : (m, m) ndarray — input weight
    Qi : (p, p) ndarray — weight of the output integrals
    """
    A, B, C = model.A, model.B, model.C
    n, p = A.shape[0], C.shape[0]
    Aa = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Ba = np.vstack([B, np.zeros((p, B.shape[1]))])
    Qa = np.block([[Q, np.zeros((n, p))], [np.zeros((p, n)), Qi]])
    Ka = lqr(Aa, Ba, Qa, R)
    return Ka[:, :n], Ka[:, n:]


class LinearLaw(NamedTuple):
    """A controller as one linear law on the error ``e = x - x_ref``, stepped every ``dt``:
    ``du = K e + Kd d_hat + Ki z``, ``d_hat = xi + L e``, ``xi+ = Phi xi + Gamma [e; du]``,
    ``z+ = z + h (C e)``; the input is ``u_ref + du``. Arrays C-contiguous float64.

    Attributes
    ----------
    K : (m, n) ndarray — state feedback
    Kd : (m, l) ndarray — disturbance compensation
    Ki : (m, p) ndarray — integral gain
    L : (l, n) ndarray — observer gain
    Phi : (l, l) ndarray — observer's discrete transition
    Gamma : (l, n + m) ndarray — observer's discrete input matrix, on ``[e; du]``
    C : (p, n) ndarray — integrated outputs
    h : float — [s] the integrals' Euler step
    """

    K: FloatArray
    Kd: FloatArray
    Ki: FloatArray
    L: FloatArray
    Phi: FloatArray
    Gamma: FloatArray
    C: FloatArray
    h: float


def _c(a: FloatArray) -> FloatArray:
    return np.array(a, dtype=np.float64, order="C")  # a writeable C-contiguous copy


@twin
def linear_law_step_nb(
    law: LinearLaw,
    x: FloatArray,
    x_ref: FloatArray,
    u_ref: FloatArray,
    xi: FloatArray,
    z: FloatArray,
    u: FloatArray,
    d_hat: FloatArray,
    work: FloatArray,
) -> None:
    """Twin of :meth:`CompositeController.step` and :meth:`IntegralController.step` through
    :class:`LinearLaw`: writes the input ``u`` (m,) and the estimate ``d_hat`` (l,), advances
    ``xi`` (l,) and ``z`` (p,) in place.

    Parameters
    ----------
    law : LinearLaw
    x, x_ref : (n,) ndarray — state and its reference
    u_ref : (m,) ndarray — feed-forward
    xi, z : (l,), (p,) ndarray — the observer's and the integrals' states (advanced)
    u, d_hat : (m,), (l,) ndarray — outputs
    work : (n + m + l,) ndarray — scratch: ``[e; du; xi+]``
    """
    n, m, l_obs, p = x.size, u.size, xi.size, z.size
    for i in range(n):
        work[i] = x[i] - x_ref[i]  # e
    for r in range(l_obs):
        acc = 0.0
        for c in range(n):
            acc += law.L[r, c] * work[c]
        d_hat[r] = xi[r] + acc
    for r in range(m):
        fb, comp, integ = 0.0, 0.0, 0.0
        for c in range(n):
            fb += law.K[r, c] * work[c]
        for c in range(l_obs):
            comp += law.Kd[r, c] * d_hat[c]
        for c in range(p):
            integ += law.Ki[r, c] * z[c]
        work[n + r] = fb + comp + integ  # du
        u[r] = u_ref[r] + work[n + r]
    for r in range(l_obs):  # xi+ = Phi xi + Gamma [e; du], into the scratch's tail first
        acc, acc2 = 0.0, 0.0
        for c in range(l_obs):
            acc += law.Phi[r, c] * xi[c]
        for c in range(n + m):
            acc2 += law.Gamma[r, c] * work[c]
        work[n + m + r] = acc + acc2
    for r in range(l_obs):
        xi[r] = work[n + m + r]
    for r in range(p):  # z+ = z + h (C e)
        acc = 0.0
        for c in range(n):
            acc += law.C[r, c] * work[c]
        z[r] = z[r] + law.h * acc


class CompositeController:
    """CHADC on a linear model, stepped every ``dt``: observer (38) and law
    ``u = u_ref + K e + Kd d_hat``.

    Parameters
    ----------
    model : LinearModel
    K : (m, n) ndarray — feedback gain
    L : (l, n) ndarray — observer gain
    dt : float — [s] inner-loop step (inputs held over it)
    """

    def __init__(self, model: LinearModel, K: FloatArray, L: FloatArray, dt: float) -> None:
        self.model, self.dt = model, dt
        self.K = np.asarray(K, dtype=float)
        self.L = np.asarray(L, dtype=float)
        self.Kd = compensation_gain(model, self.K)
        self.Phi, self.Gamma = discretise_observer(self.L, model.A, model.B, model.Bd, dt)
        self.xi = np.zeros(model.Bd.shape[1])
        self.d_hat = np.zeros(model.Bd.shape[1])

    def reset(self, e: FloatArray) -> None:
        """Start the observer at ``d_hat = 0`` for the error ``e``.

        Parameters
        ----------
        e : (n,) ndarray — initial error ``x - x_ref``
        """
        self.xi = -self.L @ np.asarray(e, dtype=float)
        self.d_hat = np.zeros_like(self.xi)

    def step(self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> FloatArray:
        """The input (m,): ``u_ref + K e + Kd d_hat``; advances the observer over the step.

        Parameters
        ----------
        x : (n,) ndarray — state
        x_ref : (n,) ndarray — the flat maps' state
        u_ref : (m,) ndarray — the flat maps' input (feed-forward)
        """
        e = np.asarray(x, dtype=float) - x_ref
        self.d_hat = self.xi + self.L @ e
        du = self.K @ e + self.Kd @ self.d_hat
        self.xi = self.Phi @ self.xi + self.Gamma @ np.concatenate([e, du])
        return np.asarray(u_ref + du)

    def linear_law(self) -> LinearLaw:
        """This controller as a :class:`LinearLaw` (no integrals: ``p = 0``)."""
        m, n = self.K.shape
        none = np.zeros((m, 0)), np.zeros((0, n))
        return LinearLaw(
            _c(self.K), _c(self.Kd), none[0], _c(self.L), _c(self.Phi), _c(self.Gamma), none[1], 0.0
        )

    def law_state(self) -> tuple[FloatArray, FloatArray]:
        """``(xi (l,), z (0,))``: copies of the state :class:`LinearLaw` advances."""
        return _c(self.xi), np.zeros(0)

    def load_law_state(self, xi: FloatArray, z: FloatArray, d_hat: FloatArray) -> None:
        """Take the state a compiled flight left, as :meth:`step` would have left it.

        Parameters
        ----------
        xi : (l,) ndarray — the observer's state
        z : (0,) ndarray — no integrals (unused)
        d_hat : (l,) ndarray — the last estimate
        """
        self.xi, self.d_hat = np.array(xi, dtype=float), np.array(d_hat, dtype=float)


class IntegralController:
    """The baseline: ``u = u_ref + K e + Ki z``, ``z' = C e`` (Euler over ``dt``), no observer.

    Parameters
    ----------
    model : LinearModel
    K : (m, n) ndarray
    Ki : (m, p) ndarray
    dt : float — [s] inner-loop step
    """

    def __init__(self, model: LinearModel, K: FloatArray, Ki: FloatArray, dt: float) -> None:
        self.model, self.dt = model, dt
        self.K, self.Ki = np.asarray(K, dtype=float), np.asarray(Ki, dtype=float)
        self.z = np.zeros(model.C.shape[0])
        self.d_hat = np.zeros(model.Bd.shape[1])  # none: the same interface as CHADC

    def reset(self, e: FloatArray) -> None:
        """Zero the integrals.

        Parameters
        ----------
        e : (n,) ndarray — initial error (unused)
        """
        self.z = np.zeros_like(self.z)

    def step(self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> FloatArray:
        """The input (m,): ``u_ref + K e + Ki z``; integrates the output error over the step.

        Parameters
        ----------
        x : (n,) ndarray — state
        x_ref : (n,) ndarray — the flat maps' state
        u_ref : (m,) ndarray — the flat maps' input (feed-forward)
        """
        e = np.asarray(x, dtype=float) - x_ref
        u = u_ref + self.K @ e + self.Ki @ self.z
        self.z = self.z + self.dt * (self.model.C @ e)
        return np.asarray(u)

    def linear_law(self) -> LinearLaw:
        """This controller as a :class:`LinearLaw` (no observer: zero ``Kd``, ``L``, ``Phi``,
        ``Gamma``, so ``d_hat`` stays zero)."""
        (m, n), l_dist = self.K.shape, self.d_hat.size
        return LinearLaw(
            _c(self.K),
            np.zeros((m, l_dist)),
            _c(self.Ki),
            np.zeros((l_dist, n)),
            np.zeros((l_dist, l_dist)),
            np.zeros((l_dist, n + m)),
            _c(self.model.C),
            float(self.dt),
        )

    def law_state(self) -> tuple[FloatArray, FloatArray]:
        """``(xi (l,) zeros, z (p,))``: copies of the state :class:`LinearLaw` advances."""
        return np.zeros(self.d_hat.size), _c(self.z)

    def load_law_state(self, xi: FloatArray, z: FloatArray, d_hat: FloatArray) -> None:
        """Take the state a compiled flight left, as :meth:`step` would have left it.

        Parameters
        ----------
        xi : (l,) ndarray — zeros, no observer (unused)
        z : (p,) ndarray — the output integrals
        d_hat : (l,) ndarray — zeros (unused: the estimate stays zero)
        """
        self.z = np.array(z, dtype=float)
