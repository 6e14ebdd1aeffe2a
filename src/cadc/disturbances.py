"""Physical disturbances: a force ``F_d`` [N] and a torque ``M_d`` [N m] in the body frame.

They enter eqs. (1)-(2) as printed (docs/guide/conventions.md): ``m zeta'' = m g e_z + R (F_0 +
F_d)`` and
``J Omega' = -Omega x J Omega + M_0 + M_d``. A scenario lists any number of them as
``[[disturbances]]`` tables; they are summed (:func:`sample_disturbances`). Each kind is a frozen,
validated model with a ``kind`` discriminator, :meth:`force_torque` at one instant and a
vectorised :meth:`sample` on a grid of instants.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Literal, TypeAlias

import numpy as np
from pydantic import Field, PositiveFloat, model_validator

from cadc._config import FrozenModel
from cadc._typing import FloatArray
from cadc.errors import as_times
from cadc.references import Vec3

__all__ = [
    "DISTURBANCE_KINDS",
    "Disturbance",
    "GustDisturbance",
    "SineDisturbance",
    "StepDisturbance",
    "sample_disturbances",
]

_ZERO3 = (0.0, 0.0, 0.0)


class _DisturbanceBase(FrozenModel):
    def sample(self, ts: FloatArray) -> tuple[FloatArray, FloatArray]:  # pragma: no cover
        raise NotImplementedError

    def force_torque(self, t: float) -> tuple[FloatArray, FloatArray]:
        """The disturbance at one instant.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        F : (3,) ndarray
            Body-frame force [N].
        M : (3,) ndarray
            Body-frame torque [N m].
        """
        F, M = self.sample(np.array([float(t)]))
        return F[0], M[0]


class _Windowed(_DisturbanceBase):
    """Active on ``start <= t < stop`` (``stop`` omitted: to the end of the run)."""

    start: float = Field(0.0, description="[s] switched on at this instant")
    stop: float | None = Field(None, description="[s] switched off at this instant (None: never)")

    @model_validator(mode="after")
    def _stop_after_start(self) -> _Windowed:
        if self.stop is not None and self.stop <= self.start:
            raise ValueError(
                f"stop ({self.stop} s) must come after start ({self.start} s); "
                "omit stop to keep the disturbance on to the end"
            )
        return self

    def _active(self, t: FloatArray) -> FloatArray:
        on = t >= self.start
        if self.stop is not None:
            on &= t < self.stop
        return on.astype(float)


class StepDisturbance(_Windowed):
    """Constant ``force`` and ``torque`` on ``start <= t < stop``, zero otherwise."""

    kind: Literal["step"] = Field("step", description="the kind of disturbance")
    force: Vec3 = Field(_ZERO3, description="[N] body-frame force")
    torque: Vec3 = Field(_ZERO3, description="[N m] body-frame torque")

    def sample(self, ts: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The disturbance on a grid of instants.

        Parameters
        ----------
        ts : (n,) ndarray
            Times [s].

        Returns
        -------
        F : (n, 3) ndarray
            Body-frame force [N].
        M : (n, 3) ndarray
            Body-frame torque [N m].
        """
        w = self._active(as_times(ts))[:, None]
        return w * np.asarray(self.force), w * np.asarray(self.torque)


class SineDisturbance(_Windowed):
    """``A sin(2 pi f (t - start) + phase)`` per component on ``start <= t < stop``."""

    kind: Literal["sine"] = Field("sine", description="the kind of disturbance")
    amplitude_force: Vec3 = Field(_ZERO3, description="[N] body-frame force amplitude")
    amplitude_torque: Vec3 = Field(_ZERO3, description="[N m] body-frame torque amplitude")
    frequency_hz: PositiveFloat = Field(description="[Hz] frequency f (required)")
    phase_deg: float = Field(0.0, description="[deg] phase at t = start")

    def sample(self, ts: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The disturbance on a grid of instants.

        Parameters
        ----------
        ts : (n,) ndarray
            Times [s].

        Returns
        -------
        F : (n, 3) ndarray
            Body-frame force [N].
        M : (n, 3) ndarray
            Body-frame torque [N m].
        """
        t = as_times(ts)
        arg = 2.0 * math.pi * self.frequency_hz * (t - self.start) + math.radians(self.phase_deg)
        w = (self._active(t) * np.sin(arg))[:, None]
        return w * np.asarray(self.amplitude_force), w * np.asarray(self.amplitude_torque)


class GustDisturbance(_DisturbanceBase):
    """A 1 - cos gust: ``peak (1 - cos(2 pi (t - start) / duration)) / 2`` for one duration.

    Zero outside ``start <= t < start + duration``; it rises smoothly from zero, reaches the given
    ``force`` / ``torque`` at mid-gust and falls back to zero.
    """

    kind: Literal["gust"] = Field("gust", description="the kind of disturbance")
    start: float = Field(0.0, description="[s] onset")
    duration: PositiveFloat = Field(description="[s] length of the gust (required)")
    force: Vec3 = Field(_ZERO3, description="[N] body-frame peak force")
    torque: Vec3 = Field(_ZERO3, description="[N m] body-frame peak torque")

    def sample(self, ts: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The disturbance on a grid of instants.

        Parameters
        ----------
        ts : (n,) ndarray
            Times [s].

        Returns
        -------
        F : (n, 3) ndarray
            Body-frame force [N].
        M : (n, 3) ndarray
            Body-frame torque [N m].
        """
        s = (as_times(ts) - self.start) / self.duration
        on = (s >= 0.0) & (s < 1.0)
        w = np.where(on, 0.5 * (1.0 - np.cos(2.0 * math.pi * s)), 0.0)[:, None]
        return w * np.asarray(self.force), w * np.asarray(self.torque)


Disturbance: TypeAlias = Annotated[
    StepDisturbance | SineDisturbance | GustDisturbance, Field(discriminator="kind")
]
"""Any disturbance; the TOML key ``kind`` ("step" | "sine" | "gust") picks the class."""

DISTURBANCE_KINDS = ("step", "sine", "gust")


def sample_disturbances(
    disturbances: Sequence[StepDisturbance | SineDisturbance | GustDisturbance],
    ts: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """The sum of several disturbances on a grid of instants.

    Parameters
    ----------
    disturbances : sequence of disturbance models
        May be empty (then both outputs are zero).
    ts : (n,) ndarray
        Times [s].

    Returns
    -------
    F : (n, 3) ndarray
        Total body-frame force [N].
    M : (n, 3) ndarray
        Total body-frame torque [N m].
    """
    t = as_times(ts)
    F = np.zeros((t.size, 3))
    M = np.zeros((t.size, 3))
    for d in disturbances:
        f, m = d.sample(t)
        F += f
        M += m
    return F, M
