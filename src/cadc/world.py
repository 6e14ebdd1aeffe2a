"""The real world (docs/real-world.md): the scenario tables beyond the paper, and the flight's
random numbers.

Tables (each optional; a scenario without them flies exactly as before):

- ``seed`` — root of every random stream of a flight;
- ``[wind]`` — mean wind (at 20 ft, log shear profile) and Dryden turbulence
  (:mod:`cadc.models.wind`);
- ``[plant.drag]`` — parasitic and rotor drag (:mod:`cadc.models.drag`), the only way the wind
  reaches the vehicle;
- ``[plant.motors]`` — first-order rotor speeds, limits, per-rotor thrust scale
  (:mod:`cadc.models.motors`);
- ``[sensors]`` — what the controllers see (:mod:`cadc.models.sensors`);
- ``[faults]`` with ``[[faults.rotor]]`` — bad values, failed QPs, degraded rotors.

Random streams: ``numpy.random.SeedSequence(seed).spawn(len(STREAMS))``, child i for
``STREAMS[i]`` (the order is part of the contract: adding a stream appends to it). Each stream is
drawn in full before the flight (:func:`draw_world`), so both engines fly the same numbers and a
table that is absent does not shift the numbers of another.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Literal, TypeAlias

import numpy as np
from pydantic import (
    BeforeValidator,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    ValidationInfo,
    field_validator,
)

from cadc._config import FrozenModel
from cadc._typing import BoolArray, FloatArray, IntArray
from cadc.models.drag import HUMMINGBIRD_PARASITIC, HUMMINGBIRD_ROTOR
from cadc.models.sensors import channel_faults, dropouts, sensor_noise
from cadc.models.wind import TURBULENCE_W20, turbulence_noise
from cadc.references import Vec3, expect_three

__all__ = [
    "STREAMS",
    "DragSettings",
    "FaultSettings",
    "MotorSettings",
    "RotorFault",
    "SensorSettings",
    "WindSettings",
    "WorldDraws",
    "draw_world",
    "world_streams",
]

STREAMS = ("turbulence", "sensor_noise", "dropouts", "channel_faults", "qp_failures", "vehicle")
"""The flight's random streams, in spawn order (``vehicle`` is kept for randomised vehicles)."""

Probability: TypeAlias = Annotated[float, Field(ge=0.0, le=1.0)]


def _expect(n: int, labels: str) -> Callable[[object], object]:
    def check(v: object) -> object:
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, list | tuple) and len(v) != n:
            raise ValueError(f"expected {n} values [{labels}], got {len(v)}")
        return v

    return check


NonNeg3: TypeAlias = Annotated[
    tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat],
    BeforeValidator(expect_three("x, y, z")),
]
NonNeg4: TypeAlias = Annotated[
    tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat, NonNegativeFloat],
    BeforeValidator(_expect(4, "rotor 1, 2, 3, 4")),
]


class WindSettings(FrozenModel):
    """``[wind]``: NED mean wind at 20 ft and MIL-F-8785C low-altitude Dryden turbulence.

    The intensity is a name (``turbulence``) or a wind speed at 20 ft (``w20``), not both.
    """

    mean: Vec3 = Field((0.0, 0.0, 0.0), description="[m/s] NED, at 6 m (20 ft) above ground")
    turbulence: Literal["none", "light", "moderate", "severe"] | None = Field(
        None, description="named intensity (W20 = 7.7/15.4/23.2 m/s); omitted: none, or w20"
    )
    w20: NonNegativeFloat | None = Field(None, description="[m/s] instead of a named intensity")
    model: Literal["dryden"] = Field("dryden", description="MIL-F-8785C low-altitude Dryden")
    shear: Literal["log", "none"] = Field(
        "log", description='"log": MIL-F-8785C profile W20 ln(h/z0)/ln(20/z0); "none": uniform'
    )
    min_airspeed: PositiveFloat = Field(
        1.0, description="[m/s] floor on the airspeed that sets the Dryden timescales (hover)"
    )

    @field_validator("w20")
    @classmethod
    def _one_intensity(cls, v: float | None, info: ValidationInfo) -> float | None:
        named = info.data.get("turbulence")
        if v is not None and named is not None:
            raise ValueError(
                f"give either turbulence = {named!r} or w20, not both "
                f"({named!r} is w20 = {TURBULENCE_W20[named]:.4g} m/s)"
            )
        return v

    @property
    def w20_mps(self) -> float:
        """[m/s] the turbulence intensity as a wind speed at 20 ft (0: no turbulence)."""
        if self.w20 is not None:
            return float(self.w20)
        return TURBULENCE_W20[self.turbulence or "none"]

    @property
    def turbulent(self) -> bool:
        """Whether there is any turbulence to generate."""
        return self.w20_mps > 0.0


class DragSettings(FrozenModel):
    """``[plant.drag]``: defaults are RotorPy's AscTec Hummingbird (0.5 kg) set."""

    parasitic: NonNeg3 = Field(
        HUMMINGBIRD_PARASITIC, description="[N/(m/s)^2] body axes: F = -|v_a| diag(c) v_a"
    )
    rotor: NonNeg3 = Field(
        HUMMINGBIRD_ROTOR,
        description="[N/((m/s)(rad/s))] per rotor: H_i = -omega_i diag(k) v_a,i (k_d, k_d, k_z)",
    )


class MotorSettings(FrozenModel):
    """``[plant.motors]``: first-order rotor speeds, limits and per-rotor thrust scale."""

    time_constant: NonNegativeFloat = Field(0.0, description="[s] tau; 0: ideal (as before)")
    min_speed: NonNegativeFloat = Field(0.0, description="[rad/s] lowest rotor speed")
    max_speed: PositiveFloat | None = Field(
        None, description="[rad/s] omitted: the plant's max_rotor_speed"
    )
    thrust_scale: NonNeg4 = Field(
        (1.0, 1.0, 1.0, 1.0), description="[-] per rotor; < 1 is a degraded rotor"
    )

    @field_validator("max_speed")
    @classmethod
    def _above_min(cls, v: float | None, info: ValidationInfo) -> float | None:
        low = info.data.get("min_speed")
        if v is not None and low is not None and v <= low:
            raise ValueError(f"must exceed min_speed ({low} rad/s)")
        return v


class SensorSettings(FrozenModel):
    """``[sensors]``: what the controllers see; the plant keeps the true state."""

    position_noise: NonNegativeFloat = Field(0.0, description="[m] standard deviation per axis")
    velocity_noise: NonNegativeFloat = Field(0.0, description="[m/s] standard deviation")
    attitude_noise_deg: NonNegativeFloat = Field(0.0, description="[deg] standard deviation")
    rate_noise_deg: NonNegativeFloat = Field(
        0.0, description="[deg/s] standard deviation, body rates"
    )
    position_bias: Vec3 = Field((0.0, 0.0, 0.0), description="[m] constant offset")
    velocity_bias: Vec3 = Field((0.0, 0.0, 0.0), description="[m/s] constant offset")
    attitude_bias_deg: Vec3 = Field((0.0, 0.0, 0.0), description="[deg] offset, roll pitch yaw")
    rate_bias_deg: Vec3 = Field((0.0, 0.0, 0.0), description="[deg/s] offset, body rates")
    delay_steps: int = Field(
        0, ge=0, strict=True, description="[steps] delay, in whole inner steps"
    )
    dropout_probability: Probability = Field(
        0.0, description="[-] per step: the whole measurement is missing"
    )

    @field_validator("delay_steps", mode="before")
    @classmethod
    def _whole_steps(cls, v: object) -> object:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(
                "expected a whole number of inner steps (an integer, e.g. delay_steps = 2; "
                "a delay of 5 ms at dt = 1 ms is 5 steps)"
            )
        return v

    def sigmas(self) -> FloatArray:
        """(4,) standard deviations [m, m/s, rad, rad/s] of the four groups."""
        return np.array(
            [
                self.position_noise,
                self.velocity_noise,
                math.radians(self.attitude_noise_deg),
                math.radians(self.rate_noise_deg),
            ]
        )

    def bias(self) -> FloatArray:
        """(12,) bias, columns [p, v, eta, Omega] [m, m/s, rad, rad/s]."""
        return np.concatenate(
            [
                np.asarray(self.position_bias, float),
                np.asarray(self.velocity_bias, float),
                np.radians(np.asarray(self.attitude_bias_deg, float)),
                np.radians(np.asarray(self.rate_bias_deg, float)),
            ]
        )


class RotorFault(FrozenModel):
    """``[[faults.rotor]]``: from ``at`` on, rotor ``rotor`` gives ``thrust_scale`` of its thrust.

    Rotors are numbered 1-4 in the order of cadc's mixing matrix.
    """

    rotor: int = Field(
        ge=1, le=4, strict=True, description="[-] rotor number, 1-4 in cadc's mixing order"
    )
    at: NonNegativeFloat = Field(0.0, description="[s] onset of the fault")
    thrust_scale: NonNegativeFloat = Field(description="[-] factor on the rotor's thrust")


class FaultSettings(FrozenModel):
    """``[faults]``: bad measurement values, failed QPs, degraded rotors."""

    nan_probability: Probability = Field(
        0.0, description="[-] per step and channel: the value arrives as NaN or +-inf"
    )
    qp_failure_probability: Probability = Field(
        0.0, description="[-] per re-plan: the QP is made to fail"
    )
    rotor: tuple[RotorFault, ...] = Field((), description="rotor faults")

    def rotor_arrays(self) -> tuple[IntArray, FloatArray, FloatArray]:
        """(rotor index 0-based (m,), onset [s] (m,), scale (m,)) of the rotor faults."""
        return (
            np.array([f.rotor - 1 for f in self.rotor], dtype=np.int64),
            np.array([f.at for f in self.rotor], dtype=float),
            np.array([f.thrust_scale for f in self.rotor], dtype=float),
        )


# -- the random numbers of a flight ---------------------------------------------------------------


def world_streams(seed: int) -> dict[str, np.random.Generator]:
    """One numpy Generator per name of :data:`STREAMS`, spawned in that order from ``seed``."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {n: np.random.default_rng(c) for n, c in zip(STREAMS, children, strict=True)}


@dataclass(frozen=True, slots=True)
class WorldDraws:
    """Every random number of a flight, drawn before it (``None``: that table is absent).

    turbulence : (n + 1, 5) — white noise of the Dryden filters (row 0: initial state)
    sensor_noise : (n, 12) — [p, v, eta, Omega] noise in SI units
    dropped : (n,) bool — whole measurement missing
    channel_faults : (n, 12) — 0.0, NaN or +-inf, added to the measurement
    qp_failures : (n_replans,) bool — the re-plan's QP is made to fail
    """

    turbulence: FloatArray | None
    sensor_noise: FloatArray | None
    dropped: BoolArray | None
    channel_faults: FloatArray | None
    qp_failures: BoolArray | None


def draw_world(
    seed: int,
    n_steps: int,
    n_replans: int,
    wind: WindSettings | None,
    sensors: SensorSettings | None,
    faults: FaultSettings | None,
) -> WorldDraws:
    """Draw a flight's random numbers from its seed (:func:`world_streams`).

    Parameters
    ----------
    seed : int — the scenario's ``seed``
    n_steps : int — inner steps of the flight
    n_replans : int — MPC re-plans of the flight (``ceil(n_steps / steps_per_replan)``)
    wind, sensors, faults : the scenario's tables, or None
    """
    rng = world_streams(seed)
    turbulence = None
    if wind is not None and wind.turbulent:
        turbulence = turbulence_noise(rng["turbulence"], n_steps)
    noise = dropped = None
    if sensors is not None:
        noise = sensor_noise(rng["sensor_noise"], n_steps, sensors.sigmas())
        dropped = dropouts(rng["dropouts"], n_steps, sensors.dropout_probability)
    bad = qp = None
    if faults is not None:
        bad = channel_faults(rng["channel_faults"], n_steps, faults.nan_probability)
        qp = rng["qp_failures"].random(n_replans) < faults.qp_failure_probability
    return WorldDraws(turbulence, noise, dropped, bad, qp)
