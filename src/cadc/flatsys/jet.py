"""Truncated Taylor series ("jets"): write a flat map once, get its time derivatives exactly.

A :class:`Jet` holds ``c[k] = f^(k)(t) / k!`` for ``k = 0 .. K``. Sums, products, quotients,
square roots and ``atan2`` of jets are the jets of the sums, products, ... of the functions
(Leibniz's rule on the normalised coefficients), so a system's flat map written in value form
(``theta = atan2(-ddx, ddy + g)``) gives the state's derivatives up to order ``K`` with no
finite differences and no hand-derived chain rules. Each operation costs ``O(K^2)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cadc._typing import FloatArray


class Jet:
    """The truncated Taylor series of a scalar function of time at one instant.

    Parameters
    ----------
    coeffs : (K + 1,) array_like — normalised coefficients ``f^(k) / k!``
    """

    __slots__ = ("c",)

    def __init__(self, coeffs: FloatArray | Sequence[float]) -> None:
        self.c = np.asarray(coeffs, dtype=float)

    @classmethod
    def from_derivatives(cls, derivatives: FloatArray | Sequence[float]) -> Jet:
        """The jet of a function whose derivatives ``f, f', ..., f^(K)`` are given (K + 1,)."""
        d = np.asarray(derivatives, dtype=float)
        return cls(d / np.array([math.factorial(k) for k in range(d.size)]))

    def derivatives(self) -> FloatArray:
        """(K + 1,) ``f, f', ..., f^(K)``."""
        return self.c * np.array([math.factorial(k) for k in range(self.c.size)])

    def derivative(self, k: int) -> float:
        """``f^(k)``, the k-th time derivative."""
        return float(self.c[k] * math.factorial(k))

    def shift(self) -> Jet:
        """The jet of ``f'`` (one order shorter)."""
        k = np.arange(1, self.c.size)
        return Jet(self.c[1:] * k)

    # ---------------------------------------------------------------- arithmetic
    def _other(self, o: Jet | float) -> FloatArray:
        if isinstance(o, Jet):
            return o.c
        out = np.zeros_like(self.c)
        out[0] = float(o)
        return out

    def __add__(self, o: Jet | float) -> Jet:
        return Jet(self.c + self._other(o))

    __radd__ = __add__

    def __sub__(self, o: Jet | float) -> Jet:
        return Jet(self.c - self._other(o))

    def __rsub__(self, o: Jet | float) -> Jet:
        return Jet(self._other(o) - self.c)

    def __neg__(self) -> Jet:
        return Jet(-self.c)

    def __mul__(self, o: Jet | float) -> Jet:
        if not isinstance(o, Jet):
            return Jet(self.c * float(o))
        K = self.c.size
        return Jet(np.array([np.dot(self.c[: k + 1], o.c[k::-1]) for k in range(K)]))

    __rmul__ = __mul__

    def __truediv__(self, o: Jet | float) -> Jet:
        if not isinstance(o, Jet):
            return Jet(self.c / float(o))
        b, a = o.c, self.c
        q = np.zeros_like(a)
        for k in range(a.size):  # a = q b  =>  q_k = (a_k - sum_{j<k} q_j b_{k-j}) / b_0
            q[k] = (a[k] - np.dot(q[:k], b[k:0:-1])) / b[0]
        return Jet(q)

    def __rtruediv__(self, o: float) -> Jet:
        return Jet(self._other(o)) / self

    def sqrt(self) -> Jet:
        """The jet of ``sqrt(f)`` (f > 0): ``s^2 = f`` solved order by order."""
        a = self.c
        s = np.zeros_like(a)
        s[0] = math.sqrt(a[0])
        for k in range(1, a.size):
            s[k] = (a[k] - np.dot(s[1:k], s[k - 1 : 0 : -1])) / (2.0 * s[0])
        return Jet(s)

    def integrate(self, value: float) -> Jet:
        """The jet of ``F`` with ``F' = self`` and ``F(t) = value`` (one order longer)."""
        k = np.arange(1, self.c.size + 1)
        return Jet(np.concatenate([[value], self.c / k]))

    def truncate(self, order: int) -> Jet:
        """The jet up to ``order``."""
        return Jet(self.c[: order + 1])


def atan2(y: Jet, x: Jet) -> Jet:
    """The jet of ``atan2(y, x)``: its derivative ``(x y' - y x') / (x^2 + y^2)``, integrated.

    Parameters
    ----------
    y, x : Jet — of the same order K
    """
    K = y.c.size - 1
    value = math.atan2(y.c[0], x.c[0])
    if K == 0:
        return Jet([value])
    y0, x0 = y.truncate(K - 1), x.truncate(K - 1)
    rate = (x0 * y.shift() - y0 * x.shift()) / (x0 * x0 + y0 * y0)
    return rate.integrate(value)


def sin_cos(theta: Jet) -> tuple[Jet, Jet]:
    """The jets of ``sin(theta)`` and ``cos(theta)``: ``s' = c theta'``, ``c' = -s theta'``
    integrated order by order.

    Parameters
    ----------
    theta : Jet
    """
    a = theta.c
    K = a.size - 1
    s, c = np.zeros(K + 1), np.zeros(K + 1)
    s[0], c[0] = math.sin(a[0]), math.cos(a[0])
    da = a[1:] * np.arange(1, K + 1)  # coefficients of theta'
    for k in range(1, K + 1):  # k s_k = sum_{j<k} c_j (theta')_{k-1-j}
        s[k] = np.dot(c[:k], da[k - 1 :: -1][:k]) / k
        c[k] = -np.dot(s[:k], da[k - 1 :: -1][:k]) / k
    return Jet(s), Jet(c)
