"""Integral H-infinity baseline (docs/guide/paper.md, erratum 8): bounded real lemma LMI (cvxpy),
equal gain budget."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import cvxpy as cp
import numpy as np

from cadc.errors import ConfigError, SynthesisError
from cadc.inner.synthesis.gains import IntegralHinfGains, evaluate_integral
from cadc.inner.synthesis.lmi import (
    BASELINE_DECAY,
    BASELINE_RADIUS,
    DEFAULT_MARGIN,
    effort_lmi,
    other_solver,
    region_lmis,
    solve_sdp,
)
from cadc.inner.synthesis.model import integral_augmentation, positive
from cadc.params import QuadrotorParams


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

    common = [X >> margin * np.eye(16), *region_lmis(AX, X, decay, radius)]
    # Stage 1: the smallest level in the region.
    status, used = solve_sdp(cp.Problem(cp.Minimize(g_min), [brl(g_min), *common]), solver)
    if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        # Stage 2: at (1 + gamma_slack) times that level, the smallest feedback effort.
        level = (1.0 + gamma_slack) * float(np.asarray(g_min.value))
        effort, more = effort_lmi(Y, X)
        problem = cp.Problem(cp.Minimize(effort), [brl(level), *common, *more])
        status, used = solve_sdp(problem, solver)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"bounded-real-lemma LMI of the integral H-infinity baseline has no solution "
            f"(integral_weight {integral_weight:g}, pole region Re <= -{decay:g}, "
            f"|s| <= {radius:g}); solver {used} returned status '{status}'. Widen the pole "
            "region or change integral_weight."
        )
    K = np.linalg.solve(np.asarray(X.value), np.asarray(Y.value).T).T
    gains = evaluate_integral(
        K,
        params,
        gamma=level,
        integral_weight=integral_weight,
        source="synthesized",
        design={"decay": decay, "radius": radius, "gamma_slack": gamma_slack},
    )
    if np.max(gains.poles.real) >= 0.0:
        raise SynthesisError(
            f"solver {used} ({status}) returned a baseline gain that does not stabilise the "
            f"augmented model; {other_solver(used)}"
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
    """State-feedback H-infinity gain with integral action (docs/guide/paper.md, erratum 8).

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
        Vehicle; docs/guide/conventions.md defaults when omitted.
    integral_weight : float
        ``w`` [1/s] of the integrals in ``z``; without it the optimum puts almost no gain on
        the integrals (docs/guide/paper.md, erratum 8).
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
        so that both inner loops fly with the same gain budget (docs/guide/paper.md, erratum 8,
        issue: "gains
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
    integral_weight = positive("integral_weight", integral_weight)
    decay = positive("decay", decay)
    radius = positive("radius", radius)
    margin = positive("margin", margin)
    gamma_slack = positive("gamma_slack", gamma_slack)
    if radius <= decay:
        raise ConfigError(f"the pole region is empty: radius {radius:g} <= decay {decay:g}")
    solver = str(solver).upper()
    if max_gain is None:
        return _synthesize_integral_cached(
            params, integral_weight, solver, decay, radius, margin, gamma_slack
        )
    max_gain = positive("max_gain", max_gain)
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
        g,
        source=f"synthesized (pole radius {radius:.3g} 1/s, max |K| <= {max_gain:g})",
        design={**g.design, "max_gain": max_gain},
    )


# ---------------------------------------------------------------------------------------------
