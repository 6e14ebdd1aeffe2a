"""Fly a crane scenario (:class:`~cadc.crane_scenario.CraneScenario`): its crane, plan,
controller and wind, through the generic closed loop :func:`cadc.sim.flatsys.simulate_flat`.

- CHADC: the LMI gains of :func:`cadc.inner.synthesis.synthesize_linear_chadc` on the crane's
  linearisation, the observer and the compensation of :class:`cadc.flatsys.CompositeController`;
- the baseline, ``integral-lqr``: :func:`cadc.flatsys.integral_lqr` with the scenario's weights,
  no observer (:class:`cadc.flatsys.IntegralController`).

The verdict is true to what happened: ``completed``, or ``diverged`` at the first step whose
state is not finite, whose rope went slack (the tension the radial equation needs,
``g cos(theta) + l theta'^2 - l'' + ...``, turned non-positive), or whose swing passed 90°.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from cadc._typing import FloatArray
from cadc.crane_scenario import CraneScenario
from cadc.errors import SynthesisError
from cadc.flatsys import (
    CompositeController,
    FlatMpc,
    GantryCrane,
    IntegralController,
    PlanStatus,
    integral_lqr,
)
from cadc.inner.synthesis import synthesize_linear_chadc
from cadc.sim.flatsys import FlatRun, InnerLoop, simulate_flat

__all__ = [
    "CraneFlight",
    "CraneMetrics",
    "PlanCounts",
    "build_controller",
    "crane_metrics",
    "crane_verdict",
    "fly_crane",
    "rope_tension",
]


@dataclass(frozen=True, slots=True)
class PlanCounts:
    """The re-plans: how many, how many did not solve, and each status's count."""

    solves: int
    failures: int
    statuses: dict[str, int]


@dataclass(frozen=True, slots=True)
class CraneMetrics:
    """What ``metrics.json`` holds for a crane flight (units in the names; angles in degrees;
    the rope's tension per unit load mass [m/s^2]; ``None`` where there is no value: no finite
    tension, no wall time). ``metrics["key"]`` reads an entry as in that file."""

    scenario: str
    controller: str
    status: str
    message: str
    duration_s: float
    tracking_rmse_m: float
    plan_rmse_m: float
    max_swing_deg: float
    swing_within_limit_fraction: float
    plan_max_swing_deg: float
    swing_limit_deg: float
    min_rope_tension: float | None
    mpc: PlanCounts
    wall_time_s: float
    realtime_factor: float | None
    system: str = "crane"

    def to_dict(self) -> dict[str, Any]:
        """The ``metrics.json`` dictionary, ``system`` first."""
        out = {"system": self.system, **dataclasses.asdict(self)}
        return out

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]


@dataclass(frozen=True, eq=False)
class CraneFlight:
    """A flown crane scenario.

    Attributes
    ----------
    scenario : CraneScenario — what was flown (with the controller flown)
    crane : GantryCrane
    run : FlatRun — the samples
    metrics : CraneMetrics — what ``metrics.json`` holds (:func:`crane_metrics`)
    """

    scenario: CraneScenario
    crane: GantryCrane
    run: FlatRun
    metrics: CraneMetrics

    @property
    def ok(self) -> bool:
        """Whether the flight completed."""
        return self.metrics.status == "completed"

    @property
    def message(self) -> str:
        """The verdict in words."""
        return self.metrics.message


def build_controller(sc: CraneScenario, crane: GantryCrane) -> InnerLoop:
    """The inner loop ``sc.inner.controller`` names, designed on ``crane``'s linearisation.

    Parameters
    ----------
    sc : CraneScenario
    crane : GantryCrane
    """
    model, inner = crane.linearisation(), sc.inner
    if inner.controller == "chadc":
        try:
            gains = synthesize_linear_chadc(
                model,
                gamma=inner.gamma,
                lam=inner.lam,
                decay=inner.decay,
                radius=inner.radius,
                observer_decay=inner.observer_decay,
                observer_radius=inner.observer_radius,
            )
        except SynthesisError as exc:
            raise SynthesisError(f"{sc.name}: inner (chadc): {exc}") from None
        return CompositeController(model, gains.K, gains.L, sc.dt)
    K, Ki = integral_lqr(
        model,
        np.diag(inner.state_weight),
        np.diag(inner.input_weight),
        np.diag(inner.integral_weight),
    )
    return IntegralController(model, K, Ki, sc.dt)


def rope_tension(crane: GantryCrane, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
    """(N,) the rope's tension per unit load mass [m/s^2] along the rope, from the radial
    equation of the load: ``T/m = g cos(theta) + l theta'^2 - l'' - a_c sin(theta) + w
    sin(theta)``.

    Parameters
    ----------
    crane : GantryCrane
    x : (N, 6) ndarray — states
    u : (N, 2) ndarray — inputs ``[a_c, a_l]``
    d : (N, 1) ndarray — wind on the load per unit mass
    """
    th, rope, dth = x[:, 2], x[:, 1], x[:, 5]
    s, c = np.sin(th), np.cos(th)
    g = crane.params.gravity
    return np.asarray(g * c + rope * dth**2 - u[:, 1] - u[:, 0] * s + d[:, 0] * s)


def crane_verdict(crane: GantryCrane, run: FlatRun) -> tuple[str, str, int]:
    """(status, message, steps flown well): ``completed`` or ``diverged`` at the first step
    with a non-finite state, a slack rope or a swing beyond 90°.

    Parameters
    ----------
    crane : GantryCrane
    run : FlatRun
    """
    finite = np.all(np.isfinite(run.x), axis=1) & np.all(np.isfinite(run.u), axis=1)
    with np.errstate(invalid="ignore"):
        tension = rope_tension(crane, run.x, run.u, run.d)
        swung = np.abs(run.x[:, 2]) >= math.pi / 2
    checks = (
        (~finite, "the state or the input is not finite"),
        (finite & (tension <= 0.0), "the rope went slack (tension <= 0)"),
        (finite & swung, "the load swung beyond 90 degrees"),
    )
    firsts = [(int(np.argmax(bad)), why) for bad, why in checks if bad.any()]
    if not firsts:
        return "completed", "completed", run.t.size
    i, why = min(firsts)
    return "diverged", f"diverged at t = {run.t[i]:.3f} s: {why}", i


def crane_metrics(sc: CraneScenario, crane: GantryCrane, run: FlatRun, wall: float) -> CraneMetrics:
    """The flight's figures: verdict, RMSE to the reference and to the plan, the largest swing
    flown and planned against the limit, the re-plans, the wall time.

    Parameters
    ----------
    sc : CraneScenario
    crane : GantryCrane
    run : FlatRun
    wall : float — [s] wall-clock time of the flight
    """
    status, message, good = crane_verdict(crane, run)
    ok = slice(0, max(good, 1))
    upto = slice(0, min(good + 1, run.t.size))  # with the step that went wrong
    with np.errstate(invalid="ignore"):
        tension = rope_tension(crane, run.x[upto], run.u[upto], run.d[upto])
        swing = np.abs(np.degrees(run.x[ok, 2]))
    to_plan = run.outputs[ok] - run.sigma[ok, :, 0]
    to_ref = run.outputs[ok] - run.reference[ok]
    planned = np.arctan2(-run.sigma[:, 0, 2], run.sigma[:, 1, 2] + crane.params.gravity)
    statuses = [s.value for s in run.statuses]
    return CraneMetrics(
        scenario=sc.name,
        controller=sc.inner.controller,
        status=status,
        message=message,
        duration_s=sc.duration,
        tracking_rmse_m=float(np.sqrt(np.mean(np.sum(to_ref**2, axis=1)))),
        plan_rmse_m=float(np.sqrt(np.mean(np.sum(to_plan**2, axis=1)))),
        max_swing_deg=float(np.max(swing)),
        swing_within_limit_fraction=float(np.mean(swing <= crane.params.max_swing_deg)),
        plan_max_swing_deg=float(np.degrees(np.max(np.abs(planned)))),
        swing_limit_deg=crane.params.max_swing_deg,
        min_rope_tension=float(np.nanmin(tension)) if np.isfinite(tension).any() else None,
        mpc=PlanCounts(
            solves=len(statuses),
            failures=sum(s != PlanStatus.SOLVED.value for s in statuses),
            statuses={v: statuses.count(v) for v in sorted(set(statuses))},
        ),
        wall_time_s=wall,
        realtime_factor=sc.duration / wall if wall > 0 else None,
    )


def fly_crane(
    sc: CraneScenario,
    controller: str | None = None,
    engine: str = "numpy",
) -> CraneFlight:
    """Fly ``sc`` (with ``controller`` in place of ``sc.inner.controller`` when given).

    Parameters
    ----------
    sc : CraneScenario
    controller : {"chadc", "integral-lqr"}, optional
    engine : {"numpy", "compiled"} — the closed loop's engine
    """
    if controller is not None:
        sc = sc.with_controller(controller)
    crane = GantryCrane(sc.crane.params())
    inner = build_controller(sc, crane)
    mpc = FlatMpc(crane, sc.mpc.settings())
    wind = sc.wind_samples()
    dt = sc.dt

    def disturbance(t: float) -> FloatArray:
        return np.asarray(wind[min(round(t / dt), wind.shape[0] - 1)])

    if engine == "compiled":  # its loading is not the flight's
        import cadc.sim.flatsys_numba  # noqa: F401

    start = time.perf_counter()
    with np.errstate(all="ignore"):  # a diverging flight is judged by crane_verdict
        run = simulate_flat(
            crane,
            mpc,
            inner,
            sc.reference,
            sc.duration,
            sc.initial.state(),
            disturbance,
            dt,
            engine=engine,
        )
    wall = time.perf_counter() - start
    return CraneFlight(sc, crane, run, crane_metrics(sc, crane, run, wall))
