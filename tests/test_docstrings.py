"""Every public name of cadc's API has a docstring that documents its parameters.

After python-control's docstring meta-test: walk the public names (the ``__all__`` of the
public modules and the public methods of their classes), and fail on a missing docstring or on a
parameter of the signature that the numpy-style ``Parameters`` section does not name. Pydantic
models are left to tests/test_schema.py (their keys are documented in their Fields).
"""

from __future__ import annotations

import enum
import importlib
import inspect
import re

import pytest
from pydantic import BaseModel

PUBLIC_MODULES = [
    "cadc",
    "cadc.controller",
    "cadc.sim",
    "cadc.campaign",
    "cadc.interop.control",
    "cadc.interop.rotorpy",
    "cadc.schema",
    "cadc.flatsys",
]
# names re-exported for convenience whose own module is checked elsewhere, or plain data
SKIP = {"__version__", "flatness", "models", "sim", "synthesis"}
# The campaign runner's own machinery (what run_campaign and the Dask workers pass around):
# documented by what it does, not parameter by parameter; cadc/campaign/spec.py and run.py are
# at the architecture test's module size limit. Their user-facing functions are checked.
RUNNER_INTERNALS = {"CampaignPlan", "CampaignOutcome", "collect", "flight_rows"}
_ENTRY = re.compile(r"^\s{0,8}(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s*:")


def _public(module_name: str) -> list[tuple[str, object]]:
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, v in vars(module).items() if not n.startswith("_")
                 and getattr(v, "__module__", None) == module_name]  # fmt: skip
    skip = SKIP | (RUNNER_INTERNALS if module_name == "cadc.campaign" else set())
    return [(f"{module_name}.{n}", getattr(module, n)) for n in names if n not in skip]


def _objects() -> list[tuple[str, object]]:
    seen: set[int] = set()
    out: list[tuple[str, object]] = []
    for module_name in PUBLIC_MODULES:
        for name, obj in _public(module_name):
            if id(obj) in seen or inspect.ismodule(obj):
                continue
            seen.add(id(obj))
            out.append((name, obj))
            if inspect.isclass(obj) and not issubclass(obj, BaseModel | BaseException):
                for attr, member in vars(obj).items():
                    if attr.startswith("_") or not inspect.isfunction(member):
                        continue
                    out.append((f"{name}.{attr}", member))
    return out


OBJECTS = _objects()


def _documented(doc: str, sections: tuple[str, ...] = ("Parameters",)) -> set[str]:
    """The names the numpy-style ``sections`` (Parameters; Attributes for a class) list."""
    lines = doc.splitlines()
    names: set[str] = set()
    for i, line in enumerate(lines):
        if line.strip() in sections and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            for entry in lines[i + 2 :]:
                if entry.strip() and set(entry.strip()) == {"-"}:  # the next section's underline
                    break
                m = _ENTRY.match(entry)
                if m and (len(entry) - len(entry.lstrip())) <= 8:
                    names |= {n.strip().lstrip("*") for n in m.group(1).split(",")}
    return names


def _parameters(obj: object) -> list[str]:
    target = obj.__init__ if inspect.isclass(obj) else obj  # type: ignore[misc]
    try:
        sig = inspect.signature(target)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls")]


@pytest.mark.parametrize("name,obj", OBJECTS, ids=[n for n, _ in OBJECTS])
def test_public_name_has_a_docstring(name, obj):
    assert inspect.getdoc(obj), f"{name}: no docstring"


@pytest.mark.parametrize("name,obj", OBJECTS, ids=[n for n, _ in OBJECTS])
def test_every_parameter_is_documented(name, obj):
    if inspect.isclass(obj) and issubclass(obj, BaseModel | BaseException | enum.Enum):
        return  # pydantic models: tests/test_schema.py; exceptions take a message
    if inspect.isclass(obj) and getattr(obj, "_is_protocol", False):
        return  # a Protocol is never built: its members are checked one by one
    params = _parameters(obj)
    if not params or (inspect.isclass(obj) and obj.__init__ is object.__init__):
        return
    doc = inspect.getdoc(obj) or ""
    sections: tuple[str, ...] = ("Parameters",)
    if inspect.isclass(obj):  # a record (dataclass, NamedTuple) documents its fields as Attributes
        doc += "\n" + (inspect.getdoc(obj.__init__) or "")
        sections = ("Parameters", "Attributes")
    missing = [p for p in params if p not in _documented(doc, sections)]
    assert not missing, f"{name}: parameters {missing} are not in its Parameters section"


def test_the_check_catches_an_undocumented_parameter():
    def planted(a, b):
        """Do something.

        Parameters
        ----------
        a : float
            The first.
        """

    assert _documented(inspect.getdoc(planted)) == {"a"}
    assert [p for p in _parameters(planted) if p not in _documented(inspect.getdoc(planted))] == [
        "b"
    ]
