"""The embeddable controller (docs/guide/embedding.md): cadc's outer and inner loops behind one
stepping method.

``Controller.update(t, measurement)`` is what the simulator's numpy engine calls at every inner
step (:mod:`cadc.sim.engine_numpy`): the MPC re-plans every ``replan_interval`` from the
measurement and the thrust the rotors applied at the previous step, the flat maps turn the plan
into the reference pair, and the inner controller (CHADC or the baseline, with the actuator
chain of Remark 1) returns the rotor speeds. The plant, its sensors and the world stay outside:
what a user embeds in their own loop is the block the tests fly.

Example::

    ctl = cadc.Controller.from_scenario(cadc.load_scenario("paper-square"))
    ctl.reset(0.0, x0)
    cmd = ctl.update(t, measurement)   # every dt
    cmd.rotor_speeds, cmd.thrust, cmd.torques, cmd.u, cmd.flags
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import TypeAdapter, ValidationError

from cadc._numba import constant
from cadc._typing import FloatArray
from cadc.errors import ConfigError, ShapeError, format_validation_error
from cadc.flags import StepFlag
from cadc.flat.plan import Plan, reference_at
from cadc.inner.build import Gains, build_inner_controller
from cadc.inner.control import CompositeController, InnerController
from cadc.inner.step import control_step_nb, law_arrays
from cadc.outer.mpc import FlatnessMPC, MpcResult, ReferenceLike
from cadc.params import QuadrotorParams
from cadc.references import Reference
from cadc.scenario import Scenario
from cadc.settings import InnerSettings, MpcSettings

__all__ = ["Command", "Controller", "as_reference"]

_REFERENCE = TypeAdapter(Reference)


@dataclass(frozen=True, slots=True)
class Command:
    """What one :meth:`Controller.update` asks of the vehicle (arrays read-only copies).

    Attributes
    ----------
    rotor_speeds : (4,) ndarray — [rad/s] rotor speeds within ``[0, omega_max]`` (the controller's
        model), in the rotor order of the mixing after eq. (2)
    rotor_speeds_sq : (4,) ndarray — [rad^2/s^2] their squares, as the mixing uses them
    thrust : float — [N] collective thrust the rotors give
    torques : (3,) ndarray — [N m] body torques (FRD) the rotors give
    u : (4,) ndarray — applied [thrust N, u_phi, u_theta, u_psi rad/s^2] of eq. (5)
    u_commanded : (4,) ndarray — what the law asked for, before the rotor limits
    x_ref : (12,) ndarray — the reference state the inner loop followed (state layout)
    u_ref : (4,) ndarray — the reference input (feed-forward)
    ref_accel : (3,) ndarray — [m/s^2] the plan's acceleration
    d_hat : (6,) ndarray — the disturbance estimate (NaN for the baseline and SE(3): none)
    flags : StepFlag — fallbacks, saturation, rejected measurement
    replanned : bool — True when the MPC re-planned in this update
    """

    rotor_speeds: FloatArray
    rotor_speeds_sq: FloatArray
    thrust: float
    torques: FloatArray
    u: FloatArray
    u_commanded: FloatArray
    x_ref: FloatArray
    u_ref: FloatArray
    ref_accel: FloatArray
    d_hat: FloatArray
    flags: StepFlag
    replanned: bool


def as_reference(reference: Any, name: str = "reference") -> ReferenceLike:
    """A scenario's reference (a model or its table as a dict) or an object with
    ``evaluate_many``, checked.

    Parameters
    ----------
    reference : Reference, dict or object
        A ``StepReference``, ``WaypointsReference`` or ``CircleReference``, its table as a dict
        with ``kind``, or an object with ``evaluate_many(ts) -> (k, 4)``.
    name : str
        The argument's name, for the error message.

    Raises
    ------
    ConfigError
        Naming ``name`` when it is neither, or when it does not return finite (k, 4) values at
        t = 0.
    """
    if isinstance(reference, dict):
        try:
            reference = _REFERENCE.validate_python(reference)
        except ValidationError as exc:
            raise ConfigError(f"{name}: {format_validation_error(exc)}") from None
    if not callable(getattr(reference, "evaluate_many", None)):
        raise ConfigError(
            f"{name}: expected a reference (StepReference, WaypointsReference, "
            f"CircleReference or its table as a dict with 'kind') or an object with "
            f"evaluate_many(ts) -> (k, 4), got {type(reference).__name__}"
        )
    try:
        probe = np.asarray(reference.evaluate_many(np.array([0.0, 1.0])), dtype=float)
    except Exception as exc:
        raise ConfigError(f"{name}: evaluate_many failed: {type(exc).__name__}: {exc}") from None
    if probe.shape != (2, 4):
        raise ShapeError(
            f"{name}: evaluate_many(ts (2,)) must return (2, 4) [x, y, z, psi], got {probe.shape}"
        )
    if not np.all(np.isfinite(probe)):
        raise ConfigError(f"{name}: evaluate_many returned non-finite values at t = 0, 1 s")
    return reference


def _frozen(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


class Controller:
    """cadc's closed-loop controller for one vehicle: MPC outer loop + CHADC/baseline/SE(3) inner
    loop.

    Parameters
    ----------
    params : QuadrotorParams — the controller's model of the vehicle
    mpc : MpcSettings — the outer loop (``replan_interval`` a multiple of ``dt``)
    inner : InnerSettings — the inner loop (controller, gains)
    reference : a scenario's reference, its dict, or an object with ``evaluate_many(ts) -> (k, 4)``
    dt : float — [s] the period at which :meth:`update` is called
    solver : str, optional — QP backend, overriding ``mpc.solver``
    gains : ChadcGains, IntegralHinfGains or Se3Gains, optional — instead of resolving
        ``inner.gains`` (``inner.se3`` for the SE(3) controller)
    compiled : bool — each :meth:`update` one compiled call (default) or the Python blocks

    Raises
    ------
    ConfigError (ShapeError for shapes) naming the argument, for a bad reference, non-finite
    or missing parameters, a ``dt`` that does not divide ``replan_interval``, or gains of the
    wrong shape or kind.
    """

    def __init__(
        self,
        params: QuadrotorParams | dict[str, Any],
        mpc: MpcSettings | dict[str, Any],
        inner: InnerSettings | dict[str, Any],
        reference: Any,
        dt: float,
        *,
        solver: str | None = None,
        gains: Gains | None = None,
        compiled: bool = True,
    ) -> None:
        vehicle: QuadrotorParams = _settings("params", QuadrotorParams, params)
        outer_settings: MpcSettings = _settings("mpc", MpcSettings, mpc)
        inner_settings: InnerSettings = _settings("inner", InnerSettings, inner)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ConfigError(f"dt: expected a step in seconds, got {dt!r}") from None
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"dt: expected a positive finite step [s], got {dt!r}")
        delta = outer_settings.replan_interval
        steps = round(delta / dt)
        if steps < 1 or abs(delta - steps * dt) > 1e-9 * delta:
            raise ConfigError(
                f"dt: {dt} s must divide mpc.replan_interval ({delta} s) a whole number of times"
            )
        outer = FlatnessMPC(outer_settings, vehicle, as_reference(reference), solver=solver)
        inner_ctl = build_inner_controller(inner_settings, vehicle, dt, gains)
        self._bind(outer, inner_ctl, dt, compiled)

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        *,
        solver: str | None = None,
        gains: Gains | None = None,
        compiled: bool = True,
    ) -> Controller:
        """The controller a scenario flies: its vehicle model, [mpc], [inner], reference, dt."""
        if not isinstance(scenario, Scenario):
            raise ConfigError(
                f"scenario: expected a cadc.Scenario (cadc.load_scenario), got "
                f"{type(scenario).__name__}"
            )
        return cls(
            scenario.vehicle, scenario.mpc, scenario.inner, scenario.reference, scenario.dt,
            solver=solver, gains=gains, compiled=compiled,
        )  # fmt: skip

    @classmethod
    def from_parts(
        cls, mpc: FlatnessMPC, inner: InnerController, dt: float, compiled: bool = False
    ) -> Controller:
        """A controller on blocks built elsewhere (the simulator keeps their statistics); the
        numpy engine steps it on the Python blocks (``compiled=False``)."""
        self = cls.__new__(cls)
        self._bind(mpc, inner, float(dt), compiled)
        return self

    def _bind(self, mpc: FlatnessMPC, inner: InnerController, dt: float, compiled: bool) -> None:
        self.mpc = mpc
        self.inner = inner
        #: True: each step is one compiled call (:func:`cadc.inner.step.control_step_nb`) on
        #: the law's own state arrays (``inner`` then holds only the gains); False: the Python
        #: blocks, as the numpy engine runs them
        self.compiled = bool(compiled)
        if self.compiled:
            self._law = law_arrays(inner)
            self._xi = np.zeros(6)
            self._integral = np.zeros(4)
            self._d_hat_state = np.zeros(6)
            self._out = np.zeros((8, 12))
            self._work = (
                np.zeros((4, 5)), np.zeros(12), np.zeros(4), np.zeros(12), np.zeros(64),
                np.zeros(4), np.zeros(4), np.zeros(3), np.zeros(64),
            )  # fmt: skip
            self._cp = constant(mpc.params.packed)
            law = self._law
            #: what every compiled step passes after the plan, time and measurement (the same
            #: arrays, advanced in place)
            self._step_args = (
                law.law, law.K, law.L, law.Phi, law.Gamma, law.envelope, law.S, law.pv, law.E,
                law.Gamma_d, self._cp, dt, self._xi, self._integral, self._d_hat_state,
                self._out, *self._work,
            )  # fmt: skip
        self.params: QuadrotorParams = mpc.params
        self.dt = dt
        self.replan_interval = float(mpc.settings.replan_interval)
        self._plan: Plan | None = None
        self._mpc_flag = 0
        self._thrust = self.params.hover_thrust
        self._next_replan = -math.inf
        self._t_last = -math.inf
        self._pending: ReferenceLike | None = None
        self._last: MpcResult | None = None
        self._nan = np.full(12, np.nan)

    # ------------------------------------------------------------------ state
    @property
    def plan(self) -> Plan | None:
        """The plan being flown (None before :meth:`reset`)."""
        return self._plan

    @property
    def last_replan(self) -> MpcResult | None:
        """The outcome of the latest re-plan."""
        return self._last

    def reset(self, t: float, state: Any) -> None:
        """Start (again) at time ``t`` from ``state``: plan, observer.

        Raises ShapeError / ConfigError for a state of the wrong shape or with non-finite
        entries (the start must be known; the online :meth:`update` never raises).

        Parameters
        ----------
        t : float
            [s] the time of the start.
        state : (12,) array_like
            The vehicle's state, in cadc's state layout (NED, Euler angles).
        """
        x = np.asarray(state, dtype=float)
        if x.shape != (12,):
            raise ShapeError(f"state: expected shape (12,), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ConfigError("state: entries must be finite to start from it")
        t = float(t)
        if not math.isfinite(t):
            raise ConfigError(f"t: expected a finite time [s], got {t!r}")
        self._start(t, x)

    def _start(self, t: float, x: FloatArray) -> None:
        """Plan from the measurement ``x`` at ``t`` and start the law there; as the simulator
        does, a non-finite ``x`` gets the MPC's hold plan and the law starts on the plan."""
        self.mpc.plan = None
        self.mpc.reset_disturbance()  # a new flight: no estimate yet, the rows unshifted
        self._plan = None
        self._thrust = self.params.hover_thrust
        self._replan(t, x)
        assert self._plan is not None
        x_ref = reference_at(self._plan, t, self.params)[0]
        self.inner.reset(x if np.all(np.isfinite(x)) else x_ref, x_ref)
        if self.compiled:
            self._integral[:] = 0.0
            if isinstance(self.inner, CompositeController):
                self._xi[:] = self.inner.observer.xi
                self._d_hat_state[:] = 0.0
            else:
                self._d_hat_state[:] = np.nan
        self._t_last = t

    def set_reference(self, reference: Any) -> None:
        """Fly ``reference`` from the next re-plan on.

        Parameters
        ----------
        reference : Reference, dict or object
            A scenario's reference, its table as a dict, or an object with ``evaluate_many``.
            Raises ConfigError naming ``reference`` when it is bad.
        """
        self._pending = as_reference(reference)

    # ------------------------------------------------------------------ online
    def _replan(self, t: float, x: FloatArray) -> None:
        if self._pending is not None:
            self.mpc.set_reference(self._pending)
            self._pending = None
        self.mpc.set_disturbance(self._estimate())
        res = self.mpc.step(t, x, self._thrust)
        self._last = res
        self._plan = res.plan
        self._breaks = np.ascontiguousarray(res.plan.breaks, dtype=np.float64)
        self._coeffs = np.ascontiguousarray(res.plan.coeffs, dtype=np.float64)
        self._mpc_flag = res.step_flags
        self._next_replan = t + self.replan_interval

    def _estimate(self) -> FloatArray | None:
        """The inner loop's latest disturbance estimate (6,) for the MPC's rows, or None."""
        if self._plan is None:
            return None
        if self.compiled:
            return self._d_hat_state
        held = getattr(self.inner, "_d_hat", None)
        return None if held is None else np.asarray(held)

    def update(self, t: float, measurement: Any) -> Command:
        """One control step at time ``t`` from ``measurement``.

        Re-plans first when ``replan_interval`` has passed since the last re-plan (the first
        call without :meth:`reset` starts there, as the simulator's first step). Never raises: a
        measurement that is not 12 finite numbers flies the feed-forward with the observer held
        (``StepFlag.MEASUREMENT_REJECTED``), as in the simulator; a non-finite ``t`` counts as
        one ``dt`` after the previous call.

        Parameters
        ----------
        t : float
            [s] the time of the measurement.
        measurement : (12,) array_like
            The measured state, in cadc's state layout; may hold NaN.
        """
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t):
            t = self._t_last + self.dt if math.isfinite(self._t_last) else 0.0
        try:
            x = np.asarray(measurement, dtype=float).reshape(12)
        except (TypeError, ValueError):
            x = self._nan
        started = self._plan is None
        due = not started and t >= self._next_replan - 0.5 * self.dt
        if started:  # no reset: start here, as the simulator does at its first step
            self._start(t, x)
        elif due:
            self._replan(t, x)
        replanned = started or due
        assert self._plan is not None
        self._t_last = t
        if self.compiled:
            return self._update_compiled(t, x, replanned)
        x_ref, u_ref, acc, ref_flag = reference_at(self._plan, t, self.params)
        out = self.inner.step(x, x_ref, u_ref)
        self._thrust = float(out.u_applied[0])
        wrench = self.params.mixing @ out.rotor_sq_applied
        return Command(
            rotor_speeds=_frozen(np.sqrt(out.rotor_sq_applied)),
            rotor_speeds_sq=_frozen(out.rotor_sq_applied),
            thrust=float(wrench[0]),
            torques=_frozen(wrench[1:4]),
            u=_frozen(out.u_applied),
            u_commanded=_frozen(out.u_commanded),
            x_ref=_frozen(x_ref),
            u_ref=_frozen(u_ref),
            ref_accel=_frozen(acc),
            d_hat=_frozen(out.d_hat),
            flags=StepFlag(out.flags | self._mpc_flag | ref_flag),
            replanned=replanned,
        )

    def _update_compiled(self, t: float, x: FloatArray, replanned: bool) -> Command:
        x = np.ascontiguousarray(x, dtype=np.float64)
        flags = control_step_nb(self._breaks, self._coeffs, t, x, *self._step_args)
        o = self._out.copy()
        o.setflags(write=False)  # the command's arrays are read-only views of this copy
        self._thrust = float(o[3, 0])
        return Command(
            rotor_speeds=o[5, 4:8],
            rotor_speeds_sq=o[5, :4],
            thrust=float(o[4, 4]),
            torques=o[4, 5:8],
            u=o[3, :4],
            u_commanded=o[2, :4],
            x_ref=o[0],
            u_ref=o[1, :4],
            ref_accel=o[7, :3],
            d_hat=o[6, :6],
            flags=StepFlag(flags | self._mpc_flag),
            replanned=replanned,
        )


def _settings(name: str, cls: type[Any], value: Any) -> Any:
    """``value`` as a validated ``cls`` (a dict is validated; errors name ``name``)."""
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        try:
            return cls(**value)
        except ConfigError as exc:
            raise ConfigError(f"{name}: {exc}") from None
    raise ConfigError(f"{name}: expected {cls.__name__} or a dict of its keys, got {value!r}")
