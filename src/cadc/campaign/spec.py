"""Campaign files (docs/guide/campaigns.md): a base scenario, what to vary, controllers, flights.

A campaign is a TOML file validated like a scenario (unknown keys are errors)::

    name = "my-study"
    scenario = "paper-square"      # a built-in name, a path (relative to this file), or a table
    flights = 100
    seed = 2026
    controllers = ["chadc", "hinf-integral"]   # and/or "se3"

    [[vary]]
    key = "plant.mass"             # any scenario key path; list items by index
    distribution = "uniform"       # "uniform" | "normal" | "loguniform" | "choice"
    low = 0.4
    high = 0.6

Key paths are the scenario's TOML keys joined by dots; items of a list of tables are addressed by
their index from 0, as ``disturbances.2.force`` (``disturbances[2].force`` is accepted too, the
form scenario error messages use). A vector key (``plant.inertia``) is varied element-wise: each
element gets its own draw, from the same parameters or from per-element lists
(``low = [0.8, 0.8, 0.9]``); a single element is a key too (``plant.inertia.2``). ``mode = "scale"``
multiplies the base value by the draw (a ``[plant]`` key left unset scales the ``[vehicle]``
value it falls back to). ``choice`` picks one of ``values`` whole (a vector key picks whole
vectors).

An inline ``[scenario]`` table is a scenario of its own; with ``extends = "NAME-OR-PATH"`` it is
laid over that scenario (tables merged key by key, everything else, lists included, replaced).

Before anything flies, every ``[[vary]]`` is checked: its key must exist in the base scenario,
and the scenario built at each end of the distribution's support must validate (the scenario
model's own rules: a mass must be > 0, an angle below 90 deg, ...). An untruncated normal has
unbounded support; it is checked at ``mean ± 1000 std``, so on a key with a bound it needs
``low`` / ``high``.

Flight ``k`` draws from ``numpy.random.SeedSequence(seed).spawn(flights)[k]`` (whatever
``flights`` is, flight ``k`` gets the same stream): its first child samples the ``[[vary]]``
entries in file order, its second gives the flight's own ``seed`` (written to the table, and to
the scenario's ``seed`` key). Every controller flies the same draws.
"""

from __future__ import annotations

import copy
import os
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, NonNegativeInt, PositiveInt, ValidationError, model_validator
from scipy.special import ndtr, ndtri

from cadc._config import FrozenModel
from cadc.errors import ConfigError, format_validation_error
from cadc.scenario import Scenario, builtin_scenarios, load_scenario

__all__ = [
    "Campaign",
    "CampaignPlan",
    "FlightDraw",
    "Vary",
    "builtin_campaigns",
    "load_campaign",
    "parse_key",
]

_PACKAGE = "cadc.campaigns"
#: an untruncated normal's support is checked this many standard deviations out
UNBOUNDED_STDS = 1000.0

Number = float | list[float]
Controller = Literal["chadc", "hinf-integral", "se3"]
Distribution = Literal["uniform", "normal", "loguniform", "choice"]


class Vary(FrozenModel):
    """One ``[[vary]]`` entry: a scenario key and the distribution of its value per flight."""

    key: str = Field(description='scenario key path, e.g. "plant.mass", "disturbances.2.force"')
    distribution: Distribution = Field(description="how the value is drawn (required)")
    mode: Literal["set", "scale"] = Field(
        "set", description='"set": the draw is the value; "scale": it multiplies the base value'
    )
    low: Number | None = Field(None, description="[key's] uniform, loguniform; normal: truncation")
    high: Number | None = Field(None, description="[key's] uniform, loguniform; normal: truncation")
    mean: Number | None = Field(None, description="[key's] normal")
    std: Number | None = Field(None, description="[key's] normal, > 0")
    values: list[Any] | None = Field(None, description="choice: the values to pick from")

    @model_validator(mode="after")
    def _parameters(self) -> Vary:
        need = {
            "uniform": {"low", "high"},
            "loguniform": {"low", "high"},
            "normal": {"mean", "std"},
            "choice": {"values"},
        }[self.distribution]
        allowed = need | ({"low", "high"} if self.distribution == "normal" else set())
        names = ("low", "high", "mean", "std", "values")
        given = {k for k in names if getattr(self, k) is not None}
        if need - given:
            raise ValueError(
                f"{self.distribution} needs {', '.join(sorted(need - given))} "
                f"(vary key {self.key!r})"
            )
        if given - allowed:
            raise ValueError(
                f"{self.distribution} takes no {', '.join(sorted(given - allowed))} "
                f"(vary key {self.key!r})"
            )
        if self.distribution == "choice":
            if not self.values:
                raise ValueError(f"choice needs at least one value (vary key {self.key!r})")
            if self.mode == "scale" and not all(_is_number(v) for v in self.values):
                raise ValueError(f'mode = "scale" needs numeric values (vary key {self.key!r})')
            return self
        lengths = sorted(
            {len(v) for v in (self.low, self.high, self.mean, self.std) if isinstance(v, list)}
        )
        if len(lengths) > 1:  # before any arithmetic: numpy's broadcast error names no key
            raise ValueError(
                f"parameter lists of different lengths {lengths} (vary key {self.key!r})"
            )
        low, high = _arr(self.low), _arr(self.high)
        if low is not None and high is not None and np.any(low >= high):
            raise ValueError(f"low must be below high (vary key {self.key!r})")
        if self.distribution == "loguniform" and np.any(_arr(self.low) <= 0):
            raise ValueError(f"loguniform needs low > 0 (vary key {self.key!r})")
        if self.distribution == "normal" and np.any(_arr(self.std) <= 0):
            raise ValueError(f"normal needs std > 0 (vary key {self.key!r})")
        return self

    def sample(self, rng: np.random.Generator, size: int | None) -> Any:
        """One draw: a float (``size`` None), a ``(size,)`` array, or one of ``values``."""
        if self.distribution == "choice":
            assert self.values is not None
            return self.values[int(rng.integers(len(self.values)))]
        shape = () if size is None else (size,)
        if self.distribution == "uniform":
            out = rng.uniform(_arr(self.low), _arr(self.high), shape)
        elif self.distribution == "loguniform":
            lo, hi = np.log(_arr(self.low)), np.log(_arr(self.high))
            out = np.exp(rng.uniform(lo, hi, shape))
        elif self.low is None and self.high is None:
            out = rng.normal(_arr(self.mean), _arr(self.std), shape)
        else:  # truncated normal by inverting the CDF between the truncation points
            mean, std = _arr(self.mean), _arr(self.std)
            lo, hi = _arr(self.low, -np.inf), _arr(self.high, np.inf)
            u = rng.uniform(ndtr((lo - mean) / std), ndtr((hi - mean) / std), shape)
            out = np.clip(mean + std * ndtri(u), lo, hi)  # the inverse CDF's rounding at the ends
            out = np.where(np.isinf(out), np.where(np.isinf(lo), hi, lo), out)  # both CDFs 0 or 1
        return float(out) if size is None else np.asarray(out, dtype=float)

    def support_ends(self) -> list[tuple[str, Any]]:
        """``(label, draw)`` at each end of the support (each value, for ``choice``)."""
        if self.distribution == "choice":
            assert self.values is not None
            return [(f"value {v!r}", v) for v in self.values]
        if self.distribution == "normal":
            mean, std = _arr(self.mean), _arr(self.std)
            lo = (
                ("low", _arr(self.low))
                if self.low is not None
                else ("the unbounded lower tail (no low)", mean - UNBOUNDED_STDS * std)
            )
            hi = (
                ("high", _arr(self.high))
                if self.high is not None
                else ("the unbounded upper tail (no high)", mean + UNBOUNDED_STDS * std)
            )
            return [lo, hi]
        return [("low", _arr(self.low)), ("high", _arr(self.high))]

    def param_length(self) -> int | None:
        """Length of the per-element parameter lists, or None when all are scalars."""
        lengths = {
            len(v) for v in (self.low, self.high, self.mean, self.std) if isinstance(v, list)
        }
        return lengths.pop() if lengths else None  # one length at most: checked when built


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _arr(v: Number | None, default: float | None = None) -> Any:
    if v is None:
        return None if default is None else np.float64(default)
    return np.asarray(v, dtype=float) if isinstance(v, list) else np.float64(v)


class Campaign(FrozenModel):
    """A campaign file (docs/guide/campaigns.md), validated; :func:`load_campaign` reads one."""

    name: str = Field(description="campaign name (required)")
    description: str = Field("", description="one line saying what the campaign studies")
    scenario: str | dict[str, Any] = Field(
        description="a built-in scenario name, a path, or an inline scenario table"
    )
    flights: PositiveInt = Field(description="[-] number of flights (required)")
    seed: NonNegativeInt = Field(0, description="[-] root of the flights' random streams")
    controllers: list[Controller] = Field(
        ["chadc", "hinf-integral"], min_length=1, description="flown on the same flights (paired)"
    )
    vary: tuple[Vary, ...] = Field((), description="the keys varied")

    @model_validator(mode="after")
    def _distinct(self) -> Campaign:
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers: each at most once, got {self.controllers}")
        keys = [v.key for v in self.vary]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"vary: key {dup[0]!r} is varied twice; give one entry per key")
        return self


# -- key paths -----------------------------------------------------------------------------------


def parse_key(key: str) -> tuple[str | int, ...]:
    """``"disturbances.2.force"`` (or ``"disturbances[2].force"``) -> its parts, indices as int."""
    text = re.sub(r"\[(\d+)\]", r".\1", key.strip())
    parts = text.split(".")
    if not key.strip() or any(not p for p in parts):
        raise ConfigError(f"vary key {key!r}: expected dotted scenario keys, e.g. plant.mass")
    return tuple(int(p) if p.isdigit() else p for p in parts)


def _lookup(tree: Any, path: tuple[str | int, ...], key: str) -> Any:
    node = tree
    for i, part in enumerate(path):
        here = ".".join(map(str, path[: i + 1]))
        if isinstance(node, dict):
            if not isinstance(part, str) or part not in node:
                options = ", ".join(sorted(node)) if isinstance(node, dict) else ""
                raise ConfigError(
                    f"vary key {key!r}: the scenario has no key {here!r} (keys there: {options})"
                )
            node = node[part]
        elif isinstance(node, list | tuple):
            if not isinstance(part, int) or part >= len(node):
                where = ".".join(map(str, path[:i])) or "the scenario"
                raise ConfigError(
                    f"vary key {key!r}: no item {here!r}: {where} has {len(node)} "
                    f"item(s), indexed from 0"
                )
            node = node[part]
        else:
            raise ConfigError(f"vary key {key!r}: {here!r} goes below a value")
    return node


def _set(tree: Any, path: tuple[str | int, ...], value: Any) -> None:
    node = tree
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value


def _plain(obj: Any) -> Any:
    """Tuples -> lists, recursively (a mutable copy of a model dump)."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return obj


# -- the plan: a campaign resolved against its base scenario --------------------------------------


@dataclass(frozen=True)
class ResolvedVary:
    """A ``[[vary]]`` entry checked against the base scenario."""

    spec: Vary
    path: tuple[str | int, ...]
    size: int | None  # vector length, None for a scalar (or a choice)
    base: Any  # the base value (the fallback [vehicle] value for an unset [plant] key)

    def columns(self) -> list[str]:
        if self.size is None:
            return [f"vary.{self.spec.key}"]
        return [f"vary.{self.spec.key}.{i}" for i in range(self.size)]

    def apply(self, draw: Any) -> Any:
        """The scenario value for one draw."""
        if self.spec.mode == "set":
            return _plain(draw.tolist() if isinstance(draw, np.ndarray | np.generic) else draw)
        out = np.asarray(self.base, dtype=float) * np.asarray(draw, dtype=float)
        return out.tolist() if out.ndim else float(out)

    def record(self, draw: Any) -> dict[str, Any]:
        """Table cells of one draw."""
        if self.size is None:
            v = draw.tolist() if isinstance(draw, np.ndarray) else draw
            return {self.columns()[0]: v if not isinstance(v, list) else str(v)}
        return dict(zip(self.columns(), (float(x) for x in np.asarray(draw)), strict=True))


@dataclass(frozen=True)
class FlightDraw:
    """What flight ``k`` flies: its seed and the draws of every ``[[vary]]``."""

    flight: int
    seed: int
    draws: tuple[Any, ...]


@dataclass(frozen=True)
class CampaignPlan:
    """A validated campaign with its base scenario: samples flights and builds their scenarios."""

    campaign: Campaign
    label: str
    base_raw: dict[str, Any]  # the base scenario's full dump, as plain lists and dicts
    vary: tuple[ResolvedVary, ...]
    flights: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def controllers(self) -> list[str]:
        return list(self.campaign.controllers)

    def draw(self, k: int) -> FlightDraw:
        """Flight ``k``'s draws from ``SeedSequence(seed).spawn(flights)[k]``."""
        if not 0 <= k < self.flights:
            raise ConfigError(f"--flight {k}: expected 0 <= K < {self.flights} (flights)")
        child = np.random.SeedSequence(self.campaign.seed, spawn_key=(k,))
        sampling, seeding = child.spawn(2)
        rng = np.random.default_rng(sampling)
        draws = tuple(v.spec.sample(rng, v.size) for v in self.vary)
        seed = int(seeding.generate_state(1, np.uint64)[0] >> np.uint64(1))  # fits int64
        return FlightDraw(k, seed, draws)

    def raw_scenario(self, flight: FlightDraw) -> dict[str, Any]:
        raw = copy.deepcopy(self.base_raw)
        for v, d in zip(self.vary, flight.draws, strict=True):
            _set(raw, v.path, v.apply(d))
        raw["seed"] = flight.seed
        raw["name"] = f"{self.base_raw['name']}#{flight.flight}"
        return raw

    def scenario(self, flight: FlightDraw) -> Scenario:
        """Flight's scenario (validated; ``ConfigError`` for an impossible combination)."""
        return Scenario(**self.raw_scenario(flight))

    def vary_columns(self) -> list[str]:
        return [c for v in self.vary for c in v.columns()]

    def fingerprint(self) -> dict[str, Any]:
        """What identifies the campaign's flights (checked by ``--resume``)."""
        return {
            "campaign": self.campaign.model_dump(mode="json"),
            "flights": self.flights,
            "base": self.base_raw,
        }


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _base_scenario(campaign: Campaign, folder: Path | None, label: str) -> Scenario:
    def resolve(ref: str) -> str:
        if ref in builtin_scenarios() or folder is None or Path(ref).is_absolute():
            return ref
        return str(folder / ref)

    try:
        if isinstance(campaign.scenario, str):
            return load_scenario(resolve(campaign.scenario))
        table = dict(campaign.scenario)
        parent = table.pop("extends", None)
        if parent is not None:
            base = _plain(load_scenario(resolve(str(parent))).model_dump())
            table = _merge(base, table)
        try:
            return Scenario.validate_raw(table)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, "scenario.")) from None
    except ConfigError as exc:
        raise ConfigError(f"{label}: scenario: {exc}") from None


def _resolve_vary(v: Vary, base: Scenario, label: str) -> ResolvedVary:
    path = parse_key(v.key)
    if path[0] in ("name", "seed"):
        raise ConfigError(f"{label}: vary key {v.key!r}: the campaign sets it per flight")
    tree = _plain(base.model_dump())
    try:
        value = _lookup(tree, path, v.key)
        if value is None and path[0] == "plant" and len(path) >= 2:
            value = _lookup(_plain(base.plant_params().model_dump()), path[1:], v.key)
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from None
    if isinstance(value, dict):
        raise ConfigError(
            f"{label}: vary key {v.key!r} is a table; vary one of its keys: "
            f"{', '.join(f'{v.key}.{k}' for k in value)}"
        )
    size: int | None = None
    if v.distribution != "choice":
        if isinstance(value, list) and all(_is_number(x) for x in value):
            size = len(value)
        elif not (_is_number(value) or (value is None and v.mode == "set")):
            raise ConfigError(
                f"{label}: vary key {v.key!r}: {v.distribution} needs a numeric key, "
                f'its base value is {value!r}; use distribution = "choice"'
            )
        n = v.param_length()
        if n is not None and n != size:
            raise ConfigError(
                f"{label}: vary key {v.key!r}: parameter lists of length {n} for a "
                f"{'scalar' if size is None else f'vector of {size}'}"
            )
    if v.mode == "scale" and value is None:
        raise ConfigError(f"{label}: vary key {v.key!r}: no base value to scale; use mode = set")
    return ResolvedVary(v, path, size, value)


def _check_support(plan: CampaignPlan, label: str) -> None:
    """Build the scenario at each end of every entry's support (others at their base)."""
    for i, v in enumerate(plan.vary):
        for where, end in v.spec.support_ends():
            draw = end
            if v.size is not None and np.ndim(end) == 0:
                draw = np.full(v.size, float(end))
            raw = copy.deepcopy(plan.base_raw)
            value = v.apply(draw)
            _set(raw, v.path, value)
            try:
                Scenario(**raw)
            except ConfigError as exc:
                why = str(exc).removeprefix("invalid Scenario: ")
                raise ConfigError(
                    f"{label}: vary[{i}] {v.spec.key}: the {v.spec.distribution} distribution "
                    f"reaches {value!r} at {where}, which the scenario rejects: {why}"
                    + (
                        "; truncate it with low / high"
                        if v.spec.distribution == "normal" and "unbounded" in where
                        else ""
                    )
                ) from None


# -- loading -------------------------------------------------------------------------------------


def _builtin_files() -> dict[str, Any]:
    folder = resources.files(_PACKAGE)
    return {
        e.name.removesuffix(".toml"): e
        for e in folder.iterdir()
        if e.name.endswith(".toml") and e.is_file()
    }


def builtin_campaigns() -> dict[str, str]:
    """The built-in campaigns, name -> description."""
    out = {}
    for name, entry in sorted(_builtin_files().items()):
        raw = tomllib.loads(entry.read_text(encoding="utf-8"))
        out[name] = str(raw.get("description", ""))
    return out


def load_campaign(name_or_path: str | os.PathLike[str], flights: int | None = None) -> CampaignPlan:
    """Read, validate and resolve a campaign against its base scenario.

    Parameters
    ----------
    name_or_path : str or path-like
        A built-in campaign name (:func:`builtin_campaigns`) or a TOML file.
    flights : int, optional
        Overrides the file's ``flights``.

    Raises
    ------
    ConfigError
        One line naming the file and the key: TOML syntax, unknown keys, a bad distribution,
        a key path the scenario lacks, a support that breaks the key's rules.
    """
    text_name = os.fspath(name_or_path)
    builtins = _builtin_files()
    folder: Path | None
    if isinstance(name_or_path, str) and text_name in builtins:
        label, text, folder = text_name, builtins[text_name].read_text(encoding="utf-8"), None
    else:
        path = Path(text_name)
        if not path.is_file():
            names = ", ".join(sorted(builtins))
            raise ConfigError(
                f"no campaign '{text_name}': not a built-in name ({names}) and no file there"
            )
        label, folder = text_name, path.parent
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{label}: cannot read the file ({exc})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: invalid TOML: {exc}") from None
    try:
        campaign = Campaign.validate_raw(raw)
    except ValidationError as exc:
        raise ConfigError(f"{label}: {_campaign_errors(exc)}") from None
    if flights is not None and flights < 1:
        raise ConfigError(f"--flights: expected a positive number of flights, got {flights}")
    base = _base_scenario(campaign, folder, label)
    vary = tuple(_resolve_vary(v, base, label) for v in campaign.vary)
    plan = CampaignPlan(
        campaign=campaign,
        label=label,
        base_raw=_plain(base.model_dump()),
        vary=vary,
        flights=flights if flights is not None else campaign.flights,
    )
    _check_support(plan, label)
    return plan


def _campaign_errors(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors(include_url=False):
        loc = list(err.get("loc", ()))
        # vary.1.low -> vary[1].low; drop pydantic's union member names (float, list[float])
        out: list[str] = []
        for part in loc:
            if isinstance(part, int) and out:
                out[-1] = f"{out[-1]}[{part}]"
            elif isinstance(part, str) and ("[" in part or part in ("float", "str", "dict")):
                continue
            else:
                out.append(str(part))
        lines.append({**err, "loc": tuple(out)})

    class _E:
        def errors(self, include_url: bool = False) -> list[Any]:
            return lines

    return format_validation_error(_E())
