"""The SDP pieces of gain synthesis that know no vehicle: LMI (50)-(51) for any linear model,
Chilali-Gahinet pole regions, the effort term, and a solve with a fallback solver (cvxpy).

:mod:`~cadc.inner.synthesis.lmi` (the quadrotor's CHADC) and
:mod:`~cadc.inner.synthesis.linear` (any system's linearisation) build on them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np

from cadc._typing import FloatArray

DEFAULT_MARGIN = 1e-6  # strict LMIs "< 0" are imposed as "<= -margin I"


def linear_chadc_lmi(
    V1: Any,
    W2: Any,
    Y1: Any,
    Y2: Any,
    A: FloatArray,
    B: FloatArray,
    Bd: FloatArray,
    C: FloatArray,
    B3: FloatArray | None,
    gamma_sq: Any,
    lam: float,
    U: FloatArray | None = None,
) -> Any:
    """LMI (50)-(51) for any linear model ``x' = A x + B u + Bd d``, ``z = C x``: the matrix of
    :func:`chadc_lmi` with the system's matrices in place of the quadrotor's.

    Block rows and columns: ``[x_n (n), d_tilde (l), Delta f (n), d_hat_2'' (k), d_dot (l),
    U-output (n), C-output (p)]``, the ``d_hat_2''`` block left out when ``B3`` is None or has
    no column (no coordinate shift feeds estimate derivatives into the model).

    Parameters
    ----------
    V1 : (n, n) — symmetric, ``V1 = W1^-1``
    W2 : (l, l) — symmetric
    Y1 : (m, n) — ``K V1``
    Y2 : (l, n) — ``W2 L``
    A, B, Bd, C : (n, n), (n, m), (n, l), (p, n) ndarray — the model
    B3 : (n, k) ndarray or None — input of the estimates' second derivatives (eq. 43)
    gamma_sq : float or cvxpy expression — gamma^2
    lam : float — lambda
    U : (n, n) ndarray, optional — linearisation-error bound (zero when omitted)

    Returns
    -------
    symmetric (3n + 2l + k + p) square ndarray or cvxpy expression
    """
    n, nd, p = A.shape[0], Bd.shape[1], C.shape[0]
    U = np.zeros((n, n)) if U is None else U
    numeric = all(isinstance(v, np.ndarray) for v in (V1, W2, Y1, Y2))
    bmat: Callable[[list[list[Any]]], Any] = np.block if numeric else cp.bmat
    z = np.zeros
    Pi1 = V1 @ A.T + A @ V1 + Y1.T @ B.T + B @ Y1
    Pi2 = -(Y2 @ Bd).T - Y2 @ Bd
    Ip, Il, In = np.eye(p), np.eye(nd), np.eye(n)
    shift = B3 is not None and B3.shape[1] > 0
    k = B3.shape[1] if B3 is not None else 0
    upper: list[list[Any]] = [
        [Pi1, Bd, In, B3, z((n, nd)), V1 @ U.T, V1 @ C.T],
        [None, Pi2, -Y2, z((nd, k)), W2, z((nd, n)), z((nd, p))],
        [None, None, -(1.0 / lam**2) * In, z((n, k)), z((n, nd)), z((n, n)), z((n, p))],
        [None, None, None, -gamma_sq * np.eye(k), z((k, nd)), z((k, n)), z((k, p))],
        [None, None, None, None, -gamma_sq * Il, z((nd, n)), z((nd, p))],
        [None, None, None, None, None, -(lam**2) * In, z((n, p))],
        [None, None, None, None, None, None, -Ip],
    ]
    if not shift:
        upper = [[b for j, b in enumerate(row) if j != 3] for i, row in enumerate(upper) if i != 3]
    size = len(upper)
    for i in range(size):
        for j in range(i):
            upper[i][j] = upper[j][i].T
    M = bmat(upper)
    return (M + M.T) / 2  # exactly symmetric, also for cvxpy's ">>"


def region_lmis(M_X: Any, X: Any, decay: float, radius: float) -> list[Any]:
    """Chilali-Gahinet LMIs placing eig(M) in {Re s <= -decay} cap {|s| <= radius}.

    ``M_X`` is ``M X`` (linear in the decision variables), ``X > 0`` the Lyapunov matrix.
    """
    n = X.shape[0]
    half = M_X + M_X.T + 2.0 * decay * X
    disc = cp.bmat([[-radius * X, M_X], [M_X.T, -radius * X]])
    return [(half + half.T) / 2 << 0, (disc + disc.T) / 2 << 0] if n else []


def effort_lmi(Y: Any, X: Any) -> tuple[Any, list[Any]]:
    """trace(T) with T >= Y X^-1 Y^T: for K = Y X^-1 it bounds trace(K X K^T), the mean squared
    feedback ``K x`` over states distributed with covariance X (the Lyapunov ellipsoid)."""
    r = Y.shape[0]
    T = cp.Variable((r, r), symmetric=True)
    E = cp.bmat([[T, Y], [Y.T, X]])
    return cp.trace(T), [(E + E.T) / 2 >> 0]


#: SCS stops after this many iterations (about 2 s on these LMIs on a 2-core machine), not
#: after a time: the 30 s clock it had made the answer, and whether it passed its check, depend
#: on the machine and its load (a search on 1 and on 2 workers then found different designs).
#: SCS is slow on these LMIs: where Clarabel fails, its answers measured stayed "inaccurate"
#: after 10^6 iterations (6 minutes), so a short try is enough.
SCS_MAX_ITERS = 5_000


def solve_sdp(problem: cp.Problem, solver: str) -> tuple[str, str]:
    """Solve with ``solver``, falling back to SCS when it errors out. -> (status, solver used).

    An "inaccurate" status is returned as is: the caller's independent check (stability and
    :func:`hinf_norm`) decides whether an inaccurate optimum is good enough, and an inaccurate
    infeasibility is reported as infeasible (SCS, slow on these LMIs, would rarely do better).
    """
    tried: list[str] = []
    for name in dict.fromkeys([solver.upper(), "SCS"]):
        tried.append(name)
        options: dict[str, Any] = {"max_iters": SCS_MAX_ITERS} if name == "SCS" else {}
        try:
            with warnings.catch_warnings():
                # cvxpy warns on inaccurate statuses; they are reported through the status.
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=name, **options)
        except cp.error.SolverError:
            continue
        if problem.status is not None:
            return str(problem.status), name
    return "solver error", "/".join(tried)


def other_solver(used: str) -> str:
    """The hint after a solver's answer failed its check: the other of Clarabel and SCS."""
    return "try solver='CLARABEL'" if "SCS" in used.upper() else "try solver='SCS'"
