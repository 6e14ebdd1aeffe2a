"""Exceptions of cadc: one base class, each subclass also the matching built-in.

Offline work (loading a scenario, synthesising gains) raises these. The online loop never
raises for a failed solve or a bad measurement: it returns a status and applies a fallback.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class CadcError(Exception):
    """Base class of every error cadc raises on purpose."""


class ConfigError(CadcError, ValueError):
    """A parameter, setting or scenario is invalid; the message names the key and a fix."""


class ShapeError(ConfigError):
    """An array argument has the wrong shape: "expected (n, m), got ...". Every shape check of
    cadc raises this one class (a :class:`ConfigError`, so a ``ValueError`` too)."""


class SingularityError(CadcError, ValueError):
    """A flatness map was asked for a point where it is undefined (thrust -> 0, z'' -> g)."""


class SynthesisError(CadcError, RuntimeError):
    """An LMI synthesis failed or its answer did not pass the a-posteriori check."""


class SolverUnavailableError(CadcError, ImportError):
    """An optional solver backend was requested but its package is not installed."""


def format_validation_error(exc: object, prefix: str = "") -> str:
    """Turn a pydantic ``ValidationError`` into one readable line per problem.

    Each line names the key path (``mpc.horizon``), what was wrong and the value given.
    """
    errors = getattr(exc, "errors", None)
    if errors is None:
        return str(exc)
    lines = []
    for err in errors(include_url=False):
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "__root__")
        key = f"{prefix}{loc}" if loc else prefix.rstrip(".") or "<root>"
        msg = err.get("msg", "invalid value")
        msg = msg.removeprefix("Value error, ")
        if err.get("type") == "extra_forbidden":
            msg = "unknown key (check the spelling against the documented keys)"
        given = err.get("input")
        if err.get("type") in ("extra_forbidden", "missing") or isinstance(given, dict):
            lines.append(f"{key}: {msg}")
        else:
            lines.append(f"{key}: {msg} (got {given!r})")
    return "; ".join(lines)


def finite_matrix(
    name: str, M: object, shape: tuple[int, int], error: type[CadcError] = ShapeError
) -> Any:
    """``M`` as a float array of ``shape`` with finite entries: else :class:`ShapeError` for the
    shape, ``error`` for non-finite entries, each naming ``name``."""
    arr = np.asarray(M, dtype=float)
    if arr.shape != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name}: entries must be finite")
    return arr


def as_times(ts: object) -> Any:
    """``ts`` as a (n,) float array of times [s], else ``ShapeError``."""
    t = np.asarray(ts, dtype=float)
    if t.ndim != 1:
        raise ShapeError(f"ts: expected (n,) array of times [s], got shape {t.shape}")
    return t
