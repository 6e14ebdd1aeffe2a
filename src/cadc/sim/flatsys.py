"""The closed loop of any :class:`~cadc.flatsys.system.FlatSystem`: the numpy engine, and the
entry to the compiled one.

Outer loop: :class:`~cadc.flatsys.mpc.FlatMpc` re-plans every ``replan_interval`` from the
previous plan at the re-plan instant (the first plan from the initial state). Inner loop, every
``dt``: the plan's flat outputs and derivatives, the system's flat maps to ``x_ref, u_ref``, the
controller's input, held over the step while the plant's ``dynamics`` are integrated by RK4 with
the disturbance held too.

``engine="numpy"`` (this module) runs that loop step by step in Python; ``engine="compiled"``
(:mod:`cadc.sim.flatsys_numba`, imported only then) evaluates the plan and the flat maps for a
whole re-plan segment at once and flies its steps in one numba call, on the system's compiled
plant (:class:`~cadc.flatsys.system.CompiledPlant`). The two agree to rounding
(``tests/test_flatsys_engine.py``); this module imports nothing compiled, so each checks the other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flatsys.mpc import FlatMpc, PlanStatus, Reference
from cadc.flatsys.system import FlatSystem
from cadc.sim.flatrun import FlatRun

#: the engines of :func:`simulate_flat`
ENGINES = ("numpy", "compiled")


class InnerLoop(Protocol):
    def reset(self, e: FloatArray) -> None: ...

    def step(self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray) -> FloatArray: ...


def rk4(
    f: Callable[[float, FloatArray, FloatArray, FloatArray], FloatArray],
    t: float,
    x: FloatArray,
    u: FloatArray,
    d: FloatArray,
    dt: float,
) -> FloatArray:
    """One classical Runge-Kutta step of ``x' = f(t, x, u, d)`` with ``u`` and ``d`` held."""
    k1 = f(t, x, u, d)
    k2 = f(t + dt / 2, x + dt / 2 * k1, u, d)
    k3 = f(t + dt / 2, x + dt / 2 * k2, u, d)
    k4 = f(t + dt, x + dt * k3, u, d)
    return np.asarray(x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))


def simulate_flat(
    system: FlatSystem,
    mpc: FlatMpc,
    controller: InnerLoop,
    reference: Reference,
    duration: float,
    x0: FloatArray,
    disturbance: Callable[[float], FloatArray] | None = None,
    dt: float = 1e-3,
    engine: str = "numpy",
) -> FlatRun:
    """Fly ``system`` for ``duration`` [s] from ``x0`` (n,) under ``disturbance(t)`` (l,).

    The compiled engine needs the system's :class:`~cadc.flatsys.system.CompiledPlant` members,
    flat maps and ``outputs`` that take a trailing time axis, and a controller with a
    :class:`~cadc.flatsys.control.LinearLaw` (both of :mod:`cadc.flatsys.control` have one);
    it samples ``disturbance`` on the inner grid once, before the flight.

    Parameters
    ----------
    system : FlatSystem — its ``dynamics`` is the plant, its flat maps give the references
    mpc : FlatMpc — built for ``system``
    controller : object with ``reset(e)`` and ``step(x, x_ref, u_ref) -> u``
    reference : callable, times (k,) -> (k, q) — what the plan tracks
    duration : float — [s]
    x0 : (n,) ndarray — initial state
    disturbance : callable, t -> (l,), optional — zero when omitted
    dt : float — [s] inner-loop and integration step
    engine : str — ``"numpy"`` (step by step in Python) or ``"compiled"`` (numba, per segment)

    Raises
    ------
    ConfigError
        for an unknown engine, a controller built for another ``dt``, or a system or
        controller the compiled engine cannot fly
    """
    if engine not in ENGINES:
        raise ConfigError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    ctl_dt = getattr(controller, "dt", dt)
    if abs(ctl_dt - dt) > 1e-12 * dt:
        raise ConfigError(
            f"{type(controller).__name__} was built for steps of {ctl_dt} s, the loop's dt is "
            f"{dt} s: build it with the loop's dt"
        )
    if engine == "compiled":
        from cadc.sim.flatsys_numba import fly_compiled

        return fly_compiled(system, mpc, controller, reference, duration, x0, disturbance, dt)  # type: ignore[arg-type]
    k = system.flat_order
    l_dist = len(system.disturbance_names)
    steps = round(duration / dt)
    every = max(round(mpc.settings.replan_interval / dt), 1)
    x = np.asarray(x0, dtype=float).copy()
    start = system.state_to_flat(x)
    sigma0: FloatArray = np.zeros((mpc.q, mpc.c))
    sigma0[:, : start.shape[1]] = start[:, : mpc.c]
    logs: dict[str, list[FloatArray]] = {key: [] for key in ("t", "x", "xr", "u", "s", "d", "dh")}
    statuses: list[PlanStatus] = []
    plan = None
    for i in range(steps):
        t = i * dt
        if i % every == 0:
            if plan is not None:
                sigma0 = plan.evaluate(t, mpc.c - 1)
            result = mpc.solve(t, sigma0, reference)
            plan = result.plan
            statuses.append(result.status)
        sig = plan.evaluate(t, k)  # type: ignore[union-attr]
        x_ref, u_ref = system.flat_to_state_input(sig)
        if i == 0:
            controller.reset(x - x_ref)
        u = controller.step(x, x_ref, u_ref)
        d = np.zeros(l_dist) if disturbance is None else np.asarray(disturbance(t), dtype=float)
        for key, v in zip(logs, (np.array([t]), x, x_ref, u, sig, d), strict=False):
            logs[key].append(np.array(v, dtype=float))
        logs["dh"].append(np.array(getattr(controller, "d_hat", np.zeros(l_dist)), dtype=float))
        x = rk4(system.dynamics, t, x, u, d, dt)
    t_arr = np.concatenate(logs["t"])
    X = np.array(logs["x"])
    return FlatRun(
        t=t_arr,
        x=X,
        x_ref=np.array(logs["xr"]),
        u=np.array(logs["u"]),
        sigma=np.array(logs["s"]),
        outputs=np.array([system.outputs(xi) for xi in X]),
        reference=np.asarray(reference(t_arr), dtype=float).reshape(t_arr.size, -1),
        d=np.array(logs["d"]),
        d_hat=np.array(logs["dh"]),
        statuses=tuple(statuses),
    )
