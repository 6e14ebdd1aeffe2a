"""Base class for validated, frozen configuration objects (pydantic)."""

from __future__ import annotations

from typing import Any, Self

from pydantic import BaseModel, ConfigDict, ValidationError

from cadc.errors import ConfigError, format_validation_error


class FrozenModel(BaseModel):
    """A frozen pydantic model whose validation errors are ``ConfigError``s naming the key.

    Unknown keys are errors; floats must be finite (NaN and inf are rejected).
    """

    model_config = ConfigDict(
        frozen=True, extra="forbid", allow_inf_nan=False, validate_default=True, strict=False
    )

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise ConfigError(
                f"invalid {type(self).__name__}: {format_validation_error(exc)}"
            ) from None

    # Pydantic calls an overridden __init__ for nested models too; this marker makes it
    # validate nested tables directly, so their errors keep full key paths (mpc.horizon).
    __init__.__pydantic_base_init__ = True  # type: ignore[attr-defined]

    # Equality and hashing by the validated field values only: cached derived arrays
    # (QuadrotorParams.J, .mixing) live in __dict__ and must not take part (numpy arrays
    # have no truth value), and the synthesis caches key on these objects.
    def _value_key(self) -> tuple[type, str]:
        return (type(self), self.model_dump_json())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FrozenModel):
            return NotImplemented
        return self._value_key() == other._value_key()

    def __hash__(self) -> int:
        return hash(self._value_key())

    @classmethod
    def model_validate(cls, obj: Any, **kwargs: Any) -> Self:
        """pydantic's ``model_validate``, raising ``ConfigError`` like the constructor."""
        try:
            return super().model_validate(obj, **kwargs)
        except ValidationError as exc:
            raise ConfigError(f"invalid {cls.__name__}: {format_validation_error(exc)}") from None

    @classmethod
    def validate_raw(cls, data: Any) -> Self:
        """pydantic's own ``model_validate``: raises its ``ValidationError`` (for callers that
        word the error themselves, like a scenario file's name in front)."""
        return super().model_validate(data)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "") -> FrozenModel:
        """Build from a raw mapping (a TOML table); errors name keys as ``where.key``."""
        try:
            return cls.validate_raw(data)
        except ValidationError as exc:
            prefix = f"{where}." if where else ""
            raise ConfigError(format_validation_error(exc, prefix)) from None
