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

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import SingularityError
from cadc.flags import FLAG_REFERENCE_SINGULAR
from cadc.flat.flatness import flat_to_state_input, flat_to_state_input_nb
from cadc.indices import PSI, X, Y, Z
from cadc.params import QuadrotorParams

N_DERIV = 5  # value .. snap


@twin
def plan_eval(breaks, coeffs, t, sig):  # pragma: no cover - compiled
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
        """Flat outputs and derivatives at time ``t`` (compiled; see :meth:`evaluate_numpy`).

        Returns
        -------
        (4, 5) ndarray — rows x, y, z [m], psi [rad]; columns d^0..d^4/dt^k
        """
        out = np.empty((4, N_DERIV))
        plan_eval(self.breaks, self.coeffs, float(t), out)
        return out

    def evaluate_numpy(self, t: float) -> FloatArray:
        """:meth:`evaluate` in numpy (the numpy engine's; the compiled one is tested on it)."""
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


def reference_at(
    plan: Plan, t: float, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """The reference pair the inner loop follows at ``t``: the flat maps (17)-(18) of the plan.

    Plain numpy (:meth:`Plan.evaluate_numpy`): the numpy engine's reference. Where the flat
    map is singular (the plan in free fall) the reference holds the plan's position and yaw
    level at hover thrust, and the flag says so.

    Returns
    -------
    x_ref : (12,) ndarray; u_ref : (4,) ndarray; the plan's acceleration (3,) [m/s^2];
    flags : int — ``StepFlag.REFERENCE_SINGULAR`` or 0
    """
    sigma = plan.evaluate_numpy(t)
    try:
        x_ref, u_ref = flat_to_state_input(sigma, params)
        return x_ref, u_ref, sigma[0:3, 2], 0
    except SingularityError:
        x_ref = np.zeros(12)
        x_ref[[X, Y, Z]] = sigma[0:3, 0]
        x_ref[PSI] = sigma[3, 0]
        return (
            x_ref,
            np.array([params.hover_thrust, 0, 0, 0]),
            sigma[0:3, 2],  # the plan's own acceleration, so the violation metric sees it
            FLAG_REFERENCE_SINGULAR,
        )


@twin
def reference_at_nb(breaks, coeffs, t, m, g, sig, x_ref, u_ref):  # pragma: no cover - compiled
    """:func:`reference_at` into ``sig`` (4, 5), ``x_ref`` (12,), ``u_ref`` (4,); returns flags."""
    plan_eval(breaks, coeffs, t, sig)
    if flat_to_state_input_nb(sig, m, g, x_ref, u_ref):
        return 0
    for i in range(12):
        x_ref[i] = 0.0
    x_ref[X], x_ref[Y], x_ref[Z], x_ref[PSI] = sig[0, 0], sig[1, 0], sig[2, 0], sig[3, 0]
    u_ref[0], u_ref[1], u_ref[2], u_ref[3] = m * g, 0.0, 0.0, 0.0
    return FLAG_REFERENCE_SINGULAR
