"""The keys of scenario and campaign files, read from their pydantic models.

One description per key lives in the model's ``Field``; this module walks the models and
returns, for every key of every table, its type, unit, default, allowed values and description.
The documentation's scenario reference is built from it, and a test checks that no key lacks a
description or (for a number) a unit.

Unit convention: a ``Field`` description starts with the key's unit in square brackets,
``"[m/s] NED, at 6 m above ground"``; ``[-]`` marks a dimensionless number, ``[deg]`` degrees
(those keys end in ``_deg``). Keys that are not numbers (names, choices, switches, tables) have
no unit.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Any, Literal, Union

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

__all__ = ["KeyDoc", "TableDoc", "campaign_tables", "scenario_tables", "split_unit"]

_UNIT = re.compile(r"^\[([^\]]+)\]\s*(.*)$", re.S)


@dataclasses.dataclass(frozen=True)
class KeyDoc:
    """One key of a table.

    Attributes
    ----------
    name : str
        The key as written in the file (``horizon``).
    path : str
        Dotted path from the file's top (``mpc.horizon``); array tables get ``[]``
        (``disturbances[].start``).
    type : str
        The value's type in TOML words (``float``, ``3 floats``, ``list of floats``, ``string``).
    unit : str
        SI unit, ``-`` for a dimensionless number, empty for a key that is not a number.
    default : str
        The default as TOML text, ``required`` when the key must be given, ``(unset)`` when
        omitting it means "not used" or "inherit".
    allowed : str
        Allowed values or range (``> 0``, ``0 ... 1``, ``"chadc", "hinf-integral"``), or empty.
    description : str
        The ``Field`` description without its unit.
    numeric : bool
        Whether the value is a number or a vector of numbers (so it must have a unit).
    """

    name: str
    path: str
    type: str
    unit: str
    default: str
    allowed: str
    description: str
    numeric: bool


@dataclasses.dataclass(frozen=True)
class TableDoc:
    """A table of a file: its TOML header, what it is, and its keys.

    Attributes
    ----------
    header : str
        The table's TOML header (``[mpc]``, ``[[disturbances]]`` with ``kind = "gust"``); empty
        for the file's top level.
    title : str
        A short title for the reference (``mpc``, ``disturbances (kind = "gust")``).
    summary : str
        The first paragraph of the model's docstring.
    keys : tuple of KeyDoc
        The table's keys (sub-tables are tables of their own).
    """

    header: str
    title: str
    summary: str
    keys: tuple[KeyDoc, ...]


def split_unit(description: str | None) -> tuple[str, str]:
    """``"[m/s] NED"`` -> ``("m/s", "NED")``; a description without a unit -> ``("", text)``.

    Parameters
    ----------
    description : str or None
        A ``Field`` description.

    Returns
    -------
    tuple of str
        The unit (empty when none) and the rest of the description.
    """
    text = (description or "").strip()
    m = _UNIT.match(text)
    if m is None:
        return "", text
    return m.group(1).strip(), m.group(2).strip()


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    """``X | None`` -> (X, True); anything else -> (tp, False)."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) < len(typing.get_args(tp)):
            return (args[0] if len(args) == 1 else Union[tuple(args)]), True  # noqa: UP007
    return tp, False


def _unannotate(tp: Any) -> tuple[Any, list[Any]]:
    """``Annotated[X, m1, m2]`` -> (X, [m1, m2]), pydantic's constrained aliases included."""
    meta: list[Any] = []
    while typing.get_origin(tp) is typing.Annotated:
        args = typing.get_args(tp)
        tp, meta = args[0], [*meta, *args[1:]]
    return tp, meta


def _models_in(tp: Any) -> list[type[BaseModel]]:
    """The pydantic models a (possibly optional, tuple or union) annotation holds."""
    tp, _ = _unannotate(_strip_optional(tp)[0])
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    origin = typing.get_origin(tp)
    if origin is tuple or origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        out: list[type[BaseModel]] = []
        for a in args:
            out += _models_in(a)
        return out
    return []


def _is_array_of_tables(tp: Any) -> bool:
    tp = _unannotate(_strip_optional(tp)[0])[0]
    return typing.get_origin(tp) is tuple and bool(_models_in(tp))


def _bounds(meta: list[Any]) -> str:
    lo = hi = ""
    for m in meta:
        for g in getattr(m, "metadata", [m]):
            if isinstance(g, at.Gt):
                lo = f"> {g.gt:g}"
            elif isinstance(g, at.Ge):
                lo = f">= {g.ge:g}"
            elif isinstance(g, at.Lt):
                hi = f"< {g.lt:g}"
            elif isinstance(g, at.Le):
                hi = f"<= {g.le:g}"
    return ", ".join(p for p in (lo, hi) if p)


def _describe_type(tp: Any, meta: list[Any]) -> tuple[str, str, bool]:
    """(type words, allowed range, numeric) of a leaf annotation."""
    tp, inner_meta = _unannotate(tp)
    meta = [*meta, *inner_meta]
    origin = typing.get_origin(tp)
    if origin is Literal:
        values = typing.get_args(tp)
        kind = "integer" if all(isinstance(v, int) for v in values) else "string"
        return kind, ", ".join(f'"{v}"' if isinstance(v, str) else str(v) for v in values), False
    if origin in (Union, types.UnionType):
        parts = [_describe_type(a, []) for a in typing.get_args(tp)]
        return " or ".join(p[0] for p in parts), "", any(p[2] for p in parts)
    if origin is tuple or origin is list:
        args = typing.get_args(tp)
        if not args:
            return "list", "", False
        if (len(args) == 2 and args[1] is Ellipsis) or origin is list:
            word, allowed, numeric = _describe_type(args[0], [])
            return f"list of {_plural(word)}", _elementwise(allowed), numeric
        words = {_describe_type(a, [])[:2] for a in args}
        if len(words) == 1:
            (word, allowed), numeric = words.pop(), _describe_type(args[0], [])[2]
            return f"{len(args)} {_plural(word)}", _elementwise(allowed), numeric
        return "array", "", False
    if tp is bool:
        return "boolean", "true, false", False
    if tp is int:
        return "integer", _bounds(meta), True
    if tp is float:
        return "float", _bounds(meta), True
    if tp is str:
        return "string", "", False
    if typing.get_origin(tp) is dict or tp is dict:
        return "table", "", False
    if tp is Any:
        return "any", "", False
    return getattr(tp, "__name__", str(tp)), "", False


def _plural(word: str) -> str:
    return {"float": "floats", "integer": "integers", "string": "strings"}.get(word, word)


def _elementwise(allowed: str) -> str:
    return f"each {allowed}" if allowed else ""


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:g}" if ("e" in f"{value:g}" or "." in f"{value:g}") else f"{value:.1f}"
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, BaseModel):
        return "(table)"
    return str(value)


def _default(field: FieldInfo) -> str:
    if field.default_factory is not None:
        value = field.default_factory()  # type: ignore[call-arg]
        return "(table)" if isinstance(value, BaseModel) else _toml(value)
    if field.default is PydanticUndefined:
        return "required"
    if field.default is None:
        return "(unset)"
    return _toml(field.default)


def _summary(model: type[BaseModel]) -> str:
    doc = (model.__doc__ or "").strip()
    return " ".join(doc.split("\n\n")[0].split())


def _tables(
    model: type[BaseModel], header: str, path: str, title: str, skip: frozenset[str] = frozenset()
) -> list[TableDoc]:
    keys: list[KeyDoc] = []
    subtables: list[TableDoc] = []
    for name, field in model.model_fields.items():
        if name in skip:
            continue
        tp = field.annotation
        sub_models = _models_in(tp)
        key_path = f"{path}.{name}" if path else name
        if sub_models:
            array = _is_array_of_tables(tp)
            brackets = ("[[", "]]") if array else ("[", "]")
            for sub in sub_models:
                kind = sub.model_fields.get("kind")
                tag = (
                    f' (kind = "{kind.default}")'
                    if kind is not None and len(sub_models) > 1
                    else ""
                )
                sub_path = key_path + ("[]" if array else "")
                subtables += _tables(
                    sub, f"{brackets[0]}{key_path}{brackets[1]}{tag}", sub_path, key_path + tag
                )
            continue
        base, _optional = _strip_optional(tp)
        words, allowed, numeric = _describe_type(base, list(field.metadata))
        if not allowed:
            allowed = _bounds(list(field.metadata))
        unit, text = split_unit(field.description)
        keys.append(KeyDoc(name, key_path, words, unit, _default(field), allowed, text, numeric))
    keys.sort(key=lambda k: k.name != "kind")  # the kind that picks the table's keys first
    own = TableDoc(header, title, _summary(model), tuple(keys))
    return [own, *subtables]


def scenario_tables() -> list[TableDoc]:
    """Every table of a scenario file, the top level first.

    Returns
    -------
    list of TableDoc
        One per table; a table of several kinds (``[reference]``, ``[[disturbances]]``) gives
        one per kind.
    """
    from cadc.scenario import Scenario

    return _tables(Scenario, "", "", "top level")


def crane_scenario_tables() -> list[TableDoc]:
    """Every table of a crane scenario file (``system = "crane"``), the top level first.

    Returns
    -------
    list of TableDoc
        One per table; ``[[wind]]`` gives one per kind.
    """
    from cadc.crane_scenario import CraneScenario

    return _tables(CraneScenario, "", "", "top level")


def campaign_tables() -> list[TableDoc]:
    """Every table of a campaign file, the top level first (the inline ``[scenario]`` table is
    a scenario, see :func:`scenario_tables`).

    Returns
    -------
    list of TableDoc
        The top level and ``[[vary]]``.
    """
    from cadc.campaign.spec import Campaign

    return _tables(Campaign, "", "", "top level")
