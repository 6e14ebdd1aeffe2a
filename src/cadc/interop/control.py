"""cadc's linear models as python-control systems with named signals (extra ``cadc[control]``).

- :func:`hover_system`: the hover linearisation of eq. (6) (docs/guide/paper.md, erratum 2),
  inputs ``thrust, u_phi, u_theta, u_psi, d_x .. d_psi``, states and outputs the §2 state names;
- :func:`chadc_loop`: CHADC's inner loop, plant + disturbance observer (38) + law (44) joined by
  :func:`control.interconnect`, from the lumped disturbance to ``x, y, z, psi``;
- :func:`baseline_loop`: the integral H-infinity baseline, plant + error integrators + law;
- :func:`augmented_chadc_system`: the closed-loop system (46)-(48) whose norm Theorem 5.1 bounds;
- :func:`broken_loop`: a loop opened at one plant input, for :func:`control.stability_margins`.

Every loop is in error coordinates about hover (the linear model the gains were synthesised on);
the observer is its continuous form (the controller runs its exact discretisation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.indices import DIST_NAMES, INPUT_NAMES, PHI, STATE_NAMES, THETA
from cadc.inner.synthesis import ChadcGains, IntegralHinfGains, closed_loop_chadc
from cadc.interop import require
from cadc.models import hover_linearisation
from cadc.params import QuadrotorParams

__all__ = [
    "OUTPUT_NAMES",
    "augmented_chadc_system",
    "baseline_loop",
    "broken_loop",
    "chadc_loop",
    "hover_system",
]

OUTPUT_NAMES = ("x", "y", "z", "psi")
D_HAT_NAMES = tuple(f"{n}_hat" for n in DIST_NAMES)
INTEGRAL_NAMES = tuple(f"int_{n}" for n in OUTPUT_NAMES)


def _ct() -> Any:
    return require("control", "control")


def hover_system(params: QuadrotorParams, name: str = "plant") -> Any:
    """The hover linearisation ``x' = A x + B u + Bd d`` as a named :class:`control.StateSpace`.

    Inputs ``thrust [N], u_phi, u_theta, u_psi [rad/s^2], d_x .. d_psi``; states and outputs
    the 12 state names of docs/guide/conventions.md (``x, y, z, vx, ...``), output matrix the
    identity.

    Parameters
    ----------
    params : QuadrotorParams
        The vehicle the plant is linearised for.
    name : str
        The system's name in python-control (for :func:`control.interconnect`).
    """
    ct = _ct()
    A, B, Bd = hover_linearisation(params)
    return ct.ss(
        A, np.hstack([B, Bd]), np.eye(12), np.zeros((12, 10)),
        inputs=[*INPUT_NAMES, *DIST_NAMES], outputs=list(STATE_NAMES), states=list(STATE_NAMES),
        name=name,
    )  # fmt: skip


def _shift_and_cancel(params: QuadrotorParams) -> tuple[FloatArray, FloatArray]:
    """(12, 6) coordinate shift (41)-(42) of the state by ``d_hat``, and (4, 6) ``-B_u``."""
    S = np.zeros((12, 6))
    S[THETA, 0] = -1.0 / params.gravity
    S[PHI, 1] = 1.0 / params.gravity
    Bu = np.zeros((4, 6))
    Bu[0, 2] = params.mass
    Bu[1, 3] = Bu[2, 4] = Bu[3, 5] = -1.0
    return S, Bu


def _chadc_blocks(gains: ChadcGains, params: QuadrotorParams, law_outputs: list[str]) -> list[Any]:
    ct = _ct()
    A, B, Bd = hover_linearisation(params)
    L = np.asarray(gains.L, dtype=float)
    K = np.asarray(gains.K, dtype=float)
    # eq. (38): xi' = -L Bd (xi + L x) - L (A x + B u),  d_hat = xi + L x
    N = np.hstack([-L @ Bd @ L - L @ A, -L @ B])
    observer = ct.ss(
        -L @ Bd, N, np.eye(6), np.hstack([L, np.zeros((6, 4))]),
        inputs=[*STATE_NAMES, *INPUT_NAMES], outputs=list(D_HAT_NAMES),
        states=[f"xi_{i}" for i in range(6)], name="observer",
    )  # fmt: skip
    S, Bu = _shift_and_cancel(params)
    # eq. (44): u = K (x + S d_hat) + Bu d_hat
    law = ct.ss(
        np.zeros((0, 0)), np.zeros((0, 18)), np.zeros((4, 0)), np.hstack([K, K @ S + Bu]),
        inputs=[*STATE_NAMES, *D_HAT_NAMES], outputs=law_outputs, name="law",
    )  # fmt: skip
    return [hover_system(params), observer, law]


def _baseline_blocks(gains: IntegralHinfGains, law_outputs: list[str]) -> list[Any]:
    ct = _ct()
    K = np.asarray(gains.K, dtype=float)
    integrator = ct.ss(
        np.zeros((4, 4)), np.eye(4), np.eye(4), np.zeros((4, 4)),
        inputs=list(OUTPUT_NAMES), outputs=list(INTEGRAL_NAMES), states=list(INTEGRAL_NAMES),
        name="integrator",
    )  # fmt: skip
    law = ct.ss(
        np.zeros((0, 0)), np.zeros((0, 16)), np.zeros((4, 0)), K,
        inputs=[*STATE_NAMES, *INTEGRAL_NAMES], outputs=law_outputs, name="law",
    )  # fmt: skip
    return [integrator, law]


def _blocks(
    gains: ChadcGains | IntegralHinfGains, params: QuadrotorParams, law_outputs: list[str]
) -> list[Any]:
    if isinstance(gains, ChadcGains):
        return _chadc_blocks(gains, params, law_outputs)
    if isinstance(gains, IntegralHinfGains):
        return [hover_system(params), *_baseline_blocks(gains, law_outputs)]
    raise ConfigError(
        f"gains: expected ChadcGains or IntegralHinfGains, got {type(gains).__name__}"
    )


def chadc_loop(gains: ChadcGains, params: QuadrotorParams) -> Any:
    """CHADC's closed inner loop, ``d -> [x, y, z, psi]``: plant + observer (38) + law (44).

    Built with :func:`control.interconnect` from the named blocks ``plant``, ``observer`` and
    ``law``; its states are the plant's 12 and the observer's 6.

    Parameters
    ----------
    gains : ChadcGains
        The inner loop's gains (``paper_gains``, ``synthesize_chadc``, a gains file).
    params : QuadrotorParams
        The vehicle the plant is linearised for.
    """
    if not isinstance(gains, ChadcGains):
        raise ConfigError(f"gains: expected ChadcGains, got {type(gains).__name__}")
    return _loop(gains, params, "chadc_loop")


def baseline_loop(gains: IntegralHinfGains, params: QuadrotorParams) -> Any:
    """The baseline's closed loop, ``d -> [x, y, z, psi]``: plant + error integrators + law
    ``u = K [x; int e]`` (docs/guide/paper.md, erratum 8).

    Parameters
    ----------
    gains : IntegralHinfGains
        The inner loop's gains (``synthesize_integral_hinf`` or a gains file).
    params : QuadrotorParams
        The vehicle the plant is linearised for.
    """
    if not isinstance(gains, IntegralHinfGains):
        raise ConfigError(f"gains: expected IntegralHinfGains, got {type(gains).__name__}")
    return _loop(gains, params, "baseline_loop")


def _loop(gains: ChadcGains | IntegralHinfGains, params: QuadrotorParams, name: str) -> Any:
    ct = _ct()
    blocks = _blocks(gains, params, list(INPUT_NAMES))
    return ct.interconnect(
        blocks, inplist=list(DIST_NAMES), outlist=list(OUTPUT_NAMES),
        inputs=list(DIST_NAMES), outputs=list(OUTPUT_NAMES), name=name,
    )  # fmt: skip


def broken_loop(
    gains: ChadcGains | IntegralHinfGains, params: QuadrotorParams, channel: str = "u_phi"
) -> Any:
    """The loop opened at one plant input (``thrust``, ``u_phi``, ``u_theta`` or ``u_psi``),
    the other channels closed: ``L(s)`` in python-control's negative-feedback convention, so
    :func:`control.stability_margins` reads the gain and phase margins of that channel.

    Parameters
    ----------
    gains : ChadcGains or IntegralHinfGains
        The inner loop's gains (CHADC's or the baseline's).
    params : QuadrotorParams
        The vehicle the plant is linearised for.
    channel : str
        The plant input the loop is opened at.
    """
    if channel not in INPUT_NAMES:
        raise ConfigError(f"channel: expected one of {INPUT_NAMES}, got {channel!r}")
    ct = _ct()
    outs = [f"{n}_law" if n == channel else n for n in INPUT_NAMES]
    blocks = _blocks(gains, params, outs)
    # the observer reads the plant's inputs: at the break it sees the injected signal
    T = ct.interconnect(
        blocks, inplist=[channel], outlist=[f"{channel}_law"], inputs=[channel],
        outputs=[f"{channel}_law"], check_unused=False, name=f"loop_{channel}",
    )  # fmt: skip
    return -T  # u = T u at the break: positive feedback; python-control expects L = -T


def augmented_chadc_system(gains: ChadcGains, params: QuadrotorParams) -> Any:
    """The closed-loop augmented system (46)-(48), the one Theorem 5.1 bounds by gamma:
    states ``x_n (12), d_tilde (6)``, inputs ``[d_hat_x'', d_hat_y'', d_dot (6)]``, outputs
    ``x, y, z, psi``.

    Parameters
    ----------
    gains : ChadcGains
        The inner loop's gains (K and L).
    params : QuadrotorParams
        The vehicle the plant is linearised for.
    """
    ct = _ct()
    Abar, Bbar, Cm = closed_loop_chadc(gains.K, gains.L, params)
    return ct.ss(
        Abar, Bbar, Cm, np.zeros((4, 8)),
        inputs=["d_hat_x_ddot", "d_hat_y_ddot", *(f"{n}_dot" for n in DIST_NAMES)],
        outputs=list(OUTPUT_NAMES),
        states=[*(f"{n}_n" for n in STATE_NAMES), *(f"{n}_tilde" for n in DIST_NAMES)],
        name="chadc_augmented",
    )  # fmt: skip
