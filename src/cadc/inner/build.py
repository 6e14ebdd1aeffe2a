"""The inner controller a settings table asks for: its gains (paper, synthesised, file) and the
stateful controller built on them. Shared by the simulator and :class:`cadc.Controller`."""

from __future__ import annotations

import numpy as np

from cadc.errors import ConfigError
from cadc.inner.control import CompositeController, InnerController, IntegralHinfController
from cadc.inner.envelope import envelope_gains
from cadc.inner.se3 import Se3Controller, Se3Gains
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains, load_gains, paper_gains
from cadc.inner.synthesis.files import shipped_gains
from cadc.params import QuadrotorParams
from cadc.settings import InnerSettings

Gains = ChadcGains | IntegralHinfGains | Se3Gains


def _wanted(controller: str) -> type:
    return {"chadc": ChadcGains, "hinf-integral": IntegralHinfGains, "se3": Se3Gains}[controller]


def resolve_gains(inner: InnerSettings, params: QuadrotorParams) -> Gains:
    """The gains an ``[inner]`` table asks for: the paper's, synthesised, or read from a file.

    ``controller = "se3"`` takes its gains from ``[inner.se3]`` (``gains`` does not apply).

    The paper prints no baseline gains: for ``controller = "hinf-integral"`` both ``"paper"``
    and ``"synthesize"`` synthesise it (docs/guide/paper.md, erratum 8) at the smallest gamma the
    bounded real lemma
    reaches with its largest gain entry no larger than that of the CHADC gains the same
    ``gains`` setting gives (the paper's 154, or the synthesised CHADC's): both inner loops
    fly with the same gain budget. ``inner.baseline_max_gain`` sets another budget.

    ``"cadc"`` (the default) flies cadc's own tuned designs (docs/guide/fairness.md, ``cadc
    tune``), shipped
    with the package: the CHADC design and the equally budgeted, equally tuned baseline. For a
    vehicle model other than docs/guide/conventions.md's the same design parameters are synthesised
    for it.
    """
    if inner.controller == "se3":
        return Se3Gains.from_settings(inner.se3)
    if inner.gains == "cadc":
        shipped = shipped_gains(inner.controller)
        if params == QuadrotorParams(mass=shipped.mass):
            return shipped_gains(inner.controller, params)
        return _resynthesize(shipped, params)
    if inner.gains in ("paper", "synthesize"):
        # cvxpy (the LMI solvers) is imported only when gains are synthesised
        if inner.gains == "paper":
            chadc = paper_gains(params)
        else:
            from cadc.inner.synthesis.lmi import synthesize_chadc

            chadc = synthesize_chadc(params, gamma=inner.gamma, lam=inner.lam)
        if inner.controller == "chadc":
            return chadc
        from cadc.inner.synthesis.baseline import synthesize_integral_hinf

        budget = inner.baseline_max_gain
        return synthesize_integral_hinf(
            params,
            integral_weight=inner.integral_weight,
            max_gain=float(np.max(np.abs(chadc.K))) if budget is None else budget,
            radius=12.0,
        )
    loaded = load_gains(inner.gains)
    if not isinstance(loaded, _wanted(inner.controller)):
        raise ConfigError(
            f"inner.gains: {inner.gains} holds gains of another controller than "
            f"inner.controller = {inner.controller!r}"
        )
    return loaded


def _resynthesize(
    shipped: ChadcGains | IntegralHinfGains, params: QuadrotorParams
) -> ChadcGains | IntegralHinfGains:
    """The shipped design's parameters, synthesised for another vehicle model."""
    d = shipped.design
    if isinstance(shipped, ChadcGains):
        from cadc.inner.synthesis.lmi import synthesize_chadc

        return synthesize_chadc(
            params,
            gamma=shipped.gamma,
            lam=shipped.lam,
            decay=d["decay"],
            radius=d["radius"],
            observer_translational=(
                d["observer_translational_decay"],
                d["observer_translational_radius"],
            ),
            observer_rotational=(d["observer_rotational_decay"], d["observer_rotational_radius"]),
        )
    from cadc.inner.synthesis.baseline import synthesize_integral_hinf

    return synthesize_integral_hinf(
        params,
        integral_weight=shipped.integral_weight,
        gamma_slack=d["gamma_slack"],
        decay=d["decay"],
        radius=d["radius"],
    )


def build_inner_controller(
    inner: InnerSettings,
    params: QuadrotorParams,
    dt: float,
    gains: Gains | None = None,
) -> InnerController:
    """The inner controller of ``inner``, with ``gains`` if given, else :func:`resolve_gains`."""
    if gains is None:
        gains = resolve_gains(inner, params)
    if not isinstance(gains, _wanted(inner.controller)):
        raise ConfigError(
            f"gains: got {type(gains).__name__} for inner.controller = {inner.controller!r}"
        )
    if isinstance(gains, Se3Gains):  # geometric already: the envelope scheme's allocation only
        return Se3Controller(gains, params, dt, prioritised=inner.scheme == "envelope")
    envelope = None
    if inner.scheme == "envelope":
        envelope = envelope_gains(
            gains.K, inner.max_tilt_deg, inner.recovery_tilt_deg, inner.thrust_floor
        )
    if isinstance(gains, ChadcGains):
        return CompositeController(
            gains.K, gains.L, params, dt, observer=inner.observer_enabled, envelope=envelope
        )
    return IntegralHinfController(gains.K, params, dt, envelope=envelope)
