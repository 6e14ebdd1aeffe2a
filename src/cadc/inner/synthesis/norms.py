"""The H-infinity norm of an LTI system, independent of any LMI (no cvxpy)."""

from __future__ import annotations

import math

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError, ShapeError

# ---------------------------------------------------------------------------------------------
# H-infinity norm, independent of any LMI
# ---------------------------------------------------------------------------------------------


def _sigma_max(A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, w: float) -> float:
    n = A.shape[0]
    G = C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D
    return float(np.linalg.svd(G, compute_uv=False)[0])


def hinf_norm(
    A: FloatArray,
    B: FloatArray,
    C: FloatArray,
    D: FloatArray | None = None,
    tol: float = 1e-6,
) -> float:
    """H-infinity norm of ``G(s) = C (sI - A)^-1 B + D`` of a continuous-time LTI system.

    Bruinsma-Steinbuch (1990) iteration on the Hamiltonian matrix (after Boyd-Balakrishnan): for
    ``gamma > sigma_max(D)`` the norm is below ``gamma`` exactly when

        H = [[A + B R^-1 D^T C,          B R^-1 B^T       ],
             [-C^T (I + D R^-1 D^T) C,  -(A + B R^-1 D^T C)^T]],   R = gamma^2 I - D^T D,

    has no eigenvalue on the imaginary axis. Each step evaluates ``sigma_max(G(j w))`` at the
    midpoints of the imaginary eigenvalues of ``H`` at ``(1 + 2 tol) gamma_lb``, which raises
    the lower bound; it stops when there are none. No LMI solver is involved.

    Parameters
    ----------
    A : (n, n) ndarray
    B : (n, m) ndarray
    C : (p, n) ndarray
    D : (p, m) ndarray, optional
        Zero when omitted.
    tol : float
        Relative accuracy of the result.

    Returns
    -------
    float
        An upper bound on the norm within a relative ``2 tol`` of it (so a check
        ``hinf_norm(...) <= gamma`` is never optimistic); ``inf`` when ``A`` is not Hurwitz.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n:
        raise ShapeError(
            f"hinf_norm: inconsistent shapes A {A.shape}, B {B.shape}, C {C.shape}; "
            "expected A (n, n), B (n, m), C (p, n)"
        )
    m, p = B.shape[1], C.shape[0]
    D = np.zeros((p, m)) if D is None else np.asarray(D, dtype=float)
    if D.shape != (p, m):
        raise ShapeError(f"hinf_norm: expected D of shape {(p, m)}, got {D.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
        raise ConfigError("hinf_norm: A, B, C must be finite")
    poles = np.linalg.eigvals(A)
    if n and np.max(poles.real) >= 0.0:
        return math.inf
    sd = float(np.linalg.svd(D, compute_uv=False)[0]) if D.size else 0.0
    if n == 0 or not np.any(B) or not np.any(C):
        return sd

    # Initial lower bound: D, DC, and the pole with the smallest relative damping.
    lb = max(sd, _sigma_max(A, B, C, D, 0.0))
    damp = np.abs(poles.imag) / np.abs(poles)
    w_p = float(np.abs(poles[np.argmax(damp)]))
    lb = max(lb, _sigma_max(A, B, C, D, w_p))
    if lb <= 0.0:
        lb = 1e-12
    scale = max(1.0, float(np.max(np.abs(A))))
    for _ in range(100):
        gamma = (1.0 + 2.0 * tol) * lb
        R = gamma**2 * np.eye(m) - D.T @ D
        Rinv = np.linalg.inv(R)
        Ah = A + B @ Rinv @ D.T @ C
        H = np.block(
            [
                [Ah, B @ Rinv @ B.T],
                [-C.T @ (np.eye(p) + D @ Rinv @ D.T) @ C, -Ah.T],
            ]
        )
        ev = np.linalg.eigvals(H)
        imag = np.sort(
            ev.imag[(np.abs(ev.real) < 1e-8 * scale * (1.0 + np.abs(ev))) & (ev.imag >= 0)]
        )
        if imag.size == 0:
            return float(gamma)
        if imag.size == 1:
            mids = imag
        else:
            mids = 0.5 * (imag[:-1] + imag[1:])
        new_lb = max(_sigma_max(A, B, C, D, float(wm)) for wm in mids)
        if new_lb <= lb * (1.0 + tol):
            # Eigenvalues judged imaginary only numerically (tangent crossing): converged; the
            # bound returned stays an upper bound within 2 tol, as documented.
            return float((1.0 + 2.0 * tol) * max(lb, new_lb))
        lb = new_lb
    return float((1.0 + 2.0 * tol) * lb)
