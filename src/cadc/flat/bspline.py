"""B-spline bases of any degree and knot vector (section 4.3, eqs. 24-29).

Basis functions follow the Cox-de Boor recursion with the half-open convention
``N_{i,0}(eps) = 1`` on ``xi_i <= eps < xi_{i+1}`` and, at ``eps = 1``, on the last non-empty span
(docs/guide/paper.md, erratum 5; the paper prints open intervals). Derivatives use the derivative
spline: the r-th
derivative of ``sum_i N_{i,p} P_i`` is the degree ``p - r`` spline on ``knots[r:-r]`` with control
points ``D_r P`` (Remark 2: a zero knot difference gives a zero quotient).
"""

from __future__ import annotations

from functools import cached_property
from math import factorial

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError


class BSplineBasis:
    """The ``n`` B-spline basis functions of degree ``p`` on a clamped knot vector over [0, 1].

    Parameters
    ----------
    degree : int — polynomial degree ``p`` (mu in the paper)
    knots : (m,) array_like — non-decreasing knot vector, ``m = n + p + 1``
    """

    def __init__(self, degree: int, knots: FloatArray | list[float] | tuple[float, ...]) -> None:
        knots = np.asarray(knots, dtype=float)
        if degree < 0:
            raise ConfigError(f"degree must be >= 0, got {degree}")
        if knots.ndim != 1 or knots.size < 2 * (degree + 1):
            raise ConfigError(
                f"expected at least {2 * (degree + 1)} knots for degree {degree}, got {knots.size}"
            )
        if np.any(np.diff(knots) < 0) or not np.all(np.isfinite(knots)):
            raise ConfigError("knots must be finite and non-decreasing")
        self.degree = int(degree)
        self.knots = knots
        self.n = knots.size - degree - 1

    @classmethod
    def clamped(cls, degree: int, interior: FloatArray | tuple[float, ...]) -> BSplineBasis:
        """Eq. (25): ``[0]*(p+1) + interior + [1]*(p+1)``."""
        interior = np.asarray(interior, dtype=float)
        knots = np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])
        return cls(degree, knots)

    # ------------------------------------------------------------------ evaluation
    @cached_property
    def spans(self) -> FloatArray:
        """(s + 1,) distinct breakpoints: the non-empty knot spans are [spans[k], spans[k+1])."""
        return np.unique(self.knots[self.degree : self.n + 1])

    def _span_index(self, eps: float) -> int:
        """Index i with ``knots[i] <= eps < knots[i+1]``; the last non-empty span at the end."""
        t = self.knots
        if eps >= t[self.n]:
            i = self.n - 1
            while t[i + 1] <= t[i]:
                i -= 1
            return i
        return int(np.searchsorted(t, eps, side="right") - 1)

    def _values(self, eps: float) -> FloatArray:
        """(n,) basis values at one point (Cox-de Boor, half-open)."""
        p, t = self.degree, self.knots
        eps = min(max(float(eps), t[p]), t[self.n])
        i = self._span_index(eps)
        # N_{i,0} = 1, then raise the degree (Piegl & Tiller A2.2)
        local = np.zeros(p + 1)
        local[0] = 1.0
        left = np.zeros(p + 1)
        right = np.zeros(p + 1)
        for j in range(1, p + 1):
            left[j] = eps - t[i + 1 - j]
            right[j] = t[i + j] - eps
            saved = 0.0
            for r in range(j):
                denom = right[r + 1] + left[j - r]
                temp = local[r] / denom if denom != 0.0 else 0.0
                local[r] = saved + right[r + 1] * temp
                saved = left[j - r] * temp
            local[j] = saved
        out = np.zeros(self.n)
        out[i - p : i + 1] = local
        return out

    def derivative_matrix(self, r: int) -> FloatArray:
        """(n - r, n) map from control points to those of the r-th derivative spline.

        The derivative spline has degree ``p - r`` and knots ``knots[r:-r]`` (in eps units).
        """
        if r < 0 or r > self.degree:
            raise ConfigError(f"derivative order must be in 0..{self.degree}, got {r}")
        D = np.eye(self.n)
        p, t = self.degree, self.knots
        for k in range(1, r + 1):
            deg = p - k + 1  # degree of the spline being differentiated
            m = D.shape[0]
            step = np.zeros((m - 1, m))
            for i in range(m - 1):
                span = t[i + deg + k] - t[i + k]
                if span > 0.0:
                    step[i, i] = -deg / span
                    step[i, i + 1] = deg / span
            D = step @ D
        return D

    def derivative_basis(self, r: int) -> BSplineBasis:
        """The basis of the r-th derivative spline (degree p - r, knots[r:-r])."""
        if r == 0:
            return self
        return BSplineBasis(self.degree - r, self.knots[r:-r])

    def evaluate(self, eps: float | FloatArray, derivative: int = 0) -> FloatArray:
        """Basis functions (or their eps-derivatives) at ``eps``.

        Parameters
        ----------
        eps : float or (k,) array — normalised time in [0, 1]
        derivative : int — order r (0 <= r <= p)

        Returns
        -------
        (n,) ndarray for a scalar ``eps``, else (k, n)
        """
        scalar = np.ndim(eps) == 0
        pts = np.atleast_1d(np.asarray(eps, dtype=float))
        if derivative == 0:
            rows = np.array([self._values(e) for e in pts])
        else:
            sub = self.derivative_basis(derivative)
            D = self.derivative_matrix(derivative)
            rows = np.array([sub._values(e) for e in pts]) @ D
        return rows[0] if scalar else rows

    # ------------------------------------------------------------------ integrals
    def quadrature(self, points_per_span: int) -> tuple[FloatArray, FloatArray]:
        """Gauss-Legendre nodes and weights on each non-empty span of [0, 1].

        Exact for piecewise polynomials of degree ``2 * points_per_span - 1``.
        """
        x, w = np.polynomial.legendre.leggauss(points_per_span)
        nodes, weights = [], []
        for a, b in zip(self.spans[:-1], self.spans[1:], strict=True):
            nodes.append(0.5 * (b - a) * x + 0.5 * (a + b))
            weights.append(0.5 * (b - a) * w)
        return np.concatenate(nodes), np.concatenate(weights)

    def gram(self, derivative: int = 0) -> FloatArray:
        """(n, n) ``int_0^1 N^(r)(eps) N^(r)(eps)^T d eps``, exact (Gauss-Legendre per span)."""
        q = max(self.degree - derivative + 1, 1)
        nodes, weights = self.quadrature(q)
        Nr = self.evaluate(nodes, derivative)
        return (Nr * weights[:, None]).T @ Nr

    # ------------------------------------------------------------------ refinement
    def insert_knots_matrix(self, new_knots: FloatArray | list[float]) -> FloatArray:
        """(n + k, n) map from control points to those after inserting ``k`` knots (Boehm).

        The refined control polygon describes the same curve; it converges to the curve as
        knots are added, which tightens the convex-hull bound used for the constraints.
        """
        p = self.degree
        t = self.knots.copy()
        M = np.eye(self.n)
        for u in np.sort(np.asarray(new_knots, dtype=float)):
            m = M.shape[0]
            k = int(np.searchsorted(t, u, side="right") - 1)
            k = min(k, m - 1)
            step = np.zeros((m + 1, m))
            for i in range(m + 1):
                if i <= k - p:
                    step[i, i] = 1.0
                elif i >= k + 1:
                    step[i, i - 1] = 1.0
                else:
                    denom = t[i + p] - t[i]
                    alpha = (u - t[i]) / denom if denom > 0.0 else 0.0
                    step[i, i] = alpha
                    step[i, i - 1] = 1.0 - alpha
            M = step @ M
            t = np.insert(t, k + 1, u)
        return M

    def refined_knots(
        self, per_span: int, tail: int | None = None, split: float = 1.0
    ) -> FloatArray:
        """Knots that split each non-empty span into equal pieces.

        Spans that start before ``split`` get ``per_span`` new knots, later ones ``tail``
        (default ``per_span``).
        """
        tail = per_span if tail is None else tail
        out = []
        for a, b in zip(self.spans[:-1], self.spans[1:], strict=True):
            k = per_span if a < split else tail
            out.extend(a + (b - a) * np.arange(1, k + 1) / (k + 1))
        return np.asarray(out, dtype=float)

    # ------------------------------------------------------------------ piecewise polynomial
    def taylor_matrix(self, horizon: float) -> FloatArray:
        """(s, p + 1, n) map from control points to per-span Taylor coefficients in seconds.

        For span k starting at ``eps_k``, the curve is ``sum_j c[k, j] (t - t0 - eps_k T)^j``
        with ``c[k, j] = (d^j/dt^j C)(eps_k^+) / j!`` and ``d/dt = (1/T) d/deps`` (eq. 28).
        """
        p = self.degree
        starts = self.spans[:-1]
        out = np.zeros((starts.size, p + 1, self.n))
        for j in range(p + 1):
            rows = self.evaluate(starts, j)  # right limits (half-open spans)
            out[:, j, :] = rows / (factorial(j) * horizon**j)
        return out
