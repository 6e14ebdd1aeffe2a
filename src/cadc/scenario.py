"""Scenario files (docs/reference/scenarios.md): one TOML file describes a whole closed-loop run.

:func:`load_scenario` takes a built-in name (a file in the package folder ``cadc/scenarios``,
listed by :func:`builtin_scenarios` and ``cadc scenarios``) or the path of a TOML file, and
returns a frozen, validated :class:`Scenario`. Every problem (a missing file, TOML syntax, an
unknown key, a wrong type or vector length, a non-finite number, an impossible value) is a
:class:`~cadc.errors.ConfigError` with one line that starts with the file name and names the key,
e.g. ``my.toml: mpc.horizon: Input should be greater than 0 (got -1.0)``.
"""

from __future__ import annotations

import difflib
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, TypeAlias

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    Field,
    PositiveFloat,
    ValidationError,
    field_validator,
    model_validator,
)

from cadc._config import FrozenModel
from cadc._typing import FloatArray
from cadc.crane_scenario import CraneScenario
from cadc.disturbances import DISTURBANCE_KINDS, Disturbance
from cadc.errors import ConfigError, format_validation_error
from cadc.models.rotation import body_rates_to_euler_rates
from cadc.params import QuadrotorParams
from cadc.references import (
    REFERENCE_KINDS,
    Reference,
    StepReference,
    Vec3,
    expect_three,
)
from cadc.settings import InnerSettings, MpcSettings, hover_feasibility_problem
from cadc.world import DragSettings, FaultSettings, MotorSettings, SensorSettings, WindSettings

__all__ = [
    "MAX_STEPS",
    "InitialSettings",
    "PlantSettings",
    "Scenario",
    "builtin_scenarios",
    "load_any_scenario",
    "load_scenario",
]

#: the systems a scenario file may name (``system = "..."``; "quadrotor" when omitted)
SYSTEMS = ("quadrotor", "crane")
#: the kinds of a crane scenario's ``[[wind]]`` entries
WIND_KINDS = ("step", "gust")

MAX_STEPS = 10_000_000
"""Most inner steps (duration / dt) a scenario may ask for."""

_REL_TOL = 1e-9
_ZERO3 = (0.0, 0.0, 0.0)
_PACKAGE = "cadc.scenarios"

Attitude: TypeAlias = Annotated[
    tuple[float, float, float], BeforeValidator(expect_three("phi, theta, psi"))
]
BodyRates: TypeAlias = Annotated[
    tuple[float, float, float], BeforeValidator(expect_three("p, q, r"))
]


class PlantSettings(FrozenModel):
    """The simulated vehicle (``[plant]``): a model choice and optional parameter overrides.

    Every field of :class:`~cadc.params.QuadrotorParams` may be given to model a mismatch between
    the controller's model (``[vehicle]``) and the simulated vehicle; ``None`` (omitted) keeps the
    ``[vehicle]`` value.
    """

    model: Literal["rigid-body", "nominal"] = Field(
        "rigid-body", description='"rigid-body" (eqs 1-4, mixing, limits) or "nominal" (eq 6)'
    )
    mass: PositiveFloat | None = Field(None, description="[kg] simulated mass")
    inertia: tuple[PositiveFloat, PositiveFloat, PositiveFloat] | None = Field(
        None, description="[kg m^2] simulated diagonal inertia"
    )
    arm_length: PositiveFloat | None = Field(None, description="[m] simulated arm length")
    thrust_coefficient: PositiveFloat | None = Field(
        None, description="[N/(rad/s)^2] simulated rho"
    )
    torque_coefficient: PositiveFloat | None = Field(
        None, description="[N m/(rad/s)^2] simulated kappa"
    )
    max_rotor_speed: PositiveFloat | None = Field(None, description="[rad/s] simulated omega_max")
    gravity: PositiveFloat | None = Field(None, description="[m/s^2] simulated g")
    drag: DragSettings | None = Field(None, description="air drag; None: no drag")
    motors: MotorSettings | None = Field(None, description="rotor dynamics; None: ideal rotors")

    @field_validator("inertia", mode="before")
    @classmethod
    def _inertia_is_three(cls, v: object) -> object:
        if isinstance(v, list | tuple) and len(v) != 3:
            raise ValueError(f"expected 3 values [Jxx, Jyy, Jzz], got {len(v)}")
        return v

    def overrides(self) -> dict[str, Any]:
        """The vehicle parameters this table changes: ``{field: value}`` of the given keys."""
        dumped = self.model_dump(exclude={"model", "drag", "motors"})
        return {k: v for k, v in dumped.items() if v is not None}

    def params(self, vehicle: QuadrotorParams) -> QuadrotorParams:
        """The simulated vehicle's parameters: ``vehicle`` with this table's overrides applied.

        Parameters
        ----------
        vehicle : QuadrotorParams
            The controller's model (``[vehicle]``).

        Returns
        -------
        QuadrotorParams
            Validated; equal to ``vehicle`` when nothing is overridden.
        """
        changes = self.overrides()
        if not changes:
            return vehicle
        try:
            return QuadrotorParams(**{**vehicle.model_dump(), **changes})
        except ConfigError as exc:
            raise ConfigError(f"plant: {exc}") from None


class InitialSettings(FrozenModel):
    """The initial state (``[initial]``), in user units; :meth:`state` gives eq. (6) coordinates."""

    position: Vec3 = Field(_ZERO3, description="[m] NED")
    velocity: Vec3 = Field(_ZERO3, description="[m/s] NED")
    attitude_deg: Attitude = Field(_ZERO3, description="[deg] [phi, theta, psi]")
    body_rates: BodyRates = Field(_ZERO3, description="[rad/s] body frame [p, q, r]")

    @field_validator("attitude_deg")
    @classmethod
    def _not_singular(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if abs(v[0]) >= 90.0 or abs(v[1]) >= 90.0:
            raise ValueError(
                "roll and pitch must lie strictly between -90 and 90 deg "
                "(the Euler-rate map of eq. 3 is singular at +-90 deg)"
            )
        return v

    def state(self) -> FloatArray:
        """The initial state in eq. (6) coordinates.

        The body rates Omega are turned into Euler-angle rates by ``eta_dot = Psi(eta)^-1 Omega``
        (eq. 3).

        Returns
        -------
        (12,) ndarray
            ``[x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]``
            [m, m/s, rad, rad/s].
        """
        eta = np.radians(np.asarray(self.attitude_deg, dtype=float))
        eta_dot = body_rates_to_euler_rates(eta, np.asarray(self.body_rates, dtype=float))
        return np.concatenate(
            [np.asarray(self.position, float), np.asarray(self.velocity, float), eta, eta_dot]
        )


def _clean_loc(loc: tuple[int | str, ...]) -> tuple[str, ...]:
    """``('disturbances', 0, 'step', 'stop')`` -> ``('disturbances[0]', 'stop')``.

    Drops the discriminator tag pydantic puts in the location of a tagged union member and writes
    list indices the way a TOML reader thinks of them.
    """
    out: list[str] = []
    for i, part in enumerate(loc):
        if isinstance(part, str) and i > 0:
            if loc[0] == "reference" and i == 1 and part in REFERENCE_KINDS:
                continue
            if loc[0] == "disturbances" and i == 2 and part in DISTURBANCE_KINDS:
                continue
            if loc[0] == "wind" and i == 2 and part in WIND_KINDS:
                continue
        if isinstance(part, int) and out:
            out[-1] = f"{out[-1]}[{part}]"
        else:
            out.append(str(part))
    return tuple(out)


class _Errors:
    """Quacks like a ``ValidationError`` for :func:`format_validation_error`."""

    def __init__(self, errors: list[Any]) -> None:
        self._errors = errors

    def errors(self, include_url: bool = False) -> list[Any]:
        return self._errors


_MISSING_HINTS = {
    "name": ': add name = "my-mission"',
    "duration": ": add duration = 30.0 (simulated time, s)",
    "reference": ': add a [reference] table with kind = "step", "waypoints" or "circle"',
}


def _format_errors(exc: ValidationError) -> str:
    """One line: the problems of ``exc`` joined by "; ", each naming its key path."""
    lines: list[str] = []
    for err in exc.errors(include_url=False):
        loc = _clean_loc(tuple(err.get("loc", ())))
        path = ".".join(loc)
        ctx = err.get("ctx") or {}
        kind = err.get("type")
        if kind == "union_tag_not_found":
            tags = {"reference": REFERENCE_KINDS, "wind": WIND_KINDS}.get(
                loc[0] if loc else "", DISTURBANCE_KINDS
            )
            lines.append(f"{path}.kind: missing: give kind = one of {', '.join(map(repr, tags))}")
        elif kind == "union_tag_invalid":
            lines.append(
                f"{path}.kind: unknown kind {ctx.get('tag')!r}: expected one of "
                f"{ctx.get('expected_tags')}"
            )
        elif kind == "missing":
            lines.append(f"{path}: required key missing{_MISSING_HINTS.get(path, '')}")
        elif not loc:  # a cross-field check of the scenario itself: its message names the keys
            lines.append(str(err.get("msg", "invalid scenario")).removeprefix("Value error, "))
        else:
            lines.append(format_validation_error(_Errors([{**err, "loc": loc}])))
    return "; ".join(lines)


class Scenario(FrozenModel):
    """A whole closed-loop run (docs/reference/scenarios.md): vehicle, plant, initial state,
    reference, controllers.

    Build it with :func:`load_scenario` from a TOML file, or directly from keyword arguments /
    :meth:`model_validate` on a dict with the TOML layout. A ``step`` reference without
    ``start_position`` / ``start_yaw_deg`` gets them from ``[initial]`` (its position and yaw).
    """

    name: str = Field(description="scenario name (required)")
    description: str = Field("", description="one line shown by `cadc scenarios`")
    duration: PositiveFloat = Field(description="[s] simulated time (required)")
    dt: PositiveFloat = Field(0.001, description="[s] inner-loop and integration step")
    vehicle: QuadrotorParams = Field(default_factory=QuadrotorParams)
    plant: PlantSettings = Field(default_factory=PlantSettings)
    initial: InitialSettings = Field(default_factory=InitialSettings)
    reference: Reference
    mpc: MpcSettings = Field(default_factory=MpcSettings)
    inner: InnerSettings = Field(default_factory=InnerSettings)
    disturbances: tuple[Disturbance, ...] = ()
    # The real world (docs/real-world.md, cadc.world): each table optional, None = the paper's
    # ideal world.
    seed: int = Field(0, ge=0, strict=True, description="[-] root of the flight's random streams")
    wind: WindSettings | None = Field(None, description="[wind]; None: still air")
    sensors: SensorSettings | None = Field(None, description="[sensors]; None: the exact state")
    faults: FaultSettings | None = Field(None, description="[faults]; None: no faults")

    def __init__(self, **data: Any) -> None:
        try:
            BaseModel.__init__(self, **data)
        except ValidationError as exc:
            raise ConfigError(f"invalid Scenario: {_format_errors(exc)}") from None

    __init__.__pydantic_base_init__ = True  # type: ignore[attr-defined]  # see FrozenModel

    @field_validator("name")
    @classmethod
    def _name_nonempty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError('expected a non-empty name, e.g. name = "my-mission"')
        return v

    @model_validator(mode="before")
    @classmethod
    def _fill_step_start(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        ref = data.get("reference")
        if not (isinstance(ref, dict) and ref.get("kind") == "step") and not isinstance(
            ref, StepReference
        ):
            return data
        raw_initial = data.get("initial", {})
        try:
            initial = (
                raw_initial
                if isinstance(raw_initial, InitialSettings)
                else InitialSettings.model_validate(raw_initial)
            )
        except (ValidationError, ConfigError):
            return data  # reported by the main validation, under its key
        fill = {"start_position": initial.position, "start_yaw_deg": initial.attitude_deg[2]}
        new_ref: Any
        if isinstance(ref, StepReference):
            update = {k: v for k, v in fill.items() if getattr(ref, k) is None}
            new_ref = ref.model_copy(update=update) if update else ref
        else:
            new_ref = {**fill, **ref}
        return {**data, "reference": new_ref}

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        dt, delta = self.dt, self.mpc.replan_interval
        if self.duration < dt:
            raise ValueError(f"duration ({self.duration} s) must be at least one step dt ({dt} s)")
        if self.duration / dt > MAX_STEPS:
            raise ValueError(
                f"duration / dt = {self.duration / dt:.3g} steps exceeds {MAX_STEPS}: "
                "shorten the duration or raise dt"
            )
        if dt > delta:
            raise ValueError(
                f"dt ({dt} s) must not exceed mpc.replan_interval ({delta} s): "
                "the MPC re-plans on the inner-loop grid"
            )
        problem = hover_feasibility_problem(
            self.mpc, self.vehicle.mass, self.vehicle.gravity, self.vehicle.max_thrust
        )
        if problem is not None:
            raise ValueError(problem)
        motors = self.plant.motors
        top = self.plant_params().max_rotor_speed
        if motors is not None and motors.min_speed >= (motors.max_speed or top):
            raise ValueError(
                f"plant.motors.min_speed ({motors.min_speed} rad/s) must be below the rotors' "
                f"top speed ({motors.max_speed or top} rad/s)"
            )
        k = round(delta / dt)
        if abs(delta - k * dt) > _REL_TOL * delta:
            raise ValueError(
                f"mpc.replan_interval ({delta} s) must be an integer multiple of dt ({dt} s): "
                f"e.g. replan_interval = {k * dt:g} or dt = {delta / max(k, 1):g}"
            )
        return self

    @property
    def n_steps(self) -> int:
        """Number of inner steps: ``round(duration / dt)``."""
        return round(self.duration / self.dt)

    @property
    def steps_per_replan(self) -> int:
        """Inner steps between two MPC re-plans: ``round(replan_interval / dt)``."""
        return round(self.mpc.replan_interval / self.dt)

    def initial_state(self) -> FloatArray:
        """(12,) initial state in eq. (6) coordinates [m, m/s, rad, rad/s]; see
        :meth:`InitialSettings.state`."""
        return self.initial.state()

    def plant_params(self) -> QuadrotorParams:
        """Parameters of the simulated vehicle: ``[vehicle]`` with ``[plant]``'s overrides."""
        return self.plant.params(self.vehicle)

    def with_controller(self, name: str) -> Scenario:
        """A copy with ``inner.controller`` replaced (validated: chadc, hinf-integral, se3)."""
        raw = {**self.inner.model_dump(), "controller": name}
        inner = InnerSettings.from_dict(raw, "inner")  # errors name inner.controller
        return self.model_copy(update={"inner": inner})


# -- loading -------------------------------------------------------------------------------------


def _builtin_files() -> dict[str, Any]:
    folder = resources.files(_PACKAGE)
    return {
        entry.name.removesuffix(".toml"): entry
        for entry in folder.iterdir()
        if entry.name.endswith(".toml") and entry.is_file()
    }


def builtin_scenarios() -> dict[str, str]:
    """The built-in scenarios, name -> description, sorted by name (for ``cadc scenarios``)."""
    out = {}
    for name, entry in sorted(_builtin_files().items()):
        try:
            raw = tomllib.loads(entry.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:  # a packaging bug, not a user error
            raise ConfigError(f"built-in scenario {name}: invalid TOML: {exc}") from None
        out[name] = str(raw.get("description", ""))
    return out


def _read_source(name_or_path: str | os.PathLike[str]) -> tuple[str, str]:
    """(label for messages, TOML text) of a built-in name or a file path."""
    text_name = os.fspath(name_or_path)
    builtins = _builtin_files()
    if isinstance(name_or_path, str) and text_name in builtins:
        return text_name, builtins[text_name].read_text(encoding="utf-8")
    path = Path(text_name)
    label = text_name
    if path.is_dir():
        raise ConfigError(f"{label}: is a directory, expected a scenario TOML file")
    if not path.exists():
        close = difflib.get_close_matches(text_name, list(builtins), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ConfigError(
            f"no scenario '{text_name}': not a built-in name (run `cadc scenarios`) "
            f"and no file at {text_name}{hint}"
        )
    try:
        return label, path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{label}: not a UTF-8 text file ({exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read the file ({exc.strerror})") from None


def _read_raw(name_or_path: str | os.PathLike[str]) -> tuple[str, str, dict[str, Any]]:
    """(label, system, the TOML's tables without ``system``) of a scenario file."""
    label, text = _read_source(name_or_path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: invalid TOML: {exc}") from None
    system = raw.pop("system", "quadrotor")
    if system not in SYSTEMS:
        raise ConfigError(
            f"{label}: system: unknown system {system!r}: expected one of "
            f"{', '.join(map(repr, SYSTEMS))}"
        )
    return label, str(system), raw


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a quadrotor scenario.

    Parameters
    ----------
    name_or_path : str or path-like
        A built-in scenario name (see :func:`builtin_scenarios`) or the path of a TOML file.
        A string that is a built-in name wins over a file of that name in the working folder.

    Returns
    -------
    Scenario
        Frozen and validated.

    Raises
    ------
    ConfigError
        One line that starts with the file name (or the built-in name) and names the culprit:
        a missing file, a directory, TOML syntax (with the line), unknown keys, wrong types or
        vector lengths, non-finite numbers, impossible values, a scenario of another system
        (``system = "crane"``: :func:`load_any_scenario` reads it).
    """
    return _quadrotor(*_read_raw(name_or_path))


def _quadrotor(label: str, system: str, raw: dict[str, Any]) -> Scenario:
    if system != "quadrotor":
        raise ConfigError(
            f"{label}: system = {system!r}: a {system} scenario, not a quadrotor's "
            "(`cadc run` flies it; campaigns and the design search fly quadrotors)"
        )
    try:
        return Scenario.validate_raw(raw)
    except ValidationError as exc:
        crane = "crane" in raw or isinstance(raw.get("wind"), list)
        hint = ' (a crane scenario? add system = "crane" at the top)' if crane else ""
        raise ConfigError(f"{label}: {_format_errors(exc)}{hint}") from None


def load_any_scenario(name_or_path: str | os.PathLike[str]) -> Scenario | CraneScenario:
    """Read and validate a scenario of any system: a :class:`Scenario` (``system =
    "quadrotor"``, or no ``system`` key) or a :class:`~cadc.crane_scenario.CraneScenario`
    (``system = "crane"``). Errors as :func:`load_scenario`'s.

    Parameters
    ----------
    name_or_path : str or path-like
        A built-in scenario name or the path of a TOML file.
    """
    label, system, raw = _read_raw(name_or_path)
    if system == "quadrotor":
        return _quadrotor(label, system, raw)
    try:
        return CraneScenario.validate_raw({"system": system, **raw})
    except ValidationError as exc:
        raise ConfigError(f"{label}: {_format_errors(exc)}") from None
