"""Theorem 5.1 for any system's linearisation: K and L from LMI (50)-(51), checked afterwards.

The quadrotor's :func:`~cadc.inner.synthesis.lmi.synthesize_chadc` solves the same LMI on its
hover linearisation (with the coordinate shift's ``B3``); this one takes the matrices of a
:class:`~cadc.flatsys.system.LinearModel`-like object (``A, B, Bd, C``), uses the same
regularisation (least effort within pole regions, :func:`~cadc.inner.synthesis.lmi.effort_lmi`,
:func:`~cadc.inner.synthesis.lmi.region_lmis`) and the same independent check (Hurwitz, then the
H-infinity norm of eqs. 46-48 by :func:`~cadc.inner.synthesis.norms.hinf_norm`, no LMI).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import cvxpy as cp
import numpy as np

from cadc._typing import FloatArray
from cadc.errors import SynthesisError
from cadc.inner.synthesis.norms import hinf_norm
from cadc.inner.synthesis.sdp import (
    DEFAULT_MARGIN,
    effort_lmi,
    linear_chadc_lmi,
    other_solver,
    region_lmis,
    solve_sdp,
)

#: relative slack of the check that the poles lie in their regions (solver tolerance)
REGION_TOL = 1e-3


class LinearModelLike(Protocol):
    @property
    def A(self) -> FloatArray: ...

    @property
    def B(self) -> FloatArray: ...

    @property
    def Bd(self) -> FloatArray: ...

    @property
    def C(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class LinearChadcGains:
    """Gains of Theorem 5.1 for a linear model, with what the check measured.

    Attributes
    ----------
    K : (m, n) ndarray — feedback ``u = K x``
    L : (l, n) ndarray — observer gain of eq. (38)
    gamma : float — the requested H-infinity level
    hinf_norm : float — achieved, from ``d_dot`` to ``C x`` of eqs. (46)-(48) with ``B3 = 0``
    controller_poles, observer_poles : ndarray — eig(A + B K), eig(-L Bd)
    """

    K: FloatArray
    L: FloatArray
    gamma: float
    hinf_norm: float
    controller_poles: FloatArray
    observer_poles: FloatArray


def synthesize_linear_chadc(
    model: LinearModelLike,
    gamma: float = 1.0,
    lam: float = 0.5,
    *,
    decay: float = 0.5,
    radius: float = 8.0,
    observer_decay: float = 0.5,
    observer_radius: float = 6.0,
    solver: str = "CLARABEL",
    margin: float = DEFAULT_MARGIN,
) -> LinearChadcGains:
    """Solve LMI (50)-(51) with ``U = 0`` and no ``B3`` for ``model``'s ``A, B, Bd, C``.

    Decision variables ``V1 > 0`` (n, n), ``W2 > 0`` (l, l), ``Y1`` (m, n), ``Y2d`` (l, l) with
    ``Y2 = Y2d Bd^T`` (the observer reads the rows the disturbance enters); ``K = Y1 V1^-1``,
    ``L = W2^-1 Y2``. Among the solutions the one of least effort ``trace(K V1 K^T) +
    trace(Y2d^T W2^-1 Y2d)`` with ``eig(A + BK)`` in ``{Re <= -decay, |s| <= radius}`` and
    ``eig(-L Bd)`` in ``{Re <= -observer_decay, |s| <= observer_radius}``.

    Parameters
    ----------
    model : object with A (n, n), B (n, m), Bd (n, l), C (p, n)
    gamma : float — H-infinity level of eq. (49)
    lam : float — lambda of Theorem 5.1
    decay, radius : float — [1/s] controller pole region
    observer_decay, observer_radius : float — [1/s] observer pole region
    solver : str — cvxpy SDP solver (SCS tried when it fails)
    margin : float — strictness margin of the LMIs

    Raises
    ------
    SynthesisError
        The LMIs have no solution, or the solution fails the independent check.
    """
    A, B, Bd, C = (np.asarray(getattr(model, k), dtype=float) for k in ("A", "B", "Bd", "C"))
    n, m, nd = A.shape[0], B.shape[1], Bd.shape[1]
    V1 = cp.Variable((n, n), symmetric=True)
    Y1 = cp.Variable((m, n))
    W2 = cp.Variable((nd, nd), symmetric=True)
    Y2d = cp.Variable((nd, nd))
    Y2 = Y2d @ Bd.T
    M = linear_chadc_lmi(V1, W2, Y1, Y2, A, B, Bd, C, None, gamma**2, lam)
    constraints: list[Any] = [
        M << -margin * np.eye(M.shape[0]),
        V1 >> margin * np.eye(n),
        W2 >> margin * np.eye(nd),
    ]
    constraints += region_lmis(A @ V1 + B @ Y1, V1, decay, radius)
    constraints += region_lmis((-Y2 @ Bd).T, W2, observer_decay, observer_radius)
    effort, more = effort_lmi(Y1, V1)
    observer_effort, more2 = effort_lmi(Y2d.T, W2)
    problem = cp.Problem(cp.Minimize(effort + observer_effort), constraints + more + more2)
    status, used = solve_sdp(problem, solver.upper())
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"LMI (50) has no solution for gamma = {gamma:g}, lam = {lam:g} within the pole "
            f"regions (controller Re <= -{decay:g}, |s| <= {radius:g}; observer "
            f"Re <= -{observer_decay:g}, |s| <= {observer_radius:g}); solver {used} returned "
            f"'{status}'. Increase gamma, decrease lam or widen the regions."
        )
    K = np.linalg.solve(np.asarray(V1.value), np.asarray(Y1.value).T).T
    L = np.linalg.solve(np.asarray(W2.value), np.asarray(Y2d.value)) @ Bd.T
    Abar, Bbar, Cbar = closed_loop_linear(A, B, Bd, C, K, L)
    ctrl, obs = np.linalg.eigvals(A + B @ K), np.linalg.eigvals(-L @ Bd)
    if ctrl.real.max() >= 0.0 or obs.real.max() >= 0.0:
        raise SynthesisError(
            f"solver {used} ({status}) returned gains that are not stabilising; "
            f"{other_solver(used)} or a larger gamma"
        )
    for name, poles, dec, rad in (
        ("A + BK", ctrl, decay, radius),
        ("-L Bd", obs, observer_decay, observer_radius),
    ):
        if poles.real.max() > -dec * (1.0 - REGION_TOL) or np.abs(poles).max() > rad * (
            1.0 + REGION_TOL
        ):
            raise SynthesisError(
                f"solver {used} ({status}) returned eig({name}) outside its region "
                f"(max Re {poles.real.max():.3g}, max |s| {np.abs(poles).max():.3g}); the "
                f"solution is inaccurate: {other_solver(used)}, or widen the region"
            )
    norm = hinf_norm(Abar, Bbar, Cbar)
    if not norm <= gamma * (1.0 + 1e-6):
        raise SynthesisError(
            f"solver {used} ({status}): achieved H-infinity norm {norm:.4g} > gamma = "
            f"{gamma:g}; {other_solver(used)} or a larger gamma"
        )
    return LinearChadcGains(K, L, float(gamma), float(norm), ctrl, obs)


def closed_loop_linear(
    A: FloatArray, B: FloatArray, Bd: FloatArray, C: FloatArray, K: FloatArray, L: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs. (46)-(48) with ``B3 = 0``: state ``[x (n), d_tilde (l)]``, input ``d_dot`` (l),
    output ``C x``: ``Abar = [[A + B K, Bd], [0, -L Bd]]``, ``Bbar = [[0], [I]]``,
    ``Cbar = [C, 0]``.

    Parameters
    ----------
    A, B, Bd, C : (n, n), (n, m), (n, l), (p, n) ndarray
    K : (m, n) ndarray
    L : (l, n) ndarray
    """
    n, nd = A.shape[0], Bd.shape[1]
    Abar = np.block([[A + B @ K, Bd], [np.zeros((nd, n)), -L @ Bd]])
    Bbar = np.vstack([np.zeros((n, nd)), np.eye(nd)])
    Cbar = np.hstack([C, np.zeros((C.shape[0], nd))])
    return Abar, Bbar, Cbar
