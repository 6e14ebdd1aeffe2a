"""A planned flat-output trajectory: four B-splines held as per-span Taylor polynomials.

The MPC writes each flat output (x, y, z, psi) as a B-spline over ``[t0, t0 + T]``; for cheap
evaluation at every inner-loop step (1 kHz) the plan stores, for every non-empty knot span, the
Taylor coefficients of the four outputs in seconds. Past its end a plan holds its final position
and yaw with zero derivatives.
"""

from __future__ import annotations

from functools import lru_cache
from math import factorial
from typing import NamedTuple

import numba
import numpy as np

from cadc._typing import FloatArray

N_DERIV = 5  # value .. snap


@numba.njit(cache=True, nogil=True)
def plan_eval(breaks, coeffs, t, sig):
    """Compiled :meth:`Plan.evaluate` into ``sig`` (4, 5): Horner per derivative, no allocation."""
    S = coeffs.shape[0]
    P = coeffs.shape[1] - 1
    hold = t >= breaks[S]
    if hold:
        k = S - 1
        tau = breaks[S] - breaks[S - 1]
    else:
        k = 0
        while k < S - 1 and t >= breaks[k + 1]:
            k += 1
        tau = t - breaks[k]
        if tau < 0.0:
            tau = 0.0
    for j in range(4):
        for r in range(5):
            acc = 0.0
            if r <= P:
                for i in range(P, r - 1, -1):
                    fac = 1.0
                    for q in range(i - r + 1, i + 1):
                        fac *= q
                    acc = acc * tau + coeffs[k, i, j] * fac
            sig[j, r] = acc
        if hold:
            for r in range(1, 5):
                sig[j, r] = 0.0


@lru_cache(maxsize=16)
def _derivative_factors(degree: int) -> tuple[FloatArray, FloatArray]:
    """(5, p+1) factors ``j!/(j-r)!`` and exponents ``j - r`` (0 where j < r)."""
    fac = np.zeros((N_DERIV, degree + 1))
    expo = np.zeros((N_DERIV, degree + 1))
    for r in range(N_DERIV):
        for j in range(r, degree + 1):
            fac[r, j] = factorial(j) / factorial(j - r)
            expo[r, j] = j - r
    return fac, expo


class Plan(NamedTuple):
    """Flat-output plan from ``t0`` over ``horizon`` seconds.

    Attributes
    ----------
    t0 : float — [s] start time
    horizon : float — [s] T
    breaks : (s + 1,) ndarray — [s] absolute span boundaries, ``breaks[0] = t0``
    coeffs : (s, p + 1, 4) ndarray — Taylor coefficients per span, power, output (x, y, z, psi)
    """

    t0: float
    horizon: float
    breaks: FloatArray
    coeffs: FloatArray

    @property
    def degree(self) -> int:
        return int(self.coeffs.shape[1] - 1)

    @property
    def t_end(self) -> float:
        return float(self.breaks[-1])

    @classmethod
    def hold(cls, t0: float, horizon: float, position: FloatArray, yaw: float) -> Plan:
        """A plan that holds one position and yaw (the fallback before any plan exists)."""
        coeffs = np.zeros((1, 8, 4))
        coeffs[0, 0, 0:3] = position
        coeffs[0, 0, 3] = yaw
        return cls(
            t0=float(t0),
            horizon=float(horizon),
            breaks=np.array([t0, t0 + horizon], dtype=float),
            coeffs=coeffs,
        )

    def evaluate(self, t: float) -> FloatArray:
        """Flat outputs and derivatives at time ``t`` (compiled; see :meth:`evaluate_reference`).

        Returns
        -------
        (4, 5) ndarray — rows x, y, z [m], psi [rad]; columns d^0..d^4/dt^k
        """
        out = np.empty((4, N_DERIV))
        plan_eval(self.breaks, self.coeffs, float(t), out)
        return out

    def evaluate_reference(self, t: float) -> FloatArray:
        """:meth:`evaluate` in plain numpy (the reference the compiled one is tested against)."""
        p = self.degree
        fac, expo = _derivative_factors(p)
        if t >= self.breaks[-1]:
            k = self.coeffs.shape[0] - 1
            tau = self.breaks[-1] - self.breaks[-2]
            sigma = (fac * tau**expo) @ self.coeffs[k]
            out = np.zeros((4, N_DERIV))
            out[:, 0] = sigma[0]
            return out
        k = int(np.searchsorted(self.breaks, t, side="right") - 1)
        k = min(max(k, 0), self.coeffs.shape[0] - 1)
        tau = max(t - self.breaks[k], 0.0)
        return ((fac * tau**expo) @ self.coeffs[k]).T

    def sample(self, times: FloatArray) -> FloatArray:
        """(k, 4, 5) flat outputs at many times (vectorised over spans)."""
        return np.array([self.evaluate(float(t)) for t in np.asarray(times)])
