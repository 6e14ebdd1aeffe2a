"""Theorem 5.1: LMI (50)-(51) for CHADC, solved with cvxpy, checked independently afterwards."""

from __future__ import annotations

import functools
from typing import Any

import cvxpy as cp
import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError, SynthesisError
from cadc.inner.synthesis.gains import ChadcGains, evaluate_chadc
from cadc.inner.synthesis.model import check_shape, corrected_B3, positive
from cadc.inner.synthesis.sdp import DEFAULT_MARGIN as DEFAULT_MARGIN
from cadc.inner.synthesis.sdp import effort_lmi as effort_lmi
from cadc.inner.synthesis.sdp import linear_chadc_lmi
from cadc.inner.synthesis.sdp import other_solver as other_solver
from cadc.inner.synthesis.sdp import region_lmis as region_lmis
from cadc.inner.synthesis.sdp import solve_sdp as solve_sdp
from cadc.models import hover_linearisation, output_matrix
from cadc.params import QuadrotorParams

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
    return linear_chadc_lmi(
        V1, W2, Y1, Y2, A, B, Bd, output_matrix(), corrected_B3(params), gamma_sq, lam, U
    )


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
    split: tuple[float, float, float, float] | None = None,
) -> ChadcGains:
    A, B, Bd = hover_linearisation(params)
    U = None if U_key is None else np.array(U_key)
    V1 = cp.Variable((12, 12), symmetric=True)
    Y1 = cp.Variable((4, 12))
    # L reads only the rows the disturbance enters (vx, vy, vz, dphi, dtheta, dpsi), as the
    # paper's L does: elsewhere the model rows are exact kinematics (Delta f = 0 there).
    blocks: list[tuple[Any, Any, float, float]] = []
    if split is None:
        W2 = cp.Variable((6, 6), symmetric=True)
        Y2d = cp.Variable((6, 6))
    else:
        # Separate bandwidths: Bd^T Bd = I, so -L Bd = -W2^-1 Y2d; with W2 and Y2d block
        # diagonal (translational d_x, d_y, d_z | rotational d_phi, d_theta, d_psi) the
        # eigenvalues of -L Bd are those of the two 3x3 blocks, each placed in its own region.
        Wt, Wr = (cp.Variable((3, 3), symmetric=True) for _ in range(2))
        Yt, Yr = cp.Variable((3, 3)), cp.Variable((3, 3))
        z3 = np.zeros((3, 3))
        W2 = cp.bmat([[Wt, z3], [z3, Wr]])
        Y2d = cp.bmat([[Yt, z3], [z3, Yr]])
        blocks = [(Yt, Wt, split[0], split[1]), (Yr, Wr, split[2], split[3])]
    Y2 = Y2d @ Bd.T
    M = chadc_lmi(V1, W2, Y1, Y2, params, gamma**2, lam, U)
    constraints = [
        M << -margin * np.eye(M.shape[0]),
        V1 >> margin * np.eye(12),
        W2 >> margin * np.eye(6),
    ]
    # Controller region with V1: eig(A V1 + B Y1) V1^-1 = eig(A + B K).
    constraints += region_lmis(A @ V1 + B @ Y1, V1, decay, radius)
    # Observer region with W2 in the dual form: W2 (-L Bd) = -Y2 Bd, so (-L Bd)^T is placed
    # with Lyapunov matrix W2; eigenvalues are the same.
    if split is None:
        constraints += region_lmis((-Y2 @ Bd).T, W2, observer_decay, observer_radius)
    for Yb, Wb, dec, rad in blocks:
        constraints += region_lmis(-Yb.T, Wb, dec, rad)
    effort, more = effort_lmi(Y1, V1)
    constraints += more
    observer_effort, more = effort_lmi(Y2d.T, W2)
    constraints += more
    problem = cp.Problem(cp.Minimize(effort + observer_effort), constraints)
    status, used = solve_sdp(problem, solver)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"LMI (50) of Theorem 5.1 has no solution for gamma = {gamma:g}, lam = {lam:g} "
            f"(mass {params.mass:g} kg) within the pole region Re <= -{decay:g}, "
            f"|s| <= {radius:g} "
            f"(observer {_observer_text(observer_decay, observer_radius, split)}); "
            f"solver {used} returned status '{status}'. Increase gamma, or decrease lam "
            "(with U = 0 a smaller lam weakens the linearisation-error bound), or widen the "
            "pole region."
        )
    V1v = np.asarray(V1.value)
    W2v = np.asarray(W2.value)
    K = np.linalg.solve(V1v, np.asarray(Y1.value).T).T  # Y1 V1^-1, V1 symmetric
    L = np.linalg.solve(W2v, np.asarray(Y2d.value)) @ Bd.T
    design = {"decay": decay, "radius": radius}
    if split is None:
        design |= {"observer_decay": observer_decay, "observer_radius": observer_radius}
    else:
        design |= dict(zip(SPLIT_KEYS, split, strict=True))
    gains = evaluate_chadc(
        K,
        L,
        params,
        gamma=gamma,
        lam=lam,
        source="synthesized",
        certified_gamma=gamma,
        certificate=(V1v, W2v),
        design=design,
    )
    _check_chadc(gains, gamma, used, status)
    return gains


#: design keys of the separate observer regions, in the order of ``split``
SPLIT_KEYS = (
    "observer_translational_decay",
    "observer_translational_radius",
    "observer_rotational_decay",
    "observer_rotational_radius",
)


def _observer_text(decay: float, radius: float, split: tuple[float, ...] | None) -> str:
    if split is None:
        return f"Re <= -{decay:g}, |s| <= {radius:g}"
    return (
        f"translational Re <= -{split[0]:g}, |s| <= {split[1]:g}; "
        f"rotational Re <= -{split[2]:g}, |s| <= {split[3]:g}"
    )


def _check_chadc(gains: ChadcGains, gamma: float, solver: str, status: str) -> None:
    if np.max(gains.controller_poles.real) >= 0.0:
        raise SynthesisError(
            f"solver {solver} ({status}) returned K with A + BK not Hurwitz "
            f"(max Re = {np.max(gains.controller_poles.real):.3g}); {other_solver(solver)} or "
            "a larger gamma"
        )
    if np.max(gains.observer_poles.real) >= 0.0:
        raise SynthesisError(
            f"solver {solver} ({status}) returned L with -L Bd not Hurwitz; "
            f"{other_solver(solver)} or a larger gamma"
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
    observer_translational: tuple[float, float] | None = None,
    observer_rotational: tuple[float, float] | None = None,
    margin: float = DEFAULT_MARGIN,
) -> ChadcGains:
    """Solve LMI (50)-(51) of Theorem 5.1 for K and L, regularised by a pole region.

    Decision variables ``V1 > 0`` (12, 12), ``W2 > 0`` (6, 6), ``Y1`` (4, 12), ``Y2`` (6, 12);
    ``K = Y1 V1^-1``, ``L = W2^-1 Y2``. Strict inequalities are imposed with ``margin``.

    Regularisation (docs/guide/paper.md, erratum 6). A pure feasibility solve of (50) returns gains
    in the thousands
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
    paper's size (max ``|K|`` about 112, poles -2.4 to -5.7; observer eigenvalues about 0.63, the
    paper's 0.87) and the H-infinity norm about 0.17 (the paper's gains: 0.27).
    Alternatives tried: minimising the certified gamma pushes every pole to the region's edge
    and the answer depends on the solver's stopping point; bounds ``V1 >= I`` with a bound on
    ``||Y1||`` are infeasible (the ``V1 C^T`` block of (50) needs a small V1).

    After the solve the result is checked independently: ``A + BK`` and ``-L Bd`` Hurwitz and
    :func:`hinf_norm` of eqs. (46)-(48) at most ``gamma``. Results are cached.

    Parameters
    ----------
    params : QuadrotorParams, optional
        Vehicle; docs/guide/conventions.md defaults when omitted.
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
        [1/s] observer pole region (one region for all six eigenvalues of ``-L Bd``).
    observer_translational, observer_rotational : (decay, radius), optional
        [1/s] separate regions for the translational (d_x, d_y, d_z) and the rotational
        (d_phi, d_theta, d_psi) observer eigenvalues: the observer's two bandwidths as design
        parameters. When either is given, ``L`` is block diagonal in the two groups (``W2`` and
        ``Y2d`` are; ``Bd^T Bd = I`` makes ``-L Bd = -W2^-1 Y2d``), and the one not given takes
        ``(observer_decay, observer_radius)``.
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
    gamma = positive("gamma", gamma)
    lam = positive("lam", lam)
    decay = positive("decay", decay)
    radius = positive("radius", radius)
    observer_decay = positive("observer_decay", observer_decay)
    observer_radius = positive("observer_radius", observer_radius)
    margin = positive("margin", margin)
    if radius <= decay or observer_radius <= observer_decay:
        raise ConfigError(
            f"the pole region is empty: radius ({radius:g}, observer {observer_radius:g}) must "
            f"exceed decay ({decay:g}, observer {observer_decay:g})"
        )
    split: tuple[float, float, float, float] | None = None
    if observer_translational is not None or observer_rotational is not None:
        parts: list[float] = []
        for name, region in (
            ("observer_translational", observer_translational),
            ("observer_rotational", observer_rotational),
        ):
            dec, rad = (observer_decay, observer_radius) if region is None else region
            dec, rad = positive(f"{name} decay", dec), positive(f"{name} radius", rad)
            if rad <= dec:
                raise ConfigError(
                    f"{name}: the pole region is empty: radius {rad:g} must exceed decay {dec:g}"
                )
            parts += [dec, rad]
        split = (parts[0], parts[1], parts[2], parts[3])
    if gamma**2 <= margin or lam**-2 <= margin:
        # The diagonal blocks -gamma^2 I and -(1/lam^2) I of (50) must themselves be <= -margin I.
        raise SynthesisError(
            f"LMI (50) cannot hold with gamma = {gamma:g}, lam = {lam:g} and margin {margin:g}: "
            f"it needs gamma^2 > margin and 1/lam^2 > margin. Increase gamma (or decrease lam)."
        )
    U_key = None
    if U is not None:
        Ua = check_shape("U", U, (12, 12))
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
        split,
    )


# ---------------------------------------------------------------------------------------------
