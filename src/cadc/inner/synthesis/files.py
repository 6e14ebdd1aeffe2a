"""Gains files (TOML) written by ``cadc synth`` and read by scenarios; the synthesis report text."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from cadc._typing import FloatArray
from cadc.errors import ConfigError, ShapeError
from cadc.inner.synthesis.gains import (
    ChadcGains,
    IntegralHinfGains,
    evaluate_chadc,
    evaluate_integral,
)
from cadc.params import QuadrotorParams

_GAINS_FILE_VERSION = 2
#: versions :func:`load_gains` reads (1: before the ``[design]`` table)
_READABLE_VERSIONS = (1, 2)


# Gains files (TOML)
# ---------------------------------------------------------------------------------------------


def save_gains(
    path: str | Path, gains: ChadcGains | IntegralHinfGains, *, command: str | None = None
) -> Path:
    """Write gains to a TOML file that :func:`load_gains` reads back.

    Keys: ``kind`` (``"chadc"`` | ``"hinf-integral"``), ``version``, ``mass`` [kg], ``gamma``,
    ``hinf_norm`` (informative; recomputed on load), and ``lam``, ``K``, ``L`` (chadc) or
    ``integral_weight``, ``K`` (hinf-integral). Matrices are lists of rows. An optional
    ``[design]`` table records the synthesis's other design parameters (pole regions [1/s],
    the observer's translational and rotational regions, gamma slack, gain bound), and an
    optional ``command`` string how the file was made (``cadc tune`` writes it).

    Parameters
    ----------
    path : str or Path
        File to write (parent folders are created).
    gains : ChadcGains or IntegralHinfGains

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    data: dict[str, Any]
    if isinstance(gains, ChadcGains):
        data = {
            "kind": "chadc",
            "version": _GAINS_FILE_VERSION,
            "mass": gains.mass,
            "gamma": gains.gamma,
            "lam": gains.lam,
            "hinf_norm": gains.hinf_norm,
            "K": gains.K.tolist(),
            "L": gains.L.tolist(),
        }
        if gains.certified_gamma is not None:
            data["certified_gamma"] = gains.certified_gamma
    elif isinstance(gains, IntegralHinfGains):
        data = {
            "kind": "hinf-integral",
            "version": _GAINS_FILE_VERSION,
            "mass": gains.mass,
            "gamma": gains.gamma,
            "integral_weight": gains.integral_weight,
            "hinf_norm": gains.hinf_norm,
            "K": gains.K.tolist(),
        }
    else:
        raise ConfigError(
            f"save_gains: expected ChadcGains or IntegralHinfGains, got {type(gains).__name__}"
        )
    if gains.design:
        data["design"] = {k: float(v) for k, v in gains.design.items()}
    if command is not None:
        data["command"] = str(command)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        tomli_w.dump(data, f)
    return path


_KEYS = {
    "chadc": (
        {"kind", "version", "mass", "gamma", "lam", "K", "L"},
        {"hinf_norm", "certified_gamma", "design", "command"},
    ),
    "hinf-integral": (
        {"kind", "version", "mass", "gamma", "integral_weight", "K"},
        {"hinf_norm", "design", "command"},
    ),
}


def load_gains(
    path: str | Path, params: QuadrotorParams | None = None
) -> ChadcGains | IntegralHinfGains:
    """Read a gains file written by :func:`save_gains` (or ``cadc synth``).

    The H-infinity norm and the poles are recomputed for the file's ``mass`` (or for
    ``params`` when given, so gains made for one mass can be evaluated on another).

    Parameters
    ----------
    path : str or Path
        TOML gains file.
    params : QuadrotorParams, optional
        Vehicle to evaluate the gains on; the file's mass with docs/guide/conventions.md defaults
        otherwise.

    Returns
    -------
    ChadcGains or IntegralHinfGains
        With ``source`` the file's path.

    Raises
    ------
    ConfigError
        Missing or unreadable file, unknown kind, missing or unknown keys, wrong shapes,
        non-finite numbers; the message names the file and the key.
    """
    path = Path(path)
    where = f"gains file {str(path)!r}"
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file; write one with `cadc synth --out`") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read it as TOML ({exc})") from None
    kind = data.get("kind")
    if kind not in _KEYS:
        raise ConfigError(f"{where}: key 'kind' must be one of {sorted(_KEYS)}, got {kind!r}")
    required, optional = _KEYS[kind]
    missing = sorted(required - data.keys())
    if missing:
        raise ConfigError(f"{where}: missing key(s) {', '.join(map(repr, missing))}")
    unknown = sorted(data.keys() - required - optional)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))} for kind {kind!r}"
        )
    if data["version"] not in _READABLE_VERSIONS:
        raise ConfigError(
            f"{where}: key 'version' must be one of {list(_READABLE_VERSIONS)}, "
            f"got {data['version']!r}"
        )
    design = _file_design(where, data.get("design", {}))
    mass = _file_float(where, "mass", data["mass"])
    gamma = _file_float(where, "gamma", data["gamma"])
    if params is None:  # any finite mass > 0 (checked just above) is a valid vehicle
        params = QuadrotorParams(mass=mass)
    if kind == "chadc":
        lam = _file_float(where, "lam", data["lam"])
        K = _file_matrix(where, "K", data["K"], (4, 12))
        L = _file_matrix(where, "L", data["L"], (6, 12))
        cert = data.get("certified_gamma")
        return evaluate_chadc(
            K,
            L,
            params,
            gamma=gamma,
            lam=lam,
            source=str(path),
            certified_gamma=None if cert is None else _file_float(where, "certified_gamma", cert),
            design=design,
        )
    w = _file_float(where, "integral_weight", data["integral_weight"])
    K = _file_matrix(where, "K", data["K"], (4, 16))
    return evaluate_integral(
        K, params, gamma=gamma, integral_weight=w, source=str(path), design=design
    )


def _file_design(where: str, value: object) -> dict[str, float]:
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: key 'design' must be a table of numbers")
    return {str(k): _file_float(where, f"design.{k}", v) for k, v in value.items()}


#: the designs ``cadc tune`` found, shipped with the package (``inner.gains = "cadc"``)
DESIGNS_DIR = Path(__file__).parent / "designs"


def shipped_gains(
    controller: str, params: QuadrotorParams | None = None
) -> ChadcGains | IntegralHinfGains:
    """cadc's tuned design of ``controller`` ("chadc" | "hinf-integral"), from the package.

    The files were written by ``cadc tune`` (the command is in their ``command`` key) for the
    docs/guide/conventions.md vehicle; ``params`` only changes what the norms and poles are
    evaluated on.
    """
    if controller not in ("chadc", "hinf-integral"):
        raise ConfigError(f"controller: expected 'chadc' or 'hinf-integral', got {controller!r}")
    return load_gains(DESIGNS_DIR / f"{controller}.toml", params)


def _file_float(where: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: key {key!r} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ConfigError(f"{where}: key {key!r} must be finite and > 0, got {value!r}")
    return v


def _file_matrix(where: str, key: str, value: object, shape: tuple[int, int]) -> FloatArray:
    ok = isinstance(value, list) and all(
        isinstance(row, list)
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
        for row in value
    )
    if not ok:
        raise ConfigError(f"{where}: key {key!r} must be a list of rows of numbers")
    try:
        arr = np.array(value, dtype=float)
    except ValueError:
        raise ConfigError(f"{where}: key {key!r} has rows of different lengths") from None
    if arr.shape != shape:
        raise ShapeError(f"{where}: key {key!r}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: key {key!r} contains non-finite entries (NaN or inf)")
    return arr


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


def _design_lines(design: dict[str, float]) -> list[str]:
    if not design:
        return []
    return ["design: " + ", ".join(f"{k} {v:g}" for k, v in design.items())]


def _matrix_lines(name: str, M: FloatArray) -> list[str]:
    lines = [f"{name} ({M.shape[0]}x{M.shape[1]}):"]
    lines += ["  [" + " ".join(f"{v:9.4g}" for v in row) + "]" for row in M]
    return lines


def _pole_text(poles: Sequence[complex] | np.ndarray) -> str:
    out = []
    for s in poles:
        if abs(s.imag) < 1e-9 * max(1.0, abs(s)):
            out.append(f"{s.real:.4g}")
        elif s.imag > 0:
            out.append(f"{s.real:.4g}±{s.imag:.4g}j")
    return ", ".join(out)


def format_report(gains: ChadcGains | IntegralHinfGains) -> str:
    """Human-readable summary of gains: matrices, certified gamma, achieved norm, poles.

    Parameters
    ----------
    gains : ChadcGains or IntegralHinfGains

    Returns
    -------
    str
        Several lines, no trailing newline.
    """
    if isinstance(gains, ChadcGains):
        cert = "not certified" if gains.certified_gamma is None else f"{gains.certified_gamma:.4g}"
        lines = [
            f"CHADC gains ({gains.source}), mass {gains.mass:g} kg, "
            f"gamma {gains.gamma:g}, lambda {gains.lam:g}",
            *_matrix_lines("K", gains.K),
            *_matrix_lines("L", gains.L),
            f"certified gamma (LMI 50): {cert}",
            f"achieved H-infinity norm d_bar -> z: {gains.hinf_norm:.4g}",
            f"controller poles eig(A+BK): {_pole_text(gains.controller_poles)}",
            f"observer poles eig(-L Bd): {_pole_text(gains.observer_poles)}",
            *_design_lines(gains.design),
        ]
    else:
        lines = [
            f"integral H-infinity gains ({gains.source}), mass {gains.mass:g} kg, "
            f"integral weight {gains.integral_weight:g}",
            *_matrix_lines("K", gains.K),
            f"certified gamma (bounded real lemma): {gains.gamma:.4g}",
            f"achieved H-infinity norm d -> z: {gains.hinf_norm:.4g}",
            f"closed-loop poles: {_pole_text(gains.poles)}",
            *_design_lines(gains.design),
        ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
