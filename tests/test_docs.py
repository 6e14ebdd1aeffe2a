"""The README and the documentation's sources: short, one source of truth, nothing that leads
nowhere (the built site itself: tests/test_docs_site.py)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
PAGES = sorted(p for p in (ROOT / "docs").rglob("*.md") if "_build" not in p.parts)


def test_readme_is_short():
    assert len(README.splitlines()) <= 150


def test_readme_quick_start_is_exactly_the_two_commands():
    block = README.split("## Quick start", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    assert block.splitlines() == [
        "pip install . && cadc reproduce --out results",
        "pip install '.[test]' && pytest",
    ]


def test_readme_python_example_runs(tmp_path):
    code = README.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(code.strip().splitlines()) <= 12
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600,
        env={**__import__("os").environ, "MPLBACKEND": "Agg"}, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("completed ")


def test_readme_links_resolve():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), target


def test_no_reference_to_the_team_spec():
    """The team's SPEC is not part of the project: code, tests and docs cite the docs pages."""
    found = []
    for folder in ("src", "tests", "examples", "docs", "benchmarks", "tools"):
        for path in (ROOT / folder).rglob("*"):
            if "_build" in path.parts or "gallery" in path.parts or not path.is_file():
                continue
            if path.suffix not in (".py", ".md", ".toml", ".rst", ".txt"):
                continue
            text = path.read_text(encoding="utf-8", errors="replace")
            found += [f"{path.relative_to(ROOT)}" for _ in re.finditer("SPEC " + "§", text)]
    found += ["README.md" for _ in re.finditer("SPEC " + "§", README)]
    assert not found, found


def test_user_facing_pages_carry_no_issue_numbers():
    for path in [ROOT / "README.md", *PAGES]:
        text = path.read_text(encoding="utf-8")
        hits = re.findall(r"\bissues? \d+", text, flags=re.I)
        assert not hits, f"{path.relative_to(ROOT)}: {hits}"


def test_every_docs_page_is_reachable_from_a_toctree():
    """Sphinx warns (and -W fails) on an orphan page; this says which, without building."""
    index = (ROOT / "docs/index.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^([\w/-]+)$", index, flags=re.M))
    for page in PAGES:
        name = page.relative_to(ROOT / "docs").with_suffix("").as_posix()
        if name == "index" or name.startswith("guide/extra/"):
            continue  # the glob of the "More guides" section takes every page in guide/extra
        assert name in listed, f"docs/{name}.md is in no toctree of docs/index.md"


def _toml_blocks() -> list[tuple[str, str]]:
    out = []
    for page in PAGES:
        for block in re.findall(r"```toml\n(.*?)```", page.read_text(encoding="utf-8"), re.S):
            out.append((page.relative_to(ROOT).as_posix(), block))
    return out


def test_the_guide_toml_examples_are_valid(tmp_path):
    """Every scenario or campaign file shown in the guide loads as it is printed."""
    from cadc.campaign import load_campaign
    from cadc.scenario import load_scenario

    blocks = _toml_blocks()
    assert len(blocks) >= 2
    for i, (where, text) in enumerate(blocks):
        path = tmp_path / f"example-{i}.toml"
        path.write_text(text, encoding="utf-8")
        if "flights" in text and "scenario" in text:
            plan = load_campaign(path)
            assert plan.flights > 0, where
        else:
            assert load_scenario(path).duration > 0, where
