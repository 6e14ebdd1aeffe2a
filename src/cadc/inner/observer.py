"""The disturbance observer of eq. (38) on the error model (12), exactly discretised.

``d_hat = xi + L x``, ``xi' = -L Bd (xi + L x) - L (A x + B u)`` is linear and time-invariant, so
with ``x`` and ``u`` held over the inner-loop step (as the controller samples them) the matrix
exponential gives the exact update ``xi+ = Phi xi + Gamma [x; u]``: one small matrix-vector
product per step, stable for any step, no integration error. (RK4 would cost four evaluations
and add a truncation error for nothing.) The estimation error obeys eq. (39): with a constant
disturbance and no linearisation error, ``d~' = -L Bd d~``.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np
from scipy.linalg import expm

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import ShapeError

#: how many distinct holds :func:`_zoh` keeps per process (a campaign's designs x steps)
SHARED_HOLDS = 64
_HOLDS: OrderedDict[bytes, tuple[FloatArray, FloatArray]] = OrderedDict()
_HOLDS_LOCK = threading.Lock()


def _zoh(M: FloatArray, N: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Zero-order hold of ``xi' = M xi + N v`` over ``dt``: ``(e^{M dt}, int_0^dt e^{M s} N ds)``
    from one matrix exponential.

    Computed once per process for each distinct ``(M, N, dt)`` (the flights of a campaign
    share their designs' observers; the last :data:`SHARED_HOLDS` are kept); each call returns
    its own copies, the same numbers bit for bit.
    """
    M, N = np.asarray(M, dtype=float), np.asarray(N, dtype=float)
    key = b"|".join((repr((M.shape, N.shape, float(dt))).encode(), M.tobytes(), N.tobytes()))
    with _HOLDS_LOCK:  # threads of one worker may build observers at once
        held = _HOLDS.get(key)
        if held is None:
            held = _zoh_expm(M, N, dt)
            _HOLDS[key] = held
            while len(_HOLDS) > SHARED_HOLDS:
                _HOLDS.popitem(last=False)
        else:
            _HOLDS.move_to_end(key)
    return held[0].copy(), held[1].copy()


def _zoh_expm(M: FloatArray, N: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """:func:`_zoh` from one matrix exponential, computed."""
    n, m = M.shape[0], N.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = M
    big[:n, n:] = N
    ed = expm(big * dt)
    return ed[:n, :n], ed[:n, n:]


def discretise_observer(
    L: FloatArray, A: FloatArray, B: FloatArray, Bd: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Zero-order-hold discretisation of eq. (38).

    Returns
    -------
    Phi : (6, 6) ndarray
    Gamma : (6, 16) ndarray — acting on ``[x (12); u (4)]``
    """
    return _zoh(-L @ Bd, np.hstack([-L @ Bd @ L - L @ A, -L @ B]), dt)


def discretise_mismatch(L: FloatArray, Bd: FloatArray, dt: float) -> FloatArray:
    """(6, 3) zero-order-hold input matrix of a correction ``delta`` (3,) [m/s^2] to the model's
    velocity rows in eq. (38): ``xi' = ... - L Bd [delta; 0]`` (the envelope law's exact rows,
    :func:`cadc.inner.envelope.observer_mismatch`)."""
    return _zoh(-L @ Bd, -L @ Bd[:, 0:3], dt)[1]


class DisturbanceObserver:
    """Eq. (38), stepped at the inner-loop rate.

    Parameters
    ----------
    L : (6, 12) ndarray — observer gain
    A, B, Bd : hover linearisation (12, 12), (12, 4), (12, 6)
    dt : float — [s] step
    """

    def __init__(
        self, L: FloatArray, A: FloatArray, B: FloatArray, Bd: FloatArray, dt: float
    ) -> None:
        L = np.asarray(L, dtype=float)
        if L.shape != (6, 12):
            raise ShapeError(f"L: expected (6, 12), got {L.shape}")
        self.L = L
        self.Phi, self.Gamma = discretise_observer(L, A, B, Bd, dt)
        self.Gamma_d = discretise_mismatch(L, Bd, dt)
        self.xi = np.zeros(6)
        self._xu = np.zeros(16)

    def reset(self, x_e: FloatArray, d_hat: FloatArray | None = None) -> None:
        """Start so that the estimate is ``d_hat`` (zero by default) at the error ``x_e``."""
        d0 = np.zeros(6) if d_hat is None else np.asarray(d_hat, dtype=float)
        self.xi = d0 - self.L @ x_e

    def estimate(self, x_e: FloatArray) -> FloatArray:
        """(6,) current estimate ``d_hat = xi + L x_e`` [m/s^2, rad/s^2]."""
        return self.xi + self.L @ x_e

    def step(self, x_e: FloatArray, u_fb: FloatArray) -> None:
        """Advance one step with the error state (12,) and the *applied* feedback input (4,)."""
        self._xu[:12] = x_e
        self._xu[12:] = u_fb
        self.xi = self.Phi @ self.xi + self.Gamma @ self._xu

    def correct(self, mismatch: FloatArray) -> None:
        """After :meth:`step`: the model's velocity rows corrected by ``mismatch`` (3,) [m/s^2]
        held over the step (``xi += Gamma_d mismatch``, :func:`discretise_mismatch`)."""
        self.xi = self.xi + self.Gamma_d @ mismatch


@twin
def observer_estimate_nb(xi, L, x_e, d_hat):  # pragma: no cover - compiled
    """:meth:`DisturbanceObserver.estimate` into ``d_hat`` (6,)."""
    for i in range(6):
        acc = xi[i]
        for j in range(12):
            acc += L[i, j] * x_e[j]
        d_hat[i] = acc


@twin
def observer_step_nb(Phi, Gamma, xi, x_e, u_fb, work):  # pragma: no cover - compiled
    """:meth:`DisturbanceObserver.step`: ``xi <- Phi xi + Gamma [x_e; u_fb]`` in place.

    ``work`` (6,).
    """
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += Phi[i, j] * xi[j]
        for j in range(12):
            acc += Gamma[i, j] * x_e[j]
        for j in range(4):
            acc += Gamma[i, 12 + j] * u_fb[j]
        work[i] = acc
    for i in range(6):
        xi[i] = work[i]


@twin
def observer_correct_nb(Gamma_d, xi, mismatch):  # pragma: no cover - compiled
    """The ``mismatch`` (3,) term of :meth:`DisturbanceObserver.step`: ``xi += Gamma_d delta``."""
    for i in range(6):
        xi[i] += (
            Gamma_d[i, 0] * mismatch[0] + Gamma_d[i, 1] * mismatch[1] + Gamma_d[i, 2] * mismatch[2]
        )
