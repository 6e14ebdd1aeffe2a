"""The built documentation site works offline, in a real browser.

The site is built by ``sphinx-build -W -b html docs docs/_build/html`` (``.ci/run`` builds it
before the tests; ``CADC_DOCS_HTML`` points elsewhere). A local ``http.server`` thread serves it
and headless Chromium, with every host but localhost unresolvable, opens it: the search must
find ``dryden``, and the scenario reference must list every key of the built-in
``windy-square`` scenario under its table. The tests skip, saying why, where the site has not
been built or there is no Chromium.
"""

from __future__ import annotations

import functools
import html
import os
import re
import shutil
import subprocess
import threading
import tomllib
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path

import pytest

SITE = Path(os.environ.get("CADC_DOCS_HTML", Path(__file__).parents[1] / "docs/_build/html"))


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    return None


@pytest.fixture(scope="module")
def served():
    if not (SITE / "index.html").exists():
        pytest.skip(
            f"the docs site is not built at {SITE}: run "
            "`pip install '.[docs]' && sphinx-build -W -b html docs docs/_build/html` "
            "(.ci/run does) or set CADC_DOCS_HTML"
        )
    browser = _chromium()
    if browser is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium)")

    class Quiet(SimpleHTTPRequestHandler):
        def log_message(self, format, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(SITE)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield browser, f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def _dom(browser: str, url: str, tmp_path: Path) -> str:
    proc = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",  # offline but localhost
         f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=15000",
         "--dump-dom", url],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_the_search_finds_dryden(served, tmp_path):
    browser, base = served
    dom = _dom(browser, f"{base}/search.html?q=dryden", tmp_path)
    results = dom.split('class="search"', 1)
    assert len(results) == 2, "the search page showed no result list"
    hits = re.findall(r'<a[^>]+href="([^"]+\.html)[^"]*"', results[1].split("</ul>", 1)[0])
    assert hits, "the search for 'dryden' found nothing"
    assert any("real-world" in h for h in hits), hits
    assert any("reference/scenarios" in h for h in hits), hits


def _leaf_paths(raw: dict, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for name, value in raw.items():
        path = f"{prefix}{name}"
        if isinstance(value, dict):
            out |= _leaf_paths(value, path + ".")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                out |= {f"{path}[]." + p for p in _leaf_paths(item)}
        else:
            out.add(path)
    return out


def _sections(dom: str, crane: bool = False) -> dict[str, str]:
    """The scenario reference's tables (a quadrotor's, or with ``crane`` a crane's): rubric text
    -> the HTML up to the next rubric."""
    quadrotor, rest = dom.split('id="keys-of-a-crane-scenario-file"', 1)
    scenario_part = rest.split('id="keys-of-a-campaign-file"', 1)[0] if crane else quadrotor
    parts = re.split(r'<p class="rubric"[^>]*>(.*?)</p>', scenario_part)
    return {html.unescape(re.sub("<[^>]+>", "", parts[i])).strip(): parts[i + 1]
            for i in range(1, len(parts) - 1, 2)}  # fmt: skip


@pytest.mark.parametrize(
    ("name", "crane"), [("windy-square", False), ("crane-gusts", True), ("crane-transfer", True)]
)
def test_the_scenario_reference_lists_every_key_of_a_builtin(served, tmp_path, name, crane):
    browser, base = served
    dom = _dom(browser, f"{base}/reference/scenarios.html", tmp_path)
    sections = _sections(dom, crane)
    want = ("[crane]", '[[wind]] (kind = "gust")') if crane else ("[mpc]", "[wind]")
    assert set(want) <= set(sections), sorted(sections)
    raw = tomllib.loads((resources.files("cadc.scenarios") / f"{name}.toml").read_text())
    missing = []
    for path in sorted(_leaf_paths(raw)):
        table, _, key = path.rpartition(".")
        if not table:
            candidates = [s for h, s in sections.items() if h.startswith("top level")]
        elif table.endswith("[]"):
            head = f"[[{table[:-2]}]]"
            candidates = [s for h, s in sections.items() if h.startswith(head)]
        else:
            head = f"[{table}]"  # a table of kinds: '[reference] (kind = "waypoints")'
            candidates = [s for h, s in sections.items() if h == head or h.startswith(head + " (")]
        cell = f'<span class="pre">{key}</span>'
        if not any(cell in s for s in candidates):
            missing.append(path)
    assert not missing, f"keys of {name} missing from the reference: {missing}"
