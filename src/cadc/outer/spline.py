"""The per-output pieces of a B-spline MPC's QP, for any flat output.

Each flat output is a B-spline ``sigma(t0 + eps T) = N(eps)^T P`` with ``n`` control points ``P``
over the horizon ``T``. Every output of every system gets the same three pieces, which
:func:`cadc.outer.build.build_qp` (the quadrotor's x, y, z, psi) and
:class:`cadc.flatsys.mpc.FlatMpc` (any :class:`~cadc.flatsys.system.FlatSystem`) assemble:

- the initial condition (eq. 34 generalised): the first ``c`` control points from the output's
  derivatives ``0 .. c-1`` at the re-plan instant;
- the cost (21)/(33) of one output as ``P' H0 P - 2 P' G_ref r`` with ``r`` the reference at the
  quadrature nodes and at the horizon's end;
- the hull of a derivative: the control points of the ``r``-th derivative spline (in seconds),
  after knot insertion, a linear map of ``P``; by the convex-hull property a row that holds on
  them holds at every instant of the horizon.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cadc._typing import FloatArray
from cadc.flat.bspline import BSplineBasis


def initial_condition_map(basis: BSplineBasis, horizon: float, fixed: int) -> FloatArray:
    """(c, c) ``E^-1``: the first ``c = fixed`` control points from ``sigma0`` (c,).

    ``sigma0[r] = N^(r)(0) P / T^r`` for ``r < c`` (eq. 34 generalised): the basis derivatives
    at ``eps = 0`` form a lower-triangular system ``E P[:c] = sigma0``, solved here once.

    Parameters
    ----------
    basis : BSplineBasis
    horizon : float — [s] T
    fixed : int — c, the derivatives matched at a re-plan (value .. (c-1)-th)
    """
    T, c = horizon, fixed
    E = np.array([basis.evaluate(0.0, r)[:c] / T**r for r in range(c)])
    return np.linalg.inv(E)


class OutputCost(NamedTuple):
    """Cost (21)/(33) of one flat output: ``J = P' H0 P - 2 P' G_ref r + const``.

    Attributes
    ----------
    H0 : (n, n) ndarray — quadratic term
    G_ref : (n, k + 1) ndarray — linear term per reference sample
    node_times : (k + 1,) ndarray — [s] where ``r`` is sampled, relative to the re-plan time
        (the Gauss-Legendre nodes of the spans, then ``T``)
    """

    H0: FloatArray
    G_ref: FloatArray
    node_times: FloatArray


def output_cost(
    basis: BSplineBasis,
    horizon: float,
    terminal_weight: float,
    tracking_weight: float,
    acceleration_weight: float,
) -> OutputCost:
    """Eq. (21)/(33) for one output: ``Q |s(T) - r(T)|^2 + int_0^T R |s - r|^2 + S |s''|^2 dt``.

    With ``t = eps T``: ``int R |s - r|^2 dt = R T int |N' P - r|^2 d eps`` and
    ``int S |s''|^2 dt = S / T^3 P' Gram(N'') P``; the reference's part is integrated by the
    Gauss-Legendre rule with ``p + 1`` points per span (exact for ``r`` of degree ``p + 1``).

    Parameters
    ----------
    basis : BSplineBasis
    horizon : float — [s] T
    terminal_weight, tracking_weight, acceleration_weight : float — Q, R, S (scalars)
    """
    T, p = horizon, basis.degree
    wq, wr, ws = terminal_weight, tracking_weight, acceleration_weight
    N1 = basis.evaluate(1.0)
    H0 = wq * np.outer(N1, N1) + wr * T * basis.gram(0) + ws * basis.gram(2) / T**3
    nodes, weights = basis.quadrature(p + 1)
    node_times = np.concatenate([nodes * T, [T]])
    G_ref = np.column_stack(
        [wr * T * (basis.evaluate(nodes) * weights[:, None]).T, wq * N1[:, None]]
    )
    return OutputCost(H0, G_ref, node_times)


def derivative_hull(
    basis: BSplineBasis,
    horizon: float,
    order: int,
    per_span: int,
    tail: int | None = None,
    split: float = 1.0,
) -> FloatArray:
    """(m, n) map from control points ``P`` to the control points of ``d^r sigma / dt^r``
    [unit / s^r] after knot insertion.

    The ``r``-th derivative spline has degree ``p - r`` and control points
    ``D_r P / T^r`` (eq. 28); inserting ``per_span`` knots into each span that starts before
    ``split`` (``tail`` into the later ones) tightens its control polygon toward the curve.
    The curve lies in the convex hull of each span's control points, so ``a . h <= b`` on every
    row ``h`` of the result bounds ``a . sigma^(r)(t) <= b`` at every instant.

    Parameters
    ----------
    basis : BSplineBasis
    horizon : float — [s] T
    order : int — r, 0 <= r <= p
    per_span, tail : int — knots inserted per span (before / after ``split``)
    split : float — [-] fraction of the horizon where ``tail`` takes over
    """
    T, r = horizon, order
    sub = basis.derivative_basis(r)
    Dr = basis.derivative_matrix(r) / T**r
    refine = sub.insert_knots_matrix(sub.refined_knots(per_span, tail, split=split))
    return refine @ Dr
