"""The compiled engine of :func:`cadc.sim.flatsys.simulate_flat`: any flat system's plant, flown
one re-plan segment per numba call.

Per re-plan segment (the inner steps between two re-plans) the engine

1. re-plans in Python, exactly as the numpy engine does (the same
   :class:`~cadc.flatsys.mpc.FlatMpc` calls at the same instants, so the plans are the same);
2. evaluates the plan for all the segment's inner steps at once
   (:meth:`~cadc.flatsys.mpc.FlatPlan.evaluate_many`) and the system's own flat maps on them
   (``flat_to_state_input`` with a trailing time axis: the maps are written once, in the
   system's module; :class:`~cadc.flatsys.jet.Jet` takes the axis as written);
3. flies the segment's steps in one compiled call, :func:`fly_segment_nb`: per step the error,
   the controller (:func:`~cadc.flatsys.control.linear_law_step_nb`, the twin of the
   controllers' ``step`` through their :class:`~cadc.flatsys.control.LinearLaw`), and an RK4
   step (:func:`rk4_nb`, the twin of :func:`cadc.sim.flatsys.rk4`) of the system's
   ``compiled_dynamics`` (:class:`~cadc.flatsys.system.CompiledPlant`, the twin of its
   ``dynamics``) with the input and the disturbance held, logging into preallocated arrays.

The flown states' flat outputs are computed once at the end, ``outputs`` with a trailing time
axis too, ``x`` (n, N) -> (q, N) (checked on the initial state before the flight).

The disturbance callable is sampled in Python once, before the flight, on the inner grid
``t_i = i dt`` (the instants the numpy engine calls it at): it must be a function of time alone.
After the flight the controller is left with the state the numpy engine would have left
(``load_law_state``). The numpy engine imports nothing of this module.

The kernel is compiled once, with an explicit signature in which the plant is a first-class
function type: one machine-code kernel (cached on disk) serves every system; the plant's twin
is called through a pointer, not inlined. A plant must therefore take exactly the signature
:data:`PLANT_SIGNATURE` (float64, 1-D C-contiguous writeable arrays).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol, cast

import numba
import numpy as np
from numba import types

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flatsys.control import LinearLaw, linear_law_step_nb
from cadc.flatsys.mpc import FlatMpc, FlatPlan, PlanStatus, Reference
from cadc.flatsys.system import CompiledPlant, FlatSystem
from cadc.sim.flatrun import FlatRun

_VEC, _MAT = types.float64[::1], types.float64[:, ::1]

#: what a plant's ``compiled_dynamics`` takes: ``(t, x, u, d, p, out) -> None``
PLANT_SIGNATURE = types.void(types.float64, _VEC, _VEC, _VEC, _VEC, _VEC)


class LawState(NamedTuple):
    """What the kernel advances in place: the plant's state ``x`` (n,), the observer's ``xi``
    (l,) and the integrals ``z`` (p,)."""

    x: FloatArray
    xi: FloatArray
    z: FloatArray


class SegmentRows(NamedTuple):
    """One segment's rows, ``N`` inner steps: what the kernel reads (``x_ref`` (N, n),
    ``u_ref`` (N, m), ``d`` (N, l)) and what it logs (``x`` (N, n) before each step, ``u``
    (N, m) held over it, ``d_hat`` (N, l))."""

    x_ref: FloatArray
    u_ref: FloatArray
    d: FloatArray
    x: FloatArray
    u: FloatArray
    d_hat: FloatArray


def _numba_type(value: Any) -> Any:
    return numba.typeof(value)


_LAW_TYPE = _numba_type(LinearLaw(*(np.zeros((1, 1)),) * 7, 0.0))
_STATE_TYPE = _numba_type(LawState(*(np.zeros(1),) * 3))
_ROWS_TYPE = _numba_type(SegmentRows(*(np.zeros((1, 1)),) * 6))


@twin
def rk4_nb(
    f: Callable[..., None],
    p: FloatArray,
    t: float,
    x: FloatArray,
    u: FloatArray,
    d: FloatArray,
    dt: float,
    work: FloatArray,
) -> None:
    """Twin of :func:`cadc.sim.flatsys.rk4`: one classical Runge-Kutta step of ``f`` with ``u``
    and ``d`` held, ``x`` (n,) advanced in place; ``work`` (5, n) is scratch (four stages and
    the stage's state)."""
    n = x.size
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    f(t, x, u, d, p, k1)
    for i in range(n):
        xs[i] = x[i] + dt / 2 * k1[i]
    f(t + dt / 2, xs, u, d, p, k2)
    for i in range(n):
        xs[i] = x[i] + dt / 2 * k2[i]
    f(t + dt / 2, xs, u, d, p, k3)
    for i in range(n):
        xs[i] = x[i] + dt * k3[i]
    f(t + dt, xs, u, d, p, k4)
    for i in range(n):
        x[i] = x[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@numba.njit(
    types.void(
        types.FunctionType(PLANT_SIGNATURE),
        _VEC,
        _LAW_TYPE,
        _STATE_TYPE,
        _ROWS_TYPE,
        types.int64,
        types.float64,
    ),
    cache=True,
    fastmath=False,
    nogil=True,
)
def fly_segment_nb(
    f: Callable[..., None],
    p: FloatArray,
    law: LinearLaw,
    state: LawState,
    rows: SegmentRows,
    i0: int,
    dt: float,
) -> None:
    """Fly one segment's ``N`` inner steps from step ``i0`` (``t = (i0 + j) dt``): log the
    state, step the law, RK4 the plant ``f`` with parameters ``p`` over ``dt``.

    Parameters
    ----------
    f : plant, :data:`PLANT_SIGNATURE`
    p : (r,) ndarray — the plant's parameters
    law : LinearLaw
    state : LawState — advanced in place
    rows : SegmentRows — the segment's inputs and logs
    i0 : int — the global index of the segment's first step
    dt : float — [s] inner step
    """
    x, xi, z = state
    n, m = x.size, rows.u.shape[1]
    law_work = np.empty(n + m + xi.size)
    rk_work = np.empty((5, n))
    for j in range(rows.x_ref.shape[0]):
        for i in range(n):
            rows.x[j, i] = x[i]
        linear_law_step_nb(
            law, x, rows.x_ref[j], rows.u_ref[j], xi, z, rows.u[j], rows.d_hat[j], law_work
        )
        rk4_nb(f, p, (i0 + j) * dt, x, rows.u[j], rows.d[j], dt, rk_work)


class LinearInnerLoop(Protocol):
    """A controller the compiled engine can step: one :class:`LinearLaw` and its state."""

    def reset(self, e: FloatArray) -> None: ...

    def linear_law(self) -> LinearLaw: ...

    def law_state(self) -> tuple[FloatArray, FloatArray]: ...

    def load_law_state(self, xi: FloatArray, z: FloatArray, d_hat: FloatArray) -> None: ...


def compiled_parts(system: FlatSystem, controller: object) -> tuple[Any, FloatArray, LinearLaw]:
    """The plant's twin, its parameters and the controller's law, checked: a
    :class:`~cadc.errors.ConfigError` naming the class and the missing member otherwise.

    Parameters
    ----------
    system : FlatSystem — also a :class:`~cadc.flatsys.system.CompiledPlant`
    controller : object with ``linear_law``, ``law_state``, ``load_law_state`` and ``reset``
    """
    missing = [m for m in CompiledPlant.__annotations__ if not hasattr(system, m)]
    if missing:
        raise ConfigError(
            f'engine="compiled": {type(system).__name__} lacks {", ".join(missing)} '
            "(cadc.flatsys.system.CompiledPlant: a numba twin f(t, x, u, d, p, out) of its "
            'dynamics and the vector p it reads); supply them or use engine="numpy"'
        )
    plant = cast(CompiledPlant, system)
    f = plant.compiled_dynamics
    name = f"{type(system).__name__}.compiled_dynamics"
    if not isinstance(f, numba.core.dispatcher.Dispatcher):
        bound = isinstance(getattr(f, "__func__", None), numba.core.dispatcher.Dispatcher)
        hint = ": in a class body write compiled_dynamics = staticmethod(f)" if bound else ""
        raise ConfigError(
            f"{name}: expected a numba-jitted function f(t, x, u, d, p, out), "
            f"got {type(f).__name__}{hint}"
        )
    try:
        f.compile(PLANT_SIGNATURE.args)
    except Exception as exc:  # numba's typing errors: many classes, all say why
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            f"{name}: does not compile as f(t, x, u, d, p, out) with t a float64 and five "
            f"float64 1-D arrays, returning nothing: {why}"
        ) from None
    need = ("linear_law", "law_state", "load_law_state", "reset")
    lacking = [m for m in need if not hasattr(controller, m)]
    if lacking:
        raise ConfigError(
            f'engine="compiled": the controller {type(controller).__name__} lacks '
            f'{", ".join(lacking)} (cadc.flatsys.control.LinearLaw); use engine="numpy"'
        )
    p = np.array(plant.plant_parameters, dtype=np.float64).ravel()
    return f, p, cast(LinearInnerLoop, controller).linear_law()


def _sample(
    disturbance: Callable[[float], FloatArray] | None, steps: int, l_dist: int, dt: float
) -> FloatArray:
    """(steps, l) the disturbance on the inner grid ``i dt``, sampled once."""
    if disturbance is None or steps == 0:
        return np.zeros((steps, l_dist))
    D = np.array([np.asarray(disturbance(i * dt), dtype=float) for i in range(steps)])
    if D.shape != (steps, l_dist):
        raise ConfigError(f"disturbance(t): expected ({l_dist},) per instant, got {D.shape[1:]}")
    return np.ascontiguousarray(D)


def _segment_maps(
    system: FlatSystem, plan: FlatPlan, times: FloatArray, k: int, n: int, m: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The plan (N, q, k + 1) and the flat maps' ``x_ref`` (N, n), ``u_ref`` (N, m) at
    ``times`` (N,), all at once."""
    sig = plan.evaluate_many(times, k)
    try:
        xr, ur = (np.asarray(a, dtype=float) for a in system.flat_to_state_input(sig))
    except (TypeError, ValueError, IndexError) as exc:
        raise ConfigError(
            f'engine="compiled": {type(system).__name__}.flat_to_state_input must take sigma '
            f"with a trailing time axis, {sig.shape}, and failed on it: {exc}"
        ) from None
    if xr.shape != (n, times.size) or ur.shape != (m, times.size):
        raise ConfigError(
            f'engine="compiled": {type(system).__name__}.flat_to_state_input given sigma '
            f"{sig.shape} (a trailing time axis) must return ({n}, {times.size}) and "
            f"({m}, {times.size}), got {xr.shape} and {ur.shape}"
        )
    return np.moveaxis(sig, -1, 0), xr.T, ur.T


def _outputs(system: FlatSystem, X: FloatArray, q: int) -> FloatArray:
    """(N, q) the flat outputs of the states ``X`` (N, n), in one call with a trailing axis."""
    Y = np.asarray(system.outputs(X.T), dtype=float)
    if Y.shape != (q, X.shape[0]):
        raise ConfigError(
            f'engine="compiled": {type(system).__name__}.outputs given x {X.T.shape} (a '
            f"trailing time axis) must return ({q}, {X.shape[0]}), got {Y.shape}"
        )
    return Y.T


def fly_compiled(
    system: FlatSystem,
    mpc: FlatMpc,
    controller: LinearInnerLoop,
    reference: Reference,
    duration: float,
    x0: FloatArray,
    disturbance: Callable[[float], FloatArray] | None,
    dt: float,
) -> FlatRun:
    """The closed loop of :func:`cadc.sim.flatsys.simulate_flat`, compiled per segment.

    Parameters
    ----------
    system : FlatSystem — also a :class:`~cadc.flatsys.system.CompiledPlant`
    mpc : FlatMpc — built for ``system``
    controller : LinearInnerLoop
    reference : callable, times (k,) -> (k, q)
    duration : float — [s]
    x0 : (n,) ndarray — initial state
    disturbance : callable, t -> (l,), or None — sampled on the inner grid once, here
    dt : float — [s] inner step
    """
    f, p, law = compiled_parts(system, controller)
    k, n, m = system.flat_order, len(system.state_names), len(system.input_names)
    l_dist = len(system.disturbance_names)
    steps = round(duration / dt)
    every = max(round(mpc.settings.replan_interval / dt), 1)
    D = _sample(disturbance, steps, l_dist, dt)
    x = np.array(x0, dtype=np.float64, order="C").ravel()
    _outputs(system, np.stack([x, x]), mpc.q)  # before the flight: the axis is taken
    start = system.state_to_flat(x)
    sigma0: FloatArray = np.zeros((mpc.q, mpc.c))
    sigma0[:, : start.shape[1]] = start[:, : mpc.c]
    X, XR, U = np.empty((steps, n)), np.empty((steps, n)), np.empty((steps, m))
    S, DH = np.empty((steps, mpc.q, k + 1)), np.empty((steps, l_dist))
    statuses: list[PlanStatus] = []
    plan: FlatPlan | None = None
    state = None
    for i0 in range(0, steps, every):
        t0 = i0 * dt
        if plan is not None:
            sigma0 = plan.evaluate(t0, mpc.c - 1)
        result = mpc.solve(t0, sigma0, reference)
        plan = result.plan
        statuses.append(result.status)
        i1 = min(i0 + every, steps)
        S[i0:i1], XR[i0:i1], ur = _segment_maps(system, plan, np.arange(i0, i1) * dt, k, n, m)
        if state is None:
            controller.reset(x - XR[0])
            xi, z = (np.array(a, dtype=np.float64, order="C") for a in controller.law_state())
            state = LawState(x, xi, z)
        rows = SegmentRows(
            XR[i0:i1], np.ascontiguousarray(ur), D[i0:i1], X[i0:i1], U[i0:i1], DH[i0:i1]
        )
        fly_segment_nb(f, p, law, state, rows, i0, dt)
    if state is not None:
        controller.load_law_state(state.xi, state.z, DH[-1].copy())
    t = np.arange(steps) * dt
    return FlatRun(
        t=t,
        x=X,
        x_ref=XR,
        u=U,
        sigma=S,
        outputs=_outputs(system, X, mpc.q),
        reference=np.asarray(reference(t), dtype=float).reshape(t.size, -1),
        d=D,
        d_hat=DH,
        statuses=tuple(statuses),
    )
