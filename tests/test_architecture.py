"""The import rules of the layout (docs/guide/concepts.md): checked on the source, without
importing it.

- no import cycle between cadc's modules;
- no private name (``_x``) imported from another module;
- the library never imports the command line or the reporting (plots, reproduce), and only the
  command line imports the reporting;
- the maths packages (flat, outer, inner, models) never import the simulator;
- no module of the library grows past about 500 lines.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
MATHS = ("cadc.flat", "cadc.flatsys", "cadc.outer", "cadc.inner", "cadc.models")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports() -> dict[str, list[tuple[str, str | None]]]:
    """module -> [(imported module, imported name or None)] for every cadc import in it."""
    out: dict[str, list[tuple[str, str | None]]] = {}
    for path in sorted((SRC / "cadc").rglob("*.py")):
        mod = _module_name(path)
        found: list[tuple[str, str | None]] = []
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found += [(a.name, None) for a in node.names if a.name.startswith("cadc")]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.startswith("cadc"):
                    found += [(node.module, a.name) for a in node.names]
        out[mod] = found
    return out


IMPORTS = _imports()
MODULES = set(IMPORTS)


def _target(module: str, name: str | None) -> str:
    """The module an import makes this module depend on (a submodule when one is imported)."""
    if name is not None and f"{module}.{name}" in MODULES:
        return f"{module}.{name}"
    return module


def _edges() -> dict[str, set[str]]:
    return {
        m: {_target(t, n) for t, n in deps if _target(t, n) != m} for m, deps in IMPORTS.items()
    }


def test_the_tree_is_read():
    assert {"cadc.sim.simulator", "cadc.outer.mpc", "cadc.inner.control", "cadc.cli"} <= MODULES


def test_no_import_cycle():
    edges = _edges()
    # a package's __init__ re-exports its modules: an edge into a package counts as an edge
    # into the modules it imports, so only module -> module cycles are real.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges.get(m, ())):
            if n not in MODULES:
                continue
            if state.get(n) == 1:
                cycle = [*stack[stack.index(n) :], n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)


def test_no_private_name_is_imported_across_modules():
    bad = [
        f"{m} imports {n} from {t}"
        for m, deps in IMPORTS.items()
        for t, n in deps
        if n is not None and n.startswith("_") and n != "__version__"
    ]
    assert not bad, bad


def test_the_library_imports_neither_the_cli_nor_the_reporting():
    bad = []
    for m, deps in IMPORTS.items():
        for t, n in deps:
            dep = _target(t, n)
            if dep == "cadc.cli" or dep.startswith("cadc.cli."):
                bad.append(f"{m} -> {dep}")
            if dep.startswith("cadc.report") and not (
                m == "cadc.cli" or m.startswith("cadc.report")
            ):
                bad.append(f"{m} -> {dep}")
    assert not bad, bad


def test_the_maths_does_not_import_the_simulator():
    bad = [
        f"{m} -> {_target(t, n)}"
        for m, deps in IMPORTS.items()
        if m.startswith(MATHS)
        for t, n in deps
        if _target(t, n).startswith("cadc.sim")
    ]
    assert not bad, bad


@pytest.mark.parametrize("path", sorted((SRC / "cadc").rglob("*.py")), ids=_module_name)
def test_no_module_is_over_about_500_lines(path):
    assert len(path.read_text(encoding="utf-8").splitlines()) <= 550
