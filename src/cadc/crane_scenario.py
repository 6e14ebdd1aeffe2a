"""Crane scenario files (``system = "crane"``, docs/guide/extra/flat-systems.md): one TOML file
describes a closed-loop run of the gantry crane of :mod:`cadc.flatsys.crane`.

The tables mirror a quadrotor scenario's where they mean the same thing (``name``,
``description``, ``duration``, ``dt``, ``[initial]``, ``[reference]``, ``[mpc]``, ``[inner]``)
and differ where the system does: ``[crane]`` is :class:`~cadc.flatsys.crane.CraneParams`;
``[reference]`` gives the load's path as waypoints in the rail's frame (x along the rail, y up,
the rail at y = 0); ``[[wind]]`` lists horizontal forces on the load per unit load mass
[m/s^2], steps or seeded gusts. :func:`cadc.scenario.load_any_scenario` reads either kind of
file; every problem is a :class:`~cadc.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, PositiveFloat, field_validator, model_validator
from scipy.signal import lfilter

from cadc._config import FrozenModel
from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flatsys.crane import CraneParams
from cadc.flatsys.mpc import FlatMpcSettings

__all__ = [
    "CraneControllerName",
    "CraneInitial",
    "CraneInner",
    "CraneMpc",
    "CraneReference",
    "CraneScenario",
    "CraneSettings",
    "GustWind",
    "StepWind",
]

CraneControllerName = Literal["chadc", "integral-lqr"]
_REL_TOL = 1e-9


class CraneSettings(FrozenModel):
    """The crane and its limits (``[crane]``): the fields of :class:`CraneParams`."""

    gravity: PositiveFloat = Field(9.81, description="[m/s^2] g")
    design_rope: PositiveFloat = Field(
        2.75, description="[m] rope length the inner loop's linearisation is taken at"
    )
    max_swing_deg: float = Field(8.0, gt=0.0, lt=90.0, description="[deg] |swing| the plan keeps")
    min_rope: PositiveFloat = Field(1.0, description="[m] the load stays this far below the rail")
    tension_margin: PositiveFloat = Field(
        2.0, description="[m/s^2] the load's vertical acceleration stays above -g + this"
    )
    max_lift_accel: PositiveFloat = Field(
        1.0, description="[m/s^2] the load's upward acceleration at most"
    )

    def params(self) -> CraneParams:
        """The :class:`CraneParams` of this table."""
        return CraneParams(**self.model_dump())


class CraneInitial(FrozenModel):
    """The initial state (``[initial]``): trolley, rope and swing, and their rates."""

    trolley: float = Field(0.0, description="[m] trolley position along the rail")
    rope: PositiveFloat = Field(3.0, description="[m] rope length")
    swing_deg: float = Field(0.0, gt=-90.0, lt=90.0, description="[deg] swing from the vertical")
    trolley_speed: float = Field(0.0, description="[m/s] trolley speed")
    rope_speed: float = Field(0.0, description="[m/s] rope length rate")
    swing_rate_deg: float = Field(0.0, description="[deg/s] swing rate")

    def state(self) -> FloatArray:
        """(6,) ``[x_c, l, theta, x_c', l', theta']`` [m, m, rad, m/s, m/s, rad/s]."""
        return np.array(
            [
                self.trolley,
                self.rope,
                math.radians(self.swing_deg),
                self.trolley_speed,
                self.rope_speed,
                math.radians(self.swing_rate_deg),
            ]
        )


class CraneReference(FrozenModel):
    """The load's path (``[reference]``): straight lines between waypoints, held after the last.

    ``times[i]`` [s] is when the load should be at ``points[i]`` = ``[x, y]`` [m] (y up, the
    rail at 0: a load below the rail has y < 0). Before ``times[0]`` the first point is held.
    """

    kind: Literal["waypoints"] = Field("waypoints", description='[-] "waypoints" (the only kind)')
    times: tuple[float, ...] = Field(description="[s] increasing, one per point")
    points: tuple[tuple[float, float], ...] = Field(description="[m] load positions [x, y]")

    @model_validator(mode="after")
    def _consistent(self) -> CraneReference:
        if len(self.times) != len(self.points) or not self.times:
            raise ValueError(
                f"times ({len(self.times)}) and points ({len(self.points)}) must have the "
                "same length, at least 1"
            )
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError(f"times must increase, got {list(self.times)}")
        return self

    def __call__(self, ts: FloatArray) -> FloatArray:
        """(k, 2) the reference at times ``ts`` (k,) [s]."""
        t = np.atleast_1d(np.asarray(ts, dtype=float))
        p = np.asarray(self.points, dtype=float)
        return np.column_stack(
            [np.interp(t, self.times, p[:, 0]), np.interp(t, self.times, p[:, 1])]
        )


class StepWind(FrozenModel):
    """A constant force on the load per unit load mass over ``[start, stop)``."""

    kind: Literal["step"] = Field("step", description="[-] a constant force over a window")
    start: float = Field(0.0, ge=0.0, description="[s] when it starts")
    stop: float | None = Field(None, description="[s] when it stops (omitted: never)")
    accel: float = Field(description="[m/s^2] force / load mass, along +x")

    @model_validator(mode="after")
    def _ordered(self) -> StepWind:
        if self.stop is not None and self.stop <= self.start:
            raise ValueError(f"stop ({self.stop}) must be after start ({self.start})")
        return self

    def sample(self, t: FloatArray) -> FloatArray:
        """(N,) the force at times ``t`` (N,) [m/s^2]."""
        stop = math.inf if self.stop is None else self.stop
        return np.where((t >= self.start) & (t < stop), self.accel, 0.0)


class GustWind(FrozenModel):
    """Gusts: a first-order (Ornstein-Uhlenbeck) process of standard deviation ``sigma`` and
    correlation time ``time_constant``, sampled exactly on the inner grid from ``seed``
    (numpy's default generator), starting from a draw of its stationary distribution."""

    kind: Literal["gust"] = Field("gust", description="[-] first-order random gusts")
    sigma: float = Field(ge=0.0, description="[m/s^2] standard deviation")
    time_constant: PositiveFloat = Field(description="[s] correlation time")
    seed: int = Field(0, ge=0, strict=True, description="[-] the gusts' random stream")

    def sample(self, t: FloatArray) -> FloatArray:
        """(N,) the gusts at the grid ``t`` (N,) of constant step [m/s^2]:
        ``w[0] = sigma n[0]``, ``w[i] = a w[i-1] + sigma sqrt(1 - a^2) n[i]``,
        ``a = exp(-dt / time_constant)``, ``n`` standard normal draws."""
        noise = np.random.default_rng(self.seed).standard_normal(t.size)
        dt = float(t[1] - t[0]) if t.size > 1 else 1.0
        a = math.exp(-dt / self.time_constant)
        drive = self.sigma * math.sqrt(1.0 - a * a) * noise
        drive[:1] = self.sigma * noise[:1]
        return np.asarray(lfilter([1.0], [1.0, -a], drive))


Wind = Annotated[StepWind | GustWind, Field(discriminator="kind")]


class CraneMpc(FrozenModel):
    """The outer loop (``[mpc]``): the fields of :class:`~cadc.flatsys.mpc.FlatMpcSettings`."""

    horizon: PositiveFloat = Field(6.0, description="[s] T")
    replan_interval: PositiveFloat = Field(0.5, description="[s] delta")
    degree: int = Field(7, ge=4, description="[-] B-spline degree (at least the flat order 4)")
    interior_knots: tuple[float, ...] = Field(
        (0.1, 0.2, 0.3, 0.45, 0.6, 0.8), description="[-] in (0, 1), increasing"
    )
    continuity: int = Field(4, ge=0, description="[-] derivatives matched at a re-plan")
    terminal_weight: float = Field(1.0, ge=0.0, description="[-] Q of eq. (21)")
    tracking_weight: float = Field(1.0, ge=0.0, description="[-] R of eq. (21)")
    acceleration_weight: float = Field(1.0, ge=0.0, description="[-] S of eq. (21)")
    hull_refinement: int = Field(4, ge=0, description="[-] knots per span in the first delta")
    hull_refinement_tail: int = Field(2, ge=0, description="[-] knots per later span")
    solver: Literal["daqp"] = Field("daqp", description="[-] QP backend")

    def settings(self) -> FlatMpcSettings:
        """The :class:`FlatMpcSettings` of this table (its own checks name the culprit)."""
        return FlatMpcSettings(**self.model_dump())


class CraneInner(FrozenModel):
    """The inner loop (``[inner]``): CHADC's LMI design, the integral LQR baseline's weights."""

    controller: CraneControllerName = Field("chadc", description='[-] "chadc" or "integral-lqr"')
    gamma: PositiveFloat = Field(0.8, description="[-] CHADC: H-infinity level of eq. (49)")
    lam: PositiveFloat = Field(0.2, description="[-] CHADC: lambda of Theorem 5.1")
    decay: PositiveFloat = Field(0.5, description="[1/s] CHADC: controller poles' Re <= -decay")
    radius: PositiveFloat = Field(4.0, description="[1/s] CHADC: controller poles' |s| <= radius")
    observer_decay: PositiveFloat = Field(
        0.5, description="[1/s] CHADC: observer poles' Re <= -observer_decay"
    )
    observer_radius: PositiveFloat = Field(
        6.0, description="[1/s] CHADC: observer poles' |s| <= observer_radius"
    )
    state_weight: tuple[float, float, float, float, float, float] = Field(
        (10.0, 10.0, 10.0, 1.0, 1.0, 1.0), description="[-] baseline: diagonal of Q"
    )
    input_weight: tuple[float, float] = Field((1.0, 1.0), description="[-] baseline: diag of R")
    integral_weight: tuple[float, float] = Field(
        (3.0, 3.0), description="[-] baseline: diagonal of the output integrals' weight"
    )

    @field_validator("state_weight", "integral_weight")
    @classmethod
    def _nonnegative(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if min(v) < 0.0:
            raise ValueError(f"weights must be >= 0, got {list(v)}")
        return v

    @field_validator("input_weight")
    @classmethod
    def _positive(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if min(v) <= 0.0:
            raise ValueError(f"weights must be > 0, got {list(v)}")
        return v


class CraneScenario(FrozenModel):
    """A closed-loop run of the gantry crane (``system = "crane"``)."""

    system: Literal["crane"] = Field(
        description='[-] "crane" (required: a file without it is a quadrotor scenario)'
    )
    name: str = Field(description="[-] scenario name (required)")
    description: str = Field("", description="[-] one line shown by `cadc scenarios`")
    duration: PositiveFloat = Field(description="[s] simulated time (required)")
    dt: PositiveFloat = Field(0.001, description="[s] inner-loop and integration step")
    crane: CraneSettings = Field(default_factory=CraneSettings)
    initial: CraneInitial = Field(default_factory=CraneInitial)
    reference: CraneReference
    mpc: CraneMpc = Field(default_factory=CraneMpc)
    inner: CraneInner = Field(default_factory=CraneInner)
    wind: tuple[Wind, ...] = ()

    @field_validator("name")
    @classmethod
    def _name_nonempty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError('expected a non-empty name, e.g. name = "my-transfer"')
        return v

    @model_validator(mode="after")
    def _consistent(self) -> CraneScenario:
        dt, delta = self.dt, self.mpc.replan_interval
        if self.duration < dt:
            raise ValueError(f"duration ({self.duration} s) must be at least one step dt ({dt} s)")
        if self.duration / dt > 10_000_000:
            raise ValueError(f"duration / dt = {self.duration / dt:.3g} steps exceeds 10000000")
        if delta > self.mpc.horizon:
            raise ValueError(
                f"mpc.replan_interval ({delta} s) must not exceed mpc.horizon "
                f"({self.mpc.horizon} s)"
            )
        k = round(delta / dt)
        if dt > delta or abs(delta - k * dt) > _REL_TOL * delta:
            raise ValueError(
                f"mpc.replan_interval ({delta} s) must be an integer multiple of dt ({dt} s)"
            )
        try:
            self.mpc.settings()
        except ConfigError as exc:
            raise ValueError(f"mpc: {exc}") from None
        x0 = self.initial.state()
        depth = x0[1] * math.cos(x0[2])
        if depth < self.crane.min_rope:
            raise ValueError(
                f"initial: the load starts {depth:.3g} m below the rail, above crane.min_rope "
                f"({self.crane.min_rope} m): lengthen initial.rope"
            )
        high = [i for i, (_, y) in enumerate(self.reference.points) if y > -self.crane.min_rope]
        if high:
            i = high[0]
            raise ValueError(
                f"reference.points[{i}]: y = {self.reference.points[i][1]} m is above the "
                f"lowest the rope allows, -crane.min_rope = {-self.crane.min_rope} m (y is up, "
                "the rail at 0)"
            )
        if abs(self.initial.swing_deg) > self.crane.max_swing_deg:
            raise ValueError(
                f"initial.swing_deg ({self.initial.swing_deg}) is beyond crane.max_swing_deg "
                f"({self.crane.max_swing_deg})"
            )
        return self

    @property
    def n_steps(self) -> int:
        """Number of inner steps: ``round(duration / dt)``."""
        return round(self.duration / self.dt)

    def wind_samples(self) -> FloatArray:
        """(N, 1) the wind on the load at every inner step ``i dt`` [m/s^2]: the sum of the
        ``[[wind]]`` entries (zeros without any)."""
        t = np.arange(self.n_steps) * self.dt
        total = np.zeros(t.size)
        for w in self.wind:
            total += w.sample(t)
        return total[:, None]

    def with_controller(self, name: str) -> CraneScenario:
        """A copy with ``inner.controller`` replaced (validated: chadc, integral-lqr)."""
        inner = CraneInner.from_dict({**self.inner.model_dump(), "controller": name}, "inner")
        return self.model_copy(update={"inner": inner})
