"""The user's reference ``y_r(t) = [x, y, z, psi]`` (docs/reference/scenarios.md ``[reference]``).

Positions are NED [m] (z down: z = -5 is 5 m up); the yaw psi is returned in [rad] although the
configuration key takes degrees (``yaw_deg``). Each reference is a frozen, validated model with a
``kind`` discriminator and two methods: :meth:`evaluate` at one instant and
:meth:`evaluate_many` on a grid of instants. The latter runs at every MPC re-plan on the
quadrature nodes of the cost, so it is vectorised (no Python loop over the nodes).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from functools import cached_property
from typing import Annotated, Any, Literal, TypeAlias

import numpy as np
from pydantic import BeforeValidator, Field, PositiveFloat, field_validator, model_validator

from cadc._config import FrozenModel
from cadc._typing import FloatArray
from cadc.errors import as_times

__all__ = [
    "REFERENCE_KINDS",
    "CircleReference",
    "Reference",
    "StepReference",
    "Vec3",
    "WaypointsReference",
    "expect_three",
]


def expect_three(labels: str) -> Callable[[Any], Any]:
    """A pydantic before-validator: a list of the wrong length -> "expected 3 values [labels]".

    Parameters
    ----------
    labels : str
        The component names shown in the error message, e.g. ``"phi, theta, psi"``.
    """

    def check(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, list | tuple) and len(v) != 3:
            raise ValueError(f"expected 3 values [{labels}], got {len(v)}")
        return v

    return check


Vec3: TypeAlias = Annotated[tuple[float, float, float], BeforeValidator(expect_three("x, y, z"))]
"""A 3-vector ``[x, y, z]`` of finite floats (a TOML array of 3 numbers)."""


class _ReferenceBase(FrozenModel):
    def evaluate_many(self, ts: FloatArray) -> FloatArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def evaluate(self, t: float) -> FloatArray:
        """The reference at one instant.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        (4,) ndarray
            ``[x, y, z, psi]`` [m, m, m, rad].
        """
        return self.evaluate_many(np.array([float(t)]))[0]


class StepReference(_ReferenceBase):
    """A step to ``position`` and ``yaw_deg`` at time ``at``.

    For ``t < at`` the reference holds ``start_position`` / ``start_yaw_deg``. A scenario fills
    those two from its ``[initial]`` table (position and attitude yaw) when they are not given;
    built alone, an omitted start is the origin with zero yaw. For ``t >= at`` it is the target.
    """

    kind: Literal["step"] = Field("step", description="the kind of reference")
    position: Vec3 = Field(description="[m] target position, NED")
    yaw_deg: float = Field(0.0, description="[deg] target yaw")
    at: float = Field(0.0, description="[s] instant of the step")
    start_position: Vec3 | None = Field(None, description="[m] held for t < at (None: origin)")
    start_yaw_deg: float | None = Field(None, description="[deg] held for t < at (None: 0)")

    @cached_property
    def _start(self) -> FloatArray:
        p = self.start_position if self.start_position is not None else (0.0, 0.0, 0.0)
        yaw = self.start_yaw_deg if self.start_yaw_deg is not None else 0.0
        return np.array([*p, math.radians(yaw)])

    @cached_property
    def _target(self) -> FloatArray:
        return np.array([*self.position, math.radians(self.yaw_deg)])

    def evaluate_many(self, ts: FloatArray) -> FloatArray:
        """The reference on a grid of instants.

        Parameters
        ----------
        ts : (n,) ndarray
            Times [s], any order.

        Returns
        -------
        (n, 4) ndarray
            Rows ``[x, y, z, psi]`` [m, m, m, rad].
        """
        t = as_times(ts)
        out = np.empty((t.size, 4))
        out[:] = self._target
        before = t < self.at
        if before.any():
            out[before] = self._start
        return out

    def table(self) -> tuple[FloatArray, FloatArray]:
        """Exact piecewise-linear form ``(times (2,), values (2, 4))``: a jump at ``at``.

        Read as: ``values[0]`` before ``times[0]``, ``values[-1]`` from ``times[-1]`` on, linear
        in between (see :func:`interpolate_table`).
        """
        return np.array([self.at, self.at]), np.vstack([self._start, self._target])


class WaypointsReference(_ReferenceBase):
    """Piecewise linear in time through ``points`` at ``times``; constant yaw ``yaw_deg``.

    Holds the first point before ``times[0]`` and the last after ``times[-1]``.
    """

    kind: Literal["waypoints"] = Field("waypoints", description="the kind of reference")
    times: tuple[float, ...] = Field(min_length=1, description="[s] strictly increasing")
    points: tuple[Vec3, ...] = Field(min_length=1, description="[m] one NED point per time")
    yaw_deg: float = Field(0.0, description="[deg] yaw, constant")

    @field_validator("times")
    @classmethod
    def _increasing(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        for i, (a, b) in enumerate(itertools.pairwise(v)):
            if b <= a:
                raise ValueError(
                    f"times must be strictly increasing, but times[{i + 1}] = {b} "
                    f"follows times[{i}] = {a}"
                )
        return v

    @model_validator(mode="after")
    def _same_length(self) -> WaypointsReference:
        if len(self.times) != len(self.points):
            raise ValueError(
                f"times has {len(self.times)} entries but points has {len(self.points)}: "
                "give one point [x, y, z] per time"
            )
        return self

    @cached_property
    def _t(self) -> FloatArray:
        return np.asarray(self.times, dtype=float)

    @cached_property
    def _p(self) -> FloatArray:
        return np.asarray(self.points, dtype=float).reshape(-1, 3)

    def evaluate_many(self, ts: FloatArray) -> FloatArray:
        """The reference on a grid of instants.

        Parameters
        ----------
        ts : (n,) ndarray
            Times [s], any order.

        Returns
        -------
        (n, 4) ndarray
            Rows ``[x, y, z, psi]`` [m, m, m, rad].
        """
        t = as_times(ts)
        out = np.empty((t.size, 4))
        for k in range(3):  # np.interp holds the end values outside [times[0], times[-1]]
            out[:, k] = np.interp(t, self._t, self._p[:, k])
        out[:, 3] = math.radians(self.yaw_deg)
        return out

    def table(self) -> tuple[FloatArray, FloatArray]:
        """Exact piecewise-linear form ``(times (k,), values (k, 4))`` of the waypoints."""
        values = np.empty((self._t.size, 4))
        values[:, :3] = self._p
        values[:, 3] = math.radians(self.yaw_deg)
        return self._t.copy(), values


class CircleReference(_ReferenceBase):
    """A horizontal circle: ``x = cx + r cos(w t)``, ``y = cy + r sin(w t)``, ``z = cz``.

    ``w = 2 pi / P`` with the period P. Clockwise seen from above (x north, y east), starting
    due north of the centre at ``(cx + r, cy, cz)`` at t = 0; constant yaw ``yaw_deg``.
    """

    kind: Literal["circle"] = Field("circle", description="the kind of reference")
    center: Vec3 = Field(description="[m] centre, NED")
    radius: PositiveFloat = Field(description="[m] radius r")
    period: PositiveFloat = Field(description="[s] time per revolution P")
    yaw_deg: float = Field(0.0, description="[deg] yaw, constant")

    def evaluate_many(self, ts: FloatArray) -> FloatArray:
        """The reference on a grid of instants.

        Parameters
        ----------
        ts : (n,) ndarray
            Times [s], any order.

        Returns
        -------
        (n, 4) ndarray
            Rows ``[x, y, z, psi]`` [m, m, m, rad].
        """
        t = as_times(ts)
        w = 2.0 * math.pi / self.period
        cx, cy, cz = self.center
        out = np.empty((t.size, 4))
        out[:, 0] = cx + self.radius * np.cos(w * t)
        out[:, 1] = cy + self.radius * np.sin(w * t)
        out[:, 2] = cz
        out[:, 3] = math.radians(self.yaw_deg)
        return out


Reference: TypeAlias = Annotated[
    StepReference | WaypointsReference | CircleReference, Field(discriminator="kind")
]
"""Any reference; the TOML key ``kind`` ("step" | "waypoints" | "circle") picks the class."""

REFERENCE_KINDS = ("step", "waypoints", "circle")


def interpolate_table(times: FloatArray, values: FloatArray, ts: FloatArray) -> FloatArray:
    """Evaluate a piecewise-linear table at ``ts`` (the reading :meth:`StepReference.table` and
    :meth:`WaypointsReference.table` use): hold before the first and from the last time on."""
    ts = as_times(ts)
    out = np.empty((ts.size, values.shape[1]))
    for i, t in enumerate(ts):
        if t < times[0]:
            out[i] = values[0]
        elif t >= times[-1]:
            out[i] = values[-1]
        else:
            k = int(np.searchsorted(times, t, side="right") - 1)
            w = (t - times[k]) / (times[k + 1] - times[k])
            out[i] = (1.0 - w) * values[k] + w * values[k + 1]
    return out
