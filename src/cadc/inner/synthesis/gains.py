"""Inner-loop gains as checked objects: CHADC (K, L), the integral baseline, the paper's gains."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cadc._typing import FloatArray
from cadc.inner.synthesis.model import (
    check_shape,
    closed_loop_chadc,
    integral_augmentation,
    readonly,
    sorted_poles,
)
from cadc.inner.synthesis.norms import hinf_norm
from cadc.models import hover_linearisation
from cadc.params import QuadrotorParams

# ---------------------------------------------------------------------------------------------
# The paper's gains (docs/guide/paper.md)
# ---------------------------------------------------------------------------------------------

PAPER_K: FloatArray = readonly(
    np.array(
        [
            [0, 0, 8.66, 0, 0, 3.76, 0, 0, 0, 0, 0, 0],
            [0, -66.5, 0, 0, -44.5, 0, -154, 0, 0, -15.4, 0, 0],
            [66.5, 0, 0, 44.5, 0, 0, 0, -154, 0, 0, -15.4, 0],
            [0, 0, 0, 0, 0, 0, 0, 0, -15.8, 0, 0, -2.37],
        ]
    )
)
"""(4, 12) the paper's feedback gain K (docs/guide/paper.md), columns in state order."""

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
PAPER_L: FloatArray = readonly(
    np.hstack([np.zeros((6, 3)), _PAPER_LA, np.zeros((6, 3)), _PAPER_LB])
)
"""(6, 12) the paper's observer gain L = [0 | La | 0 | Lb] (docs/guide/paper.md), rows in
disturbance order."""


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
    design : dict of str to float
        The synthesis's design parameters other than gamma and lambda (pole regions [1/s]);
        empty for the paper's gains.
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
    design: dict[str, float] = field(default_factory=dict)


def evaluate_chadc(
    K: FloatArray,
    L: FloatArray,
    params: QuadrotorParams,
    *,
    gamma: float,
    lam: float,
    source: str,
    certified_gamma: float | None = None,
    certificate: tuple[FloatArray, FloatArray] | None = None,
    design: dict[str, float] | None = None,
) -> ChadcGains:
    A, B, Bd = hover_linearisation(params)
    Abar, Bbar, Cm = closed_loop_chadc(K, L, params)
    return ChadcGains(
        K=readonly(K),
        L=readonly(L),
        gamma=float(gamma),
        lam=float(lam),
        hinf_norm=hinf_norm(Abar, Bbar, Cm),
        controller_poles=sorted_poles(A + B @ K),
        observer_poles=sorted_poles(-L @ Bd),
        source=source,
        mass=float(params.mass),
        certified_gamma=certified_gamma,
        V1=None if certificate is None else readonly(certificate[0]),
        W2=None if certificate is None else readonly(certificate[1]),
        design=dict(design or {}),
    )


def paper_gains(params: QuadrotorParams | None = None) -> ChadcGains:
    """The paper's printed K and L (docs/guide/paper.md), evaluated for ``params``.

    They stabilise the hover linearisation for every mass; their H-infinity norm from ``d_bar``
    to ``z`` is about 0.27 for m <= 2 kg (docs/guide/paper.md, erratum 6). They do not satisfy LMI
    (50) with
    lambda = 2, U = 0, so ``certified_gamma`` is ``None``.

    Parameters
    ----------
    params : QuadrotorParams, optional
        Vehicle; docs/guide/conventions.md defaults when omitted.

    Returns
    -------
    ChadcGains
        With ``gamma = 0.8``, ``lam = 2.0``, ``source = "paper"``.
    """
    params = QuadrotorParams() if params is None else params
    return evaluate_chadc(PAPER_K, PAPER_L, params, gamma=0.8, lam=2.0, source="paper")


# Integral H-infinity baseline (docs/guide/paper.md, erratum 8)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class IntegralHinfGains:
    """State-feedback H-infinity gain with integral action, the baseline of docs/guide/paper.md,
    erratum 8.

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
    design : dict of str to float
        The synthesis's design parameters other than the integral weight (pole region [1/s],
        gamma slack, gain bound).
    """

    K: FloatArray
    gamma: float
    hinf_norm: float
    poles: np.ndarray
    integral_weight: float
    source: str
    mass: float
    design: dict[str, float] = field(default_factory=dict)


def evaluate_integral(
    K: FloatArray,
    params: QuadrotorParams,
    *,
    gamma: float,
    integral_weight: float,
    source: str,
    design: dict[str, float] | None = None,
) -> IntegralHinfGains:
    K = check_shape("K", K, (4, 16))
    Aa, Ba, Bda, Ca = integral_augmentation(params, integral_weight)
    Acl = Aa + Ba @ K
    return IntegralHinfGains(
        K=readonly(K),
        gamma=float(gamma),
        hinf_norm=hinf_norm(Acl, Bda, Ca),
        poles=sorted_poles(Acl),
        integral_weight=float(integral_weight),
        source=source,
        mass=float(params.mass),
        design=dict(design or {}),
    )
