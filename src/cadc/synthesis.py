"""Gain synthesis for the inner loop: Theorem 5.1 (CHADC) and the integral H-infinity baseline.

The composite hierarchical anti-disturbance controller (CHADC) of section 5 needs a state-feedback
gain ``K`` (4, 12) and a disturbance-observer gain ``L`` (6, 12). They come from LMI (50)-(51) of
Theorem 5.1, solved with cvxpy, regularised by a pole region (SPEC §4.6, see
:func:`synthesize_chadc`) and then checked independently: closed-loop stability and the
H-infinity norm of eqs. (46)-(48), computed by :func:`hinf_norm` (Hamiltonian iteration, no LMI).

The baseline of SPEC §4.8 is a state-feedback H-infinity gain on the error model augmented with the
integrals of the x, y, z, psi errors (:func:`synthesize_integral_hinf`).

Gains are saved to and loaded from small TOML files (:func:`save_gains`, :func:`load_gains`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np
import tomli_w

from cadc._typing import FloatArray
from cadc.errors import ConfigError, SynthesisError, finite_matrix
from cadc.indices import DPHI, DTHETA, DX, DY
from cadc.models import hover_linearisation, output_matrix
from cadc.params import QuadrotorParams

__all__ = [
    "PAPER_K",
    "PAPER_L",
    "ChadcGains",
    "IntegralHinfGains",
    "chadc_lmi",
    "closed_loop_chadc",
    "corrected_B3",
    "format_report",
    "hinf_norm",
    "integral_augmentation",
    "load_gains",
    "paper_gains",
    "save_gains",
    "synthesize_chadc",
    "synthesize_integral_hinf",
]

# ---------------------------------------------------------------------------------------------
# The paper's gains (SPEC §5)
# ---------------------------------------------------------------------------------------------


def _readonly(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


PAPER_K: FloatArray = _readonly(
    np.array(
        [
            [0, 0, 8.66, 0, 0, 3.76, 0, 0, 0, 0, 0, 0],
            [0, -66.5, 0, 0, -44.5, 0, -154, 0, 0, -15.4, 0, 0],
            [66.5, 0, 0, 44.5, 0, 0, 0, -154, 0, 0, -15.4, 0],
            [0, 0, 0, 0, 0, 0, 0, 0, -15.8, 0, 0, -2.37],
        ]
    )
)
"""(4, 12) the paper's feedback gain K (SPEC §5), columns in state order."""

_PAPER_LA = np.array(
    [
        [0.8690, 0, 0],
        [0, 0.8690, 0],
        [0, 0, 0.8585],
        [0, -0.0024, 0],
        [0.0024, 0, 0],
        [0, 0, 0],
    ]
)
_PAPER_LB = np.array(
    [
        [0, 0.0464, 0],
        [-0.0464, 0, 0],
        [0, 0, 0],
        [5.0085, 0, 0],
        [0, 5.0085, 0],
        [0, 0, 4.8207],
    ]
)
PAPER_L: FloatArray = _readonly(
    np.hstack([np.zeros((6, 3)), _PAPER_LA, np.zeros((6, 3)), _PAPER_LB])
)
"""(6, 12) the paper's observer gain L = [0 | La | 0 | Lb] (SPEC §5), rows in disturbance order."""

# Default pole regions (Chilali-Gahinet LMI regions), chosen from the paper's printed design:
# its slowest controller pole has real part -1.185 and its fastest modulus 10.3; its observer
# eigenvalues are 0.87 (translational) and 5.0 (rotational).
DEFAULT_DECAY = 1.0  # [1/s] Re(eig(A + BK)) <= -DEFAULT_DECAY
DEFAULT_RADIUS = 12.0  # [1/s] |eig(A + BK)| <= DEFAULT_RADIUS
DEFAULT_OBSERVER_DECAY = 0.5  # [1/s] Re(eig(-L Bd)) <= -DEFAULT_OBSERVER_DECAY
DEFAULT_OBSERVER_RADIUS = 6.0  # [1/s] |eig(-L Bd)| <= DEFAULT_OBSERVER_RADIUS
# The baseline's chains carry one more integrator and its gamma is minimised first; in CHADC's
# region that gives integral gains of 140-590. This region gives max |K| 62, integral gains 2-30.
BASELINE_DECAY = 0.5  # [1/s]
BASELINE_RADIUS = 5.0  # [1/s]
DEFAULT_MARGIN = 1e-6  # strict LMIs "< 0" are imposed as "<= -margin I"

_GAINS_FILE_VERSION = 1


# ---------------------------------------------------------------------------------------------
# Model pieces
# ---------------------------------------------------------------------------------------------


def corrected_B3(params: QuadrotorParams) -> FloatArray:
    """(12, 2) ``B3`` of eq. (43), corrected as in SPEC §4.3.

    The shifted angles give ``theta_n'' = u_theta + d_theta - (1/g) d_x''`` and
    ``phi_n'' = u_phi + d_phi + (1/g) d_y''``, so the entries sit in the ``dtheta`` and ``dphi``
    rows (the paper prints them in the ``vx``, ``vy`` rows).

    Parameters
    ----------
    params : QuadrotorParams
        Only ``gravity`` [m/s^2] is used.

    Returns
    -------
    B3 : (12, 2) ndarray
        Input matrix of the second derivatives of the mismatched disturbance estimates
        ``[d_x'', d_y'']`` [m/s^4].
    """
    B3 = np.zeros((12, 2))
    B3[DTHETA, DX] = -1.0 / params.gravity
    B3[DPHI, DY] = 1.0 / params.gravity
    return B3


def closed_loop_chadc(
    K: FloatArray, L: FloatArray, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Closed-loop augmented system of eqs. (46)-(48), with the corrected ``B3`` (SPEC §4.3).

    State ``x_bar = [x_n (12), d_tilde (6)]``, input ``d_bar = [d_hat_2'' (2), d_dot (6)]``,
    output ``z = [x, y, z, psi]``.

    Parameters
    ----------
    K : (4, 12) ndarray
        Feedback gain of eq. (44).
    L : (6, 12) ndarray
        Observer gain of eq. (38).
    params : QuadrotorParams
        Vehicle (mass and gravity enter A, B).

    Returns
    -------
    Abar : (18, 18) ndarray
        ``[[A + B K, Bd], [0, -L Bd]]``.
    Bbar : (18, 8) ndarray
        ``[[B3, 0], [0, I6]]``.
    Cm : (4, 18) ndarray
        ``[C, 0]``.
    """
    K = _check_shape("K", K, (4, 12))
    L = _check_shape("L", L, (6, 12))
    A, B, Bd = hover_linearisation(params)
    C = output_matrix()
    Abar = np.block([[A + B @ K, Bd], [np.zeros((6, 12)), -L @ Bd]])
    Bbar = np.block([[corrected_B3(params), np.zeros((12, 6))], [np.zeros((6, 2)), np.eye(6)]])
    Cm = np.hstack([C, np.zeros((4, 6))])
    return Abar, Bbar, Cm


def integral_augmentation(
    params: QuadrotorParams, integral_weight: float = 0.3
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Error model (12) augmented with the integrals of the x, y, z, psi errors (SPEC §4.8).

    State ``[x_e (12), int e (4)]`` with ``d/dt int e = C x_e``; performance output
    ``z = [x, y, z, psi, w int e]``.

    Parameters
    ----------
    params : QuadrotorParams
        Vehicle.
    integral_weight : float
        ``w`` [1/s], the weight of the integrals in ``z``.

    Returns
    -------
    Aa : (16, 16) ndarray
    Ba : (16, 4) ndarray
    Bda : (16, 6) ndarray
        Disturbance input (through ``Bd``).
    Ca : (8, 16) ndarray
        ``[[C, 0], [0, w I4]]``.
    """
    w = _positive("integral_weight", integral_weight)
    A, B, Bd = hover_linearisation(params)
    C = output_matrix()
    Aa = np.block([[A, np.zeros((12, 4))], [C, np.zeros((4, 4))]])
    Ba = np.vstack([B, np.zeros((4, 4))])
    Bda = np.vstack([Bd, np.zeros((4, 6))])
    Ca = np.block([[C, np.zeros((4, 4))], [np.zeros((4, 12)), w * np.eye(4)]])
    return Aa, Ba, Bda, Ca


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
        raise ConfigError(
            f"hinf_norm: inconsistent shapes A {A.shape}, B {B.shape}, C {C.shape}; "
            "expected A (n, n), B (n, m), C (p, n)"
        )
    m, p = B.shape[1], C.shape[0]
    D = np.zeros((p, m)) if D is None else np.asarray(D, dtype=float)
    if D.shape != (p, m):
        raise ConfigError(f"hinf_norm: expected D of shape {(p, m)}, got {D.shape}")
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


# ---------------------------------------------------------------------------------------------
# CHADC gains (Theorem 5.1)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ChadcGains:
    """Gains of the composite hierarchical anti-disturbance controller (eqs. 38, 44).

    Attributes
    ----------
    K : (4, 12) ndarray
        Feedback gain, ``u = K x_n - B_u d_hat_1`` [N, rad/s^2 per state unit].
    L : (6, 12) ndarray
        Disturbance-observer gain of eq. (38).
    gamma : float
        The H-infinity level asked for (eq. 49).
    lam : float
        lambda of Theorem 5.1.
    hinf_norm : float
        H-infinity norm from ``d_bar`` to ``z`` achieved by these gains, eqs. (46)-(48),
        computed independently of the LMI by :func:`hinf_norm`.
    controller_poles : (12,) complex ndarray
        ``eig(A + B K)`` [1/s].
    observer_poles : (6,) complex ndarray
        ``eig(-L Bd)`` [1/s].
    source : str
        ``"paper"``, ``"synthesized"`` or the path of the gains file.
    mass : float
        [kg] vehicle mass the gains were made or checked for.
    certified_gamma : float or None
        The level LMI (50) certifies (``gamma`` after a solve); ``None`` when not certified.
    V1 : (12, 12) ndarray or None
        The LMI certificate ``V1 = W1^-1`` (``Y1 = K V1``); ``None`` when not synthesized.
    W2 : (6, 6) ndarray or None
        The LMI certificate ``W2`` (``Y2 = W2 L``); ``None`` when not synthesized.
    """

    K: FloatArray
    L: FloatArray
    gamma: float
    lam: float
    hinf_norm: float
    controller_poles: np.ndarray
    observer_poles: np.ndarray
    source: str
    mass: float
    certified_gamma: float | None = None
    V1: FloatArray | None = None
    W2: FloatArray | None = None


def _evaluate_chadc(
    K: FloatArray,
    L: FloatArray,
    params: QuadrotorParams,
    *,
    gamma: float,
    lam: float,
    source: str,
    certified_gamma: float | None = None,
    certificate: tuple[FloatArray, FloatArray] | None = None,
) -> ChadcGains:
    A, B, Bd = hover_linearisation(params)
    Abar, Bbar, Cm = closed_loop_chadc(K, L, params)
    return ChadcGains(
        K=_readonly(K),
        L=_readonly(L),
        gamma=float(gamma),
        lam=float(lam),
        hinf_norm=hinf_norm(Abar, Bbar, Cm),
        controller_poles=_sorted_poles(A + B @ K),
        observer_poles=_sorted_poles(-L @ Bd),
        source=source,
        mass=float(params.mass),
        certified_gamma=certified_gamma,
        V1=None if certificate is None else _readonly(certificate[0]),
        W2=None if certificate is None else _readonly(certificate[1]),
    )


def paper_gains(params: QuadrotorParams | None = None) -> ChadcGains:
    """The paper's printed K and L (SPEC §5), evaluated for ``params``.

    They stabilise the hover linearisation for every mass; their H-infinity norm from ``d_bar``
    to ``z`` is about 0.27 for m <= 2 kg (SPEC §4.6). They do not satisfy LMI (50) with
    lambda = 2, U = 0, so ``certified_gamma`` is ``None``.

    Parameters
    ----------
    params : QuadrotorParams, optional
        Vehicle; SPEC §3 defaults when omitted.

    Returns
    -------
    ChadcGains
        With ``gamma = 0.8``, ``lam = 2.0``, ``source = "paper"``.
    """
    params = QuadrotorParams() if params is None else params
    return _evaluate_chadc(PAPER_K, PAPER_L, params, gamma=0.8, lam=2.0, source="paper")


def chadc_lmi(
    V1: Any,
    W2: Any,
    Y1: Any,
    Y2: Any,
    params: QuadrotorParams,
    gamma_sq: Any,
    lam: float,
    U: FloatArray | None = None,
) -> Any:
    """The matrix of LMI (50)-(51), symmetric by construction, (54, 54).

    Block rows and columns: ``[x_n (12), d_tilde (6), Delta f (12), d_hat_2'' (2), d_dot (6),
    U-output (12), C-output (4)]``. Works on numpy arrays (to check a solution) and on cvxpy
    expressions (to solve); ``gamma_sq`` is gamma^2 (a number or a cvxpy scalar).

    Parameters
    ----------
    V1 : (12, 12) ndarray or cvxpy expression
        Symmetric, ``V1 = W1^-1``.
    W2 : (6, 6) ndarray or cvxpy expression
        Symmetric.
    Y1 : (4, 12) ndarray or cvxpy expression
        ``Y1 = K V1``.
    Y2 : (6, 12) ndarray or cvxpy expression
        ``Y2 = W2 L``.
    params : QuadrotorParams
        Vehicle.
    gamma_sq : float or cvxpy expression
        gamma^2.
    lam : float
        lambda.
    U : (12, 12) ndarray, optional
        Linearisation-error bound of Assumption 1; zero (the paper's choice) when omitted.

    Returns
    -------
    (54, 54) ndarray or cvxpy expression
    """
    A, B, Bd = hover_linearisation(params)
    C = output_matrix()
    B3 = corrected_B3(params)
    U = np.zeros((12, 12)) if U is None else U
    numeric = all(isinstance(v, np.ndarray) for v in (V1, W2, Y1, Y2))
    bmat: Callable[[list[list[Any]]], Any] = np.block if numeric else cp.bmat
    z = np.zeros
    Pi1 = V1 @ A.T + A @ V1 + Y1.T @ B.T + B @ Y1
    Pi2 = -(Y2 @ Bd).T - Y2 @ Bd
    I2, I4, I6, I12 = np.eye(2), np.eye(4), np.eye(6), np.eye(12)
    upper: list[list[Any]] = [
        [Pi1, Bd, I12, B3, z((12, 6)), V1 @ U.T, V1 @ C.T],
        [None, Pi2, -Y2, z((6, 2)), W2, z((6, 12)), z((6, 4))],
        [None, None, -(1.0 / lam**2) * I12, z((12, 2)), z((12, 6)), z((12, 12)), z((12, 4))],
        [None, None, None, -gamma_sq * I2, z((2, 6)), z((2, 12)), z((2, 4))],
        [None, None, None, None, -gamma_sq * I6, z((6, 12)), z((6, 4))],
        [None, None, None, None, None, -(lam**2) * I12, z((12, 4))],
        [None, None, None, None, None, None, -I4],
    ]
    for i in range(7):
        for j in range(i):
            upper[i][j] = upper[j][i].T
    M = bmat(upper)
    return (M + M.T) / 2  # exactly symmetric, also for cvxpy's ">>"


def _region_lmis(M_X: Any, X: Any, decay: float, radius: float) -> list[Any]:
    """Chilali-Gahinet LMIs placing eig(M) in {Re s <= -decay} cap {|s| <= radius}.

    ``M_X`` is ``M X`` (linear in the decision variables), ``X > 0`` the Lyapunov matrix.
    """
    n = X.shape[0]
    half = M_X + M_X.T + 2.0 * decay * X
    disc = cp.bmat([[-radius * X, M_X], [M_X.T, -radius * X]])
    return [(half + half.T) / 2 << 0, (disc + disc.T) / 2 << 0] if n else []


def _effort(Y: Any, X: Any) -> tuple[Any, list[Any]]:
    """trace(T) with T >= Y X^-1 Y^T: for K = Y X^-1 it bounds trace(K X K^T), the mean squared
    feedback ``K x`` over states distributed with covariance X (the Lyapunov ellipsoid)."""
    r = Y.shape[0]
    T = cp.Variable((r, r), symmetric=True)
    E = cp.bmat([[T, Y], [Y.T, X]])
    return cp.trace(T), [(E + E.T) / 2 >> 0]


def _solve(problem: cp.Problem, solver: str) -> tuple[str, str]:
    """Solve with ``solver``, falling back to SCS when it errors out. -> (status, solver used).

    An "inaccurate" status is returned as is: the caller's independent check (stability and
    :func:`hinf_norm`) decides whether an inaccurate optimum is good enough, and an inaccurate
    infeasibility is reported as infeasible (SCS, slow on these LMIs, would rarely do better).
    """
    tried: list[str] = []
    for name in dict.fromkeys([solver.upper(), "SCS"]):
        tried.append(name)
        options: dict[str, Any] = {"time_limit_secs": 30.0} if name == "SCS" else {}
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


@functools.lru_cache(maxsize=64)
def _synthesize_chadc_cached(
    params: QuadrotorParams,
    gamma: float,
    lam: float,
    U_key: tuple[tuple[float, ...], ...] | None,
    solver: str,
    decay: float,
    radius: float,
    observer_decay: float,
    observer_radius: float,
    margin: float,
) -> ChadcGains:
    A, B, Bd = hover_linearisation(params)
    U = None if U_key is None else np.array(U_key)
    V1 = cp.Variable((12, 12), symmetric=True)
    W2 = cp.Variable((6, 6), symmetric=True)
    Y1 = cp.Variable((4, 12))
    # L reads only the rows the disturbance enters (vx, vy, vz, dphi, dtheta, dpsi), as the
    # paper's L does: elsewhere the model rows are exact kinematics (Delta f = 0 there).
    Y2d = cp.Variable((6, 6))
    Y2 = Y2d @ Bd.T
    M = chadc_lmi(V1, W2, Y1, Y2, params, gamma**2, lam, U)
    constraints = [
        M << -margin * np.eye(M.shape[0]),
        V1 >> margin * np.eye(12),
        W2 >> margin * np.eye(6),
    ]
    # Controller region with V1: eig(A V1 + B Y1) V1^-1 = eig(A + B K).
    constraints += _region_lmis(A @ V1 + B @ Y1, V1, decay, radius)
    # Observer region with W2 in the dual form: W2 (-L Bd) = -Y2 Bd, so (-L Bd)^T is placed
    # with Lyapunov matrix W2; eigenvalues are the same.
    constraints += _region_lmis((-Y2 @ Bd).T, W2, observer_decay, observer_radius)
    effort, more = _effort(Y1, V1)
    constraints += more
    observer_effort, more = _effort(Y2d.T, W2)
    constraints += more
    problem = cp.Problem(cp.Minimize(effort + observer_effort), constraints)
    status, used = _solve(problem, solver)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"LMI (50) of Theorem 5.1 has no solution for gamma = {gamma:g}, lam = {lam:g} "
            f"(mass {params.mass:g} kg) within the pole region Re <= -{decay:g}, "
            f"|s| <= {radius:g} (observer Re <= -{observer_decay:g}, |s| <= {observer_radius:g}); "
            f"solver {used} returned status '{status}'. Increase gamma, or decrease lam "
            "(with U = 0 a smaller lam weakens the linearisation-error bound), or widen the "
            "pole region."
        )
    V1v = np.asarray(V1.value)
    W2v = np.asarray(W2.value)
    K = np.linalg.solve(V1v, np.asarray(Y1.value).T).T  # Y1 V1^-1, V1 symmetric
    L = np.linalg.solve(W2v, np.asarray(Y2d.value)) @ Bd.T
    gains = _evaluate_chadc(
        K,
        L,
        params,
        gamma=gamma,
        lam=lam,
        source="synthesized",
        certified_gamma=gamma,
        certificate=(V1v, W2v),
    )
    _check_chadc(gains, gamma, used, status)
    return gains


def _other_solver(used: str) -> str:
    """The hint after a solver's answer failed its check: the other of Clarabel and SCS."""
    return "try solver='CLARABEL'" if "SCS" in used.upper() else "try solver='SCS'"


def _check_chadc(gains: ChadcGains, gamma: float, solver: str, status: str) -> None:
    if np.max(gains.controller_poles.real) >= 0.0:
        raise SynthesisError(
            f"solver {solver} ({status}) returned K with A + BK not Hurwitz "
            f"(max Re = {np.max(gains.controller_poles.real):.3g}); {_other_solver(solver)} or "
            "a larger gamma"
        )
    if np.max(gains.observer_poles.real) >= 0.0:
        raise SynthesisError(
            f"solver {solver} ({status}) returned L with -L Bd not Hurwitz; "
            f"{_other_solver(solver)} or a larger gamma"
        )
    if not gains.hinf_norm <= gamma * (1.0 + 1e-6):
        raise SynthesisError(
            f"solver {solver} ({status}) returned gains whose H-infinity norm "
            f"{gains.hinf_norm:.4g} exceeds gamma = {gamma:g}; the LMI solution is inaccurate. "
            "Increase gamma or try another solver"
        )


def synthesize_chadc(
    params: QuadrotorParams | None = None,
    gamma: float = 0.8,
    lam: float = 2.0,
    *,
    U: FloatArray | None = None,
    solver: str = "CLARABEL",
    decay: float = DEFAULT_DECAY,
    radius: float = DEFAULT_RADIUS,
    observer_decay: float = DEFAULT_OBSERVER_DECAY,
    observer_radius: float = DEFAULT_OBSERVER_RADIUS,
    margin: float = DEFAULT_MARGIN,
) -> ChadcGains:
    """Solve LMI (50)-(51) of Theorem 5.1 for K and L, regularised by a pole region.

    Decision variables ``V1 > 0`` (12, 12), ``W2 > 0`` (6, 6), ``Y1`` (4, 12), ``Y2`` (6, 12);
    ``K = Y1 V1^-1``, ``L = W2^-1 Y2``. Strict inequalities are imposed with ``margin``.

    Regularisation (SPEC §4.6). A pure feasibility solve of (50) returns gains in the thousands
    (closed-loop poles near -300), so among the solutions of (50) at the requested ``gamma``
    the solve picks the one of least effort,

        minimise trace(K V1 K^T) + trace(Ld^T W2 Ld),   (as trace T1 + trace T2 with
        [[T1, Y1], [Y1^T, V1]] >= 0 and [[T2, Y2d^T], [Y2d, W2]] >= 0, linear),

    the mean squared feedback ``K x`` (and observer correction) over the Lyapunov ellipsoids of
    (50) themselves, in the spirit of an H2/LQR effort term. It is a proper convex optimum, so
    the answer does not depend on which interior point a solver stops at. Two safeguards share
    the Lyapunov matrices (Chilali-Gahinet LMI regions): ``eig(A + BK)`` in
    ``{Re s <= -decay, |s| <= radius}`` (with ``V1``, ``Y1``) and ``eig(-L Bd)`` in
    ``{Re s <= -observer_decay, |s| <= observer_radius}`` (with ``W2``, ``Y2``; ``W2 (-L Bd) =
    -Y2 Bd`` keeps it linear). Their defaults are read off the paper's design (slowest
    controller pole -1.19 +- 3.79j, fastest modulus 10.3; observer eigenvalues 0.87 and 5.0).
    ``L`` reads only the rows the disturbance enters (``Y2 = Y2d Bd^T``), like the paper's L:
    the other rows of the model are exact kinematics. With the defaults the gains are of the
    paper's size (max |K| about 112, poles -2.4 to -5.7; observer eigenvalues about 0.63, the
    paper's 0.87) and the H-infinity norm about 0.17 (the paper's gains: 0.27).
    Alternatives tried: minimising the certified gamma pushes every pole to the region's edge
    and the answer depends on the solver's stopping point; bounds ``V1 >= I`` with a bound on
    ``||Y1||`` are infeasible (the ``V1 C^T`` block of (50) needs a small V1).

    After the solve the result is checked independently: ``A + BK`` and ``-L Bd`` Hurwitz and
    :func:`hinf_norm` of eqs. (46)-(48) at most ``gamma``. Results are cached.

    Parameters
    ----------
    params : QuadrotorParams, optional
        Vehicle; SPEC §3 defaults when omitted.
    gamma : float
        H-infinity level of eq. (49), > 0.
    lam : float
        lambda of Theorem 5.1, > 0.
    U : (12, 12) ndarray, optional
        Linearisation-error bound ``||Delta f|| <= ||U x||``; zero (the paper's) by default.
    solver : str
        cvxpy SDP solver; SCS is tried when it fails.
    decay, radius : float
        [1/s] controller pole region.
    observer_decay, observer_radius : float
        [1/s] observer pole region.
    margin : float
        Strictness margin of the LMIs.

    Returns
    -------
    ChadcGains

    Raises
    ------
    ConfigError
        A non-positive or non-finite argument, or ``U`` of the wrong shape.
    SynthesisError
        The LMIs are infeasible (the message says what to relax) or the result fails the check.
    """
    params = QuadrotorParams() if params is None else params
    gamma = _positive("gamma", gamma)
    lam = _positive("lam", lam)
    decay = _positive("decay", decay)
    radius = _positive("radius", radius)
    observer_decay = _positive("observer_decay", observer_decay)
    observer_radius = _positive("observer_radius", observer_radius)
    margin = _positive("margin", margin)
    if radius <= decay or observer_radius <= observer_decay:
        raise ConfigError(
            f"the pole region is empty: radius ({radius:g}, observer {observer_radius:g}) must "
            f"exceed decay ({decay:g}, observer {observer_decay:g})"
        )
    if gamma**2 <= margin or lam**-2 <= margin:
        # The diagonal blocks -gamma^2 I and -(1/lam^2) I of (50) must themselves be <= -margin I.
        raise SynthesisError(
            f"LMI (50) cannot hold with gamma = {gamma:g}, lam = {lam:g} and margin {margin:g}: "
            f"it needs gamma^2 > margin and 1/lam^2 > margin. Increase gamma (or decrease lam)."
        )
    U_key = None
    if U is not None:
        Ua = _check_shape("U", U, (12, 12))
        U_key = tuple(tuple(float(v) for v in row) for row in Ua)
    return _synthesize_chadc_cached(
        params,
        gamma,
        lam,
        U_key,
        str(solver).upper(),
        decay,
        radius,
        observer_decay,
        observer_radius,
        margin,
    )


# ---------------------------------------------------------------------------------------------
# Integral H-infinity baseline (SPEC §4.8)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class IntegralHinfGains:
    """State-feedback H-infinity gain with integral action, the baseline of SPEC §4.8.

    Attributes
    ----------
    K : (4, 16) ndarray
        ``u = K [x_e (12), int e (4)]``, ``e`` the x, y, z, psi errors [m, rad] and their
        integrals [m s, rad s].
    gamma : float
        The smallest level the bounded real lemma LMI certified.
    hinf_norm : float
        Achieved H-infinity norm from ``d`` to ``z = (x, y, z, psi, w int e)``
        (:func:`hinf_norm`).
    poles : (16,) complex ndarray
        ``eig(Aa + Ba K)`` [1/s].
    integral_weight : float
        ``w`` [1/s].
    source : str
        ``"synthesized"`` or the gains file's path.
    mass : float
        [kg].
    """

    K: FloatArray
    gamma: float
    hinf_norm: float
    poles: np.ndarray
    integral_weight: float
    source: str
    mass: float


def _evaluate_integral(
    K: FloatArray, params: QuadrotorParams, *, gamma: float, integral_weight: float, source: str
) -> IntegralHinfGains:
    K = _check_shape("K", K, (4, 16))
    Aa, Ba, Bda, Ca = integral_augmentation(params, integral_weight)
    Acl = Aa + Ba @ K
    return IntegralHinfGains(
        K=_readonly(K),
        gamma=float(gamma),
        hinf_norm=hinf_norm(Acl, Bda, Ca),
        poles=_sorted_poles(Acl),
        integral_weight=float(integral_weight),
        source=source,
        mass=float(params.mass),
    )


@functools.lru_cache(maxsize=32)
def _synthesize_integral_cached(
    params: QuadrotorParams,
    integral_weight: float,
    solver: str,
    decay: float,
    radius: float,
    margin: float,
    gamma_slack: float,
) -> IntegralHinfGains:
    Aa, Ba, Bda, Ca = integral_augmentation(params, integral_weight)
    X = cp.Variable((16, 16), symmetric=True)
    Y = cp.Variable((4, 16))
    g_min = cp.Variable(nonneg=True)
    level = math.nan
    AX = Aa @ X + Ba @ Y

    def brl(level: Any) -> Any:
        # Bounded real lemma, linear in gamma: ||Ca (sI - Aa - Ba K)^-1 Bda|| < gamma.
        M = cp.bmat(
            [
                [AX + AX.T, Bda, X @ Ca.T],
                [Bda.T, -level * np.eye(6), np.zeros((6, 8))],
                [Ca @ X, np.zeros((8, 6)), -level * np.eye(8)],
            ]
        )
        return (M + M.T) / 2 << -margin * np.eye(30)

    common = [X >> margin * np.eye(16), *_region_lmis(AX, X, decay, radius)]
    # Stage 1: the smallest level in the region.
    status, used = _solve(cp.Problem(cp.Minimize(g_min), [brl(g_min), *common]), solver)
    if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        # Stage 2: at (1 + gamma_slack) times that level, the smallest feedback effort.
        level = (1.0 + gamma_slack) * float(np.asarray(g_min.value))
        effort, more = _effort(Y, X)
        problem = cp.Problem(cp.Minimize(effort), [brl(level), *common, *more])
        status, used = _solve(problem, solver)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"bounded-real-lemma LMI of the integral H-infinity baseline has no solution "
            f"(integral_weight {integral_weight:g}, pole region Re <= -{decay:g}, "
            f"|s| <= {radius:g}); solver {used} returned status '{status}'. Widen the pole "
            "region or change integral_weight."
        )
    K = np.linalg.solve(np.asarray(X.value), np.asarray(Y.value).T).T
    gains = _evaluate_integral(
        K,
        params,
        gamma=level,
        integral_weight=integral_weight,
        source="synthesized",
    )
    if np.max(gains.poles.real) >= 0.0:
        raise SynthesisError(
            f"solver {used} ({status}) returned a baseline gain that does not stabilise the "
            f"augmented model; {_other_solver(used)}"
        )
    if not gains.hinf_norm <= gains.gamma * (1.0 + 1e-6):
        raise SynthesisError(
            f"solver {used} ({status}): baseline H-infinity norm {gains.hinf_norm:.4g} exceeds "
            f"the certified {gains.gamma:.4g}; the LMI solution is inaccurate, try another solver"
        )
    return gains


def synthesize_integral_hinf(
    params: QuadrotorParams | None = None,
    integral_weight: float = 0.3,
    *,
    solver: str = "CLARABEL",
    decay: float = BASELINE_DECAY,
    radius: float = BASELINE_RADIUS,
    margin: float = DEFAULT_MARGIN,
    gamma_slack: float = 0.1,
    max_gain: float | None = None,
) -> IntegralHinfGains:
    """State-feedback H-infinity gain with integral action (SPEC §4.8).

    Bounded real lemma on :func:`integral_augmentation`, from ``d`` (through ``Bd``) to
    ``z = (x, y, z, psi, w int e)``, written linear in gamma, in two SDPs:

    1. the smallest level ``gamma_min`` (one SDP instead of a bisection on gamma), with
       ``eig(Aa + Ba K)`` in the pole region ``{Re s <= -decay, |s| <= radius}`` (same
       Lyapunov matrix; without a region the infimum is approached only by unbounded gains);
    2. at ``gamma = (1 + gamma_slack) gamma_min``, the gain of least effort
       ``trace(K X K^T)``, the same regularisation as :func:`synthesize_chadc`.

    The default region is smaller than CHADC's: each chain has one more integrator and stage 1
    drives the poles to the region's edge, so CHADC's region gives integral gains of 140-590;
    decay 0.5, radius 5 give max |K| of about 62 and integral gains of 2-30.
    Checked afterwards with :func:`hinf_norm`. Results are cached.

    Parameters
    ----------
    params : QuadrotorParams, optional
        Vehicle; SPEC §3 defaults when omitted.
    integral_weight : float
        ``w`` [1/s] of the integrals in ``z``; without it the optimum puts almost no gain on
        the integrals (SPEC §4.8).
    solver : str
        cvxpy SDP solver; SCS is tried when it fails.
    decay, radius : float
        [1/s] pole region.
    margin : float
        Strictness margin of the LMIs.
    gamma_slack : float
        Relative slack above the smallest level that stage 2 may spend on smaller gains.
    max_gain : float, optional
        Bound on the largest gain entry ``max |K_ij|``. When given, ``radius`` is searched
        (up to the value passed) for the largest pole region whose gain respects the bound:
        the smallest gamma the method reaches with gains no larger than that bound. The
        simulator passes the largest entry of the CHADC gains the baseline is compared with,
        so that both inner loops fly with the same gain budget (SPEC §4.8, issue: "gains
        bounded the same way as CHADC's").

    Returns
    -------
    IntegralHinfGains

    Raises
    ------
    ConfigError
        A non-positive or non-finite argument.
    SynthesisError
        Infeasible, or the result fails the independent check.
    """
    params = QuadrotorParams() if params is None else params
    integral_weight = _positive("integral_weight", integral_weight)
    decay = _positive("decay", decay)
    radius = _positive("radius", radius)
    margin = _positive("margin", margin)
    gamma_slack = _positive("gamma_slack", gamma_slack)
    if radius <= decay:
        raise ConfigError(f"the pole region is empty: radius {radius:g} <= decay {decay:g}")
    solver = str(solver).upper()
    if max_gain is None:
        return _synthesize_integral_cached(
            params, integral_weight, solver, decay, radius, margin, gamma_slack
        )
    max_gain = _positive("max_gain", max_gain)
    return _integral_with_gain_bound(
        params, integral_weight, solver, decay, radius, margin, gamma_slack, max_gain
    )


#: relative tolerance of the pole-radius search under a gain bound
_GAIN_BOUND_RTOL = 0.02


@functools.lru_cache(maxsize=32)
def _integral_with_gain_bound(
    params: QuadrotorParams,
    integral_weight: float,
    solver: str,
    decay: float,
    radius_max: float,
    margin: float,
    gamma_slack: float,
    max_gain: float,
) -> IntegralHinfGains:
    """Largest pole radius in (decay, radius_max] whose baseline gain has max |K| <= max_gain.

    The largest gain grows monotonically (about as r^3.8 here) with the region's radius, so a
    safeguarded secant search on log max|K| against log r converges in a few SDP solves.
    """

    def attempt(r: float) -> IntegralHinfGains | None:
        try:
            return _synthesize_integral_cached(
                params, integral_weight, solver, decay, r, margin, gamma_slack
            )
        except SynthesisError:
            return None

    def peak(g: IntegralHinfGains) -> float:
        return float(np.max(np.abs(g.K)))

    top = attempt(radius_max)
    if top is not None and peak(top) <= max_gain:
        return _with_source(top, radius_max, max_gain)
    lo_r, hi_r = decay * 1.5, radius_max
    lo = attempt(lo_r)
    if lo is None or peak(lo) > max_gain:
        raise SynthesisError(
            f"no integral H-infinity baseline with max |K| <= {max_gain:g} found for pole radii "
            f"down to {lo_r:g}; raise max_gain"
        )
    hi_gain = peak(top) if top is not None else math.inf
    best, best_r = lo, lo_r
    for _ in range(12):
        lg_lo, lg_hi = math.log(peak(lo)), math.log(hi_gain)
        if math.isfinite(lg_hi) and lg_hi > lg_lo:
            frac = (math.log(max_gain) - lg_lo) / (lg_hi - lg_lo)
            r = math.exp(math.log(lo_r) + frac * (math.log(hi_r) - math.log(lo_r)))
            r = min(max(r, lo_r + 0.05 * (hi_r - lo_r)), hi_r - 0.05 * (hi_r - lo_r))
        else:
            r = 0.5 * (lo_r + hi_r)
        g = attempt(r)
        if g is not None and peak(g) <= max_gain:
            lo, lo_r = g, r
            best, best_r = g, r
            if peak(g) >= max_gain * (1.0 - _GAIN_BOUND_RTOL):
                break
        else:
            hi_r, hi_gain = r, (peak(g) if g is not None else math.inf)
        if hi_r - lo_r < 1e-3 * hi_r:
            break
    return _with_source(best, best_r, max_gain)


def _with_source(g: IntegralHinfGains, radius: float, max_gain: float) -> IntegralHinfGains:
    return dataclasses.replace(
        g, source=f"synthesized (pole radius {radius:.3g} 1/s, max |K| <= {max_gain:g})"
    )


# ---------------------------------------------------------------------------------------------
# Gains files (TOML)
# ---------------------------------------------------------------------------------------------


def save_gains(path: str | Path, gains: ChadcGains | IntegralHinfGains) -> Path:
    """Write gains to a TOML file that :func:`load_gains` reads back.

    Keys: ``kind`` (``"chadc"`` | ``"hinf-integral"``), ``version``, ``mass`` [kg], ``gamma``,
    ``hinf_norm`` (informative; recomputed on load), and ``lam``, ``K``, ``L`` (chadc) or
    ``integral_weight``, ``K`` (hinf-integral). Matrices are lists of rows.

    Parameters
    ----------
    path : str or Path
        File to write (parent folders are created).
    gains : ChadcGains or IntegralHinfGains

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    data: dict[str, Any]
    if isinstance(gains, ChadcGains):
        data = {
            "kind": "chadc",
            "version": _GAINS_FILE_VERSION,
            "mass": gains.mass,
            "gamma": gains.gamma,
            "lam": gains.lam,
            "hinf_norm": gains.hinf_norm,
            "K": gains.K.tolist(),
            "L": gains.L.tolist(),
        }
        if gains.certified_gamma is not None:
            data["certified_gamma"] = gains.certified_gamma
    elif isinstance(gains, IntegralHinfGains):
        data = {
            "kind": "hinf-integral",
            "version": _GAINS_FILE_VERSION,
            "mass": gains.mass,
            "gamma": gains.gamma,
            "integral_weight": gains.integral_weight,
            "hinf_norm": gains.hinf_norm,
            "K": gains.K.tolist(),
        }
    else:
        raise ConfigError(
            f"save_gains: expected ChadcGains or IntegralHinfGains, got {type(gains).__name__}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        tomli_w.dump(data, f)
    return path


_KEYS = {
    "chadc": (
        {"kind", "version", "mass", "gamma", "lam", "K", "L"},
        {"hinf_norm", "certified_gamma"},
    ),
    "hinf-integral": (
        {"kind", "version", "mass", "gamma", "integral_weight", "K"},
        {"hinf_norm"},
    ),
}


def load_gains(
    path: str | Path, params: QuadrotorParams | None = None
) -> ChadcGains | IntegralHinfGains:
    """Read a gains file written by :func:`save_gains` (or ``cadc synth``).

    The H-infinity norm and the poles are recomputed for the file's ``mass`` (or for
    ``params`` when given, so gains made for one mass can be evaluated on another).

    Parameters
    ----------
    path : str or Path
        TOML gains file.
    params : QuadrotorParams, optional
        Vehicle to evaluate the gains on; the file's mass with SPEC §3 defaults otherwise.

    Returns
    -------
    ChadcGains or IntegralHinfGains
        With ``source`` the file's path.

    Raises
    ------
    ConfigError
        Missing or unreadable file, unknown kind, missing or unknown keys, wrong shapes,
        non-finite numbers; the message names the file and the key.
    """
    path = Path(path)
    where = f"gains file {str(path)!r}"
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file; write one with `cadc synth --out`") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read it as TOML ({exc})") from None
    kind = data.get("kind")
    if kind not in _KEYS:
        raise ConfigError(f"{where}: key 'kind' must be one of {sorted(_KEYS)}, got {kind!r}")
    required, optional = _KEYS[kind]
    missing = sorted(required - data.keys())
    if missing:
        raise ConfigError(f"{where}: missing key(s) {', '.join(map(repr, missing))}")
    unknown = sorted(data.keys() - required - optional)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))} for kind {kind!r}"
        )
    if data["version"] != _GAINS_FILE_VERSION:
        raise ConfigError(
            f"{where}: key 'version' must be {_GAINS_FILE_VERSION}, got {data['version']!r}"
        )
    mass = _file_float(where, "mass", data["mass"])
    gamma = _file_float(where, "gamma", data["gamma"])
    if params is None:
        try:
            params = QuadrotorParams(mass=mass)
        except ConfigError as exc:
            raise ConfigError(f"{where}: key 'mass': {exc}") from None
    if kind == "chadc":
        lam = _file_float(where, "lam", data["lam"])
        K = _file_matrix(where, "K", data["K"], (4, 12))
        L = _file_matrix(where, "L", data["L"], (6, 12))
        cert = data.get("certified_gamma")
        return _evaluate_chadc(
            K,
            L,
            params,
            gamma=gamma,
            lam=lam,
            source=str(path),
            certified_gamma=None if cert is None else _file_float(where, "certified_gamma", cert),
        )
    w = _file_float(where, "integral_weight", data["integral_weight"])
    K = _file_matrix(where, "K", data["K"], (4, 16))
    return _evaluate_integral(K, params, gamma=gamma, integral_weight=w, source=str(path))


def _file_float(where: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: key {key!r} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ConfigError(f"{where}: key {key!r} must be finite and > 0, got {value!r}")
    return v


def _file_matrix(where: str, key: str, value: object, shape: tuple[int, int]) -> FloatArray:
    ok = isinstance(value, list) and all(
        isinstance(row, list)
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
        for row in value
    )
    if not ok:
        raise ConfigError(f"{where}: key {key!r} must be a list of rows of numbers")
    try:
        arr = np.array(value, dtype=float)
    except ValueError:
        raise ConfigError(f"{where}: key {key!r} has rows of different lengths") from None
    if arr.shape != shape:
        raise ConfigError(f"{where}: key {key!r}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: key {key!r} contains non-finite entries (NaN or inf)")
    return arr


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


def _matrix_lines(name: str, M: FloatArray) -> list[str]:
    lines = [f"{name} ({M.shape[0]}x{M.shape[1]}):"]
    lines += ["  [" + " ".join(f"{v:9.4g}" for v in row) + "]" for row in M]
    return lines


def _pole_text(poles: Sequence[complex] | np.ndarray) -> str:
    out = []
    for s in poles:
        if abs(s.imag) < 1e-9 * max(1.0, abs(s)):
            out.append(f"{s.real:.4g}")
        elif s.imag > 0:
            out.append(f"{s.real:.4g}±{s.imag:.4g}j")
    return ", ".join(out)


def format_report(gains: ChadcGains | IntegralHinfGains) -> str:
    """Human-readable summary of gains: matrices, certified gamma, achieved norm, poles.

    Parameters
    ----------
    gains : ChadcGains or IntegralHinfGains

    Returns
    -------
    str
        Several lines, no trailing newline.
    """
    if isinstance(gains, ChadcGains):
        cert = "not certified" if gains.certified_gamma is None else f"{gains.certified_gamma:.4g}"
        lines = [
            f"CHADC gains ({gains.source}), mass {gains.mass:g} kg, "
            f"gamma {gains.gamma:g}, lambda {gains.lam:g}",
            *_matrix_lines("K", gains.K),
            *_matrix_lines("L", gains.L),
            f"certified gamma (LMI 50): {cert}",
            f"achieved H-infinity norm d_bar -> z: {gains.hinf_norm:.4g}",
            f"controller poles eig(A+BK): {_pole_text(gains.controller_poles)}",
            f"observer poles eig(-L Bd): {_pole_text(gains.observer_poles)}",
        ]
    else:
        lines = [
            f"integral H-infinity gains ({gains.source}), mass {gains.mass:g} kg, "
            f"integral weight {gains.integral_weight:g}",
            *_matrix_lines("K", gains.K),
            f"certified gamma (bounded real lemma): {gains.gamma:.4g}",
            f"achieved H-infinity norm d -> z: {gains.hinf_norm:.4g}",
            f"closed-loop poles: {_pole_text(gains.poles)}",
        ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if v <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return v


def _check_shape(name: str, M: object, shape: tuple[int, int]) -> FloatArray:
    return finite_matrix(name, M, shape, ConfigError)


def _sorted_poles(M: FloatArray) -> np.ndarray:
    ev = np.linalg.eigvals(M)
    return ev[np.lexsort((ev.imag, ev.real))]
