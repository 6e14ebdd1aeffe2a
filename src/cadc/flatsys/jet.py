"""Truncated Taylor series ("jets"): write a flat map once, get its time derivatives exactly.

A :class:`Jet` holds ``c[k] = f^(k)(t) / k!`` for ``k = 0 .. K``. Sums, products, quotients,
square roots and ``atan2`` of jets are the jets of the sums, products, ... of the functions
(Leibniz's rule on the normalised coefficients), so a system's flat map written in value form
(``theta = atan2(-ddx, ddy + g)``) gives the state's derivatives up to order ``K`` with no
finite differences and no hand-derived chain rules. Each operation costs ``O(K^2)``.

The coefficients may carry trailing axes, ``c`` of shape ``(K + 1, N)``: ``N`` instants at once
(the compiled engine, :mod:`cadc.sim.flatsys_numba`, evaluates a system's flat map for all the
inner steps of a re-plan segment in one call this way). Every operation acts on each instant
alone; a one-dimensional jet takes the same scalar path, with the same numbers, as before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cadc._typing import FloatArray


def _col(v: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``v`` (K + 1,) shaped to broadcast along the first axis of ``like`` (K + 1, ...)."""
    return v.reshape(v.shape + (1,) * (like.ndim - 1))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sum_i a[i] b[i]`` over the first axis (per instant where there are trailing axes)."""
    if a.ndim == 1:
        return np.dot(a, b)
    return np.einsum("i...,i...->...", a, b)


def _factorials(like: np.ndarray) -> np.ndarray:
    return _col(np.array([math.factorial(k) for k in range(like.shape[0])]), like)


class Jet:
    """The truncated Taylor series of a scalar function of time at one instant.

    Parameters
    ----------
    coeffs : (K + 1,) or (K + 1, N) array_like — normalised coefficients ``f^(k) / k!`` (of
        ``N`` instants with a trailing axis)
    """

    __slots__ = ("c",)

    def __init__(self, coeffs: FloatArray | Sequence[float]) -> None:
        self.c = np.asarray(coeffs, dtype=float)

    @classmethod
    def from_derivatives(cls, derivatives: FloatArray | Sequence[float]) -> Jet:
        """The jet of a function whose derivatives ``f, f', ..., f^(K)`` are given (K + 1, ...)."""
        d = np.asarray(derivatives, dtype=float)
        return cls(d / _factorials(d))

    def derivatives(self) -> FloatArray:
        """(K + 1, ...) ``f, f', ..., f^(K)``."""
        return self.c * _factorials(self.c)

    def derivative(self, k: int) -> float:
        """``f^(k)``, the k-th time derivative (of a one-dimensional jet)."""
        return float(self.c[k] * math.factorial(k))

    def shift(self) -> Jet:
        """The jet of ``f'`` (one order shorter)."""
        k = np.arange(1, self.c.shape[0])
        return Jet(self.c[1:] * _col(k, self.c))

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
        K = self.c.shape[0]
        return Jet(np.array([_dot(self.c[: k + 1], o.c[k::-1]) for k in range(K)]))

    __rmul__ = __mul__

    def __truediv__(self, o: Jet | float) -> Jet:
        if not isinstance(o, Jet):
            return Jet(self.c / float(o))
        b, a = o.c, self.c
        q = np.zeros_like(a)
        for k in range(a.shape[0]):  # a = q b  =>  q_k = (a_k - sum_{j<k} q_j b_{k-j}) / b_0
            q[k] = (a[k] - _dot(q[:k], b[k:0:-1])) / b[0]
        return Jet(q)

    def __rtruediv__(self, o: float) -> Jet:
        return Jet(self._other(o)) / self

    def sqrt(self) -> Jet:
        """The jet of ``sqrt(f)`` (f > 0): ``s^2 = f`` solved order by order."""
        a = self.c
        s = np.zeros_like(a)
        s[0] = math.sqrt(a[0]) if a.ndim == 1 else np.sqrt(a[0])
        for k in range(1, a.shape[0]):
            s[k] = (a[k] - _dot(s[1:k], s[k - 1 : 0 : -1])) / (2.0 * s[0])
        return Jet(s)

    def integrate(self, value: float | FloatArray) -> Jet:
        """The jet of ``F`` with ``F' = self`` and ``F(t) = value`` (one order longer; ``value``
        of the trailing shape, a float for a one-dimensional jet)."""
        k = np.arange(1, self.c.shape[0] + 1)
        first = np.reshape(value, (1, *self.c.shape[1:]))
        return Jet(np.concatenate([first, self.c / _col(k, self.c)]))

    def truncate(self, order: int) -> Jet:
        """The jet up to ``order``."""
        return Jet(self.c[: order + 1])


def atan2(y: Jet, x: Jet) -> Jet:
    """The jet of ``atan2(y, x)``: its derivative ``(x y' - y x') / (x^2 + y^2)``, integrated.

    Parameters
    ----------
    y, x : Jet — of the same order K
    """
    K = y.c.shape[0] - 1
    value = math.atan2(y.c[0], x.c[0]) if y.c.ndim == 1 else np.arctan2(y.c[0], x.c[0])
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
    K = a.shape[0] - 1
    s, c = np.zeros_like(a), np.zeros_like(a)
    if a.ndim == 1:
        s[0], c[0] = math.sin(a[0]), math.cos(a[0])
    else:
        s[0], c[0] = np.sin(a[0]), np.cos(a[0])
    da = a[1:] * _col(np.arange(1, K + 1), a)  # coefficients of theta'
    for k in range(1, K + 1):  # k s_k = sum_{j<k} c_j (theta')_{k-1-j}
        s[k] = _dot(c[:k], da[k - 1 :: -1][:k]) / k
        c[k] = -_dot(s[:k], da[k - 1 :: -1][:k]) / k
    return Jet(s), Jet(c)
