"""What the design search varies per family (docs/guide/fairness.md), and a design's gains.

Each family has a space of design parameters, searched log-uniformly between the bounds below,
and a default design (its shipped one) that every search tries first:

- **CHADC**: γ and λ of Theorem 5.1; the observer's translational and rotational bandwidths
  (the decay of their pole regions; radius = 4 x decay); the feedback pole region (decay,
  radius).
- **The integral H∞ baseline** (docs/guide/paper.md, erratum 8): the slack above its smallest γ,
  the integral weight, its pole region (decay, radius; max |K| grows about as radius^3.8). Its
  search also tries the equal-budget design of docs/guide/paper.md (:data:`BUDGET_RADIUS`: its
  pole radius searched up to the gain budget).
- **The geometric SE(3) controller** (Lee, Leok & McClamroch 2010; :mod:`cadc.inner.se3`): its
  four gains per unit mass / inertia, x and y alike (kp, kv horizontal and vertical; kR,
  kOmega for roll and pitch and for yaw). Nothing is synthesised: the design is the gains.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cadc.errors import ConfigError
from cadc.inner.se3 import Se3Gains
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains
from cadc.params import QuadrotorParams

Gains = ChadcGains | IntegralHinfGains | Se3Gains
FAMILIES = ("chadc", "hinf-integral", "se3")

#: name -> (low, high), log-uniform
CHADC_SPACE: dict[str, tuple[float, float]] = {
    "gamma": (0.05, 0.8),
    "lam": (0.5, 3.0),
    "observer_translational": (0.5, 8.0),
    "observer_rotational": (2.0, 30.0),
    "decay": (0.5, 2.5),
    "radius": (5.0, 20.0),
}
BASELINE_SPACE: dict[str, tuple[float, float]] = {
    "gamma_slack": (0.02, 1.0),
    "integral_weight": (0.05, 2.0),
    "decay": (0.3, 2.0),
    "radius": (2.5, 14.0),
}
#: [1/s^2] kp, kR; [1/s] kv, kOmega (per unit mass, per unit inertia; :class:`Se3Settings`)
SE3_SPACE: dict[str, tuple[float, float]] = {
    "kp_xy": (1.0, 40.0),
    "kp_z": (2.0, 80.0),
    "kv_xy": (0.5, 20.0),
    "kv_z": (1.0, 30.0),
    "kR_rp": (10.0, 400.0),
    "kR_yaw": (2.0, 150.0),
    "kOmega_rp": (2.0, 100.0),
    "kOmega_yaw": (1.0, 50.0),
}
SPACES = {"chadc": CHADC_SPACE, "hinf-integral": BASELINE_SPACE, "se3": SE3_SPACE}

#: baseline design whose pole radius is searched up to the gain budget (docs/guide/paper.md's rule)
BUDGET_RADIUS = {"gamma_slack": 0.1, "integral_weight": 0.3, "decay": 0.5, "radius_search": 12.0}


def space(family: str) -> dict[str, tuple[float, float]]:
    """The family's search space; ``ConfigError`` for an unknown family."""
    if family not in FAMILIES:
        raise ConfigError(f"family: expected one of {list(FAMILIES)}, got {family!r}")
    return SPACES[family]


def default_designs(family: str) -> list[dict[str, float]]:
    """The designs every search of ``family`` tries first, in this order.

    CHADC and the baseline: their shipped designs (``inner.gains = "cadc"``); the baseline
    also :data:`BUDGET_RADIUS`. SE(3): the default ``[inner.se3]`` gains.
    """
    space(family)
    if family == "se3":
        from cadc.settings import Se3Settings

        s = Se3Settings()
        return [
            {
                "kp_xy": s.kp[0], "kp_z": s.kp[2], "kv_xy": s.kv[0], "kv_z": s.kv[2],
                "kR_rp": s.kR[0], "kR_yaw": s.kR[2], "kOmega_rp": s.kOmega[0],
                "kOmega_yaw": s.kOmega[2],
            }
        ]  # fmt: skip
    from cadc.inner.synthesis.files import shipped_gains

    g = shipped_gains(family)
    d = g.design
    if isinstance(g, ChadcGains):
        return [
            {
                "gamma": g.gamma,
                "lam": g.lam,
                "observer_translational": d["observer_translational_decay"],
                "observer_rotational": d["observer_rotational_decay"],
                "decay": d["decay"],
                "radius": d["radius"],
            }
        ]
    assert isinstance(g, IntegralHinfGains)
    shipped = {
        "gamma_slack": d["gamma_slack"],
        "integral_weight": g.integral_weight,
        "decay": d["decay"],
        "radius": d["radius"],
    }
    return [shipped, dict(BUDGET_RADIUS)]


def draw_design(family: str, suggest: Any) -> dict[str, float]:
    """A design from ``suggest(name, low, high)`` (an Optuna trial's log-uniform draw), in the
    space's order; a baseline radius drawn below twice its decay is raised to 2 decay + 1."""
    d = {k: float(suggest(k, lo, hi)) for k, (lo, hi) in space(family).items()}
    if family == "hinf-integral" and d["radius"] <= 2.0 * d["decay"]:
        d["radius"] = 2.0 * d["decay"] + 1.0
    return d


def se3_gains(design: dict[str, float]) -> Se3Gains:
    """An SE(3) design's gains: x and y share the horizontal and the roll-pitch values."""
    d = design

    def axes(xy: float, z: float) -> np.ndarray:
        return np.array([xy, xy, z], dtype=float)

    return Se3Gains(
        kp=axes(d["kp_xy"], d["kp_z"]),
        kv=axes(d["kv_xy"], d["kv_z"]),
        kR=axes(d["kR_rp"], d["kR_yaw"]),
        kOmega=axes(d["kOmega_rp"], d["kOmega_yaw"]),
    )


def synthesize_design(
    family: str, design: dict[str, float], params: QuadrotorParams, max_gain: float = math.inf
) -> Gains:
    """The gains of one design (``SynthesisError`` when its LMIs fail).

    A baseline design with ``radius_search`` (instead of ``radius``) takes the largest pole
    radius up to that value whose gain stays within ``max_gain``: the equal-budget rule of
    docs/guide/paper.md, searched as one more candidate. An SE(3) design is its gains
    (:func:`se3_gains`; ``ConfigError`` unless positive and finite).
    """
    if family == "se3":
        g = se3_gains(design)
        if not (np.all(np.isfinite(g.matrix)) and np.all(g.matrix > 0)):
            raise ConfigError(f"se3 design: gains must be positive and finite, got {design}")
        return g
    if family == "chadc":
        from cadc.inner.synthesis.lmi import synthesize_chadc

        t, r = design["observer_translational"], design["observer_rotational"]
        return synthesize_chadc(
            params,
            gamma=design["gamma"],
            lam=design["lam"],
            decay=design["decay"],
            radius=design["radius"],
            observer_translational=(t, 4.0 * t),
            observer_rotational=(r, 4.0 * r),
        )
    from cadc.inner.synthesis.baseline import synthesize_integral_hinf

    return synthesize_integral_hinf(
        params,
        integral_weight=design["integral_weight"],
        gamma_slack=design["gamma_slack"],
        decay=design["decay"],
        radius=design.get("radius", design.get("radius_search", 12.0)),
        max_gain=max_gain if "radius_search" in design and math.isfinite(max_gain) else None,
    )
