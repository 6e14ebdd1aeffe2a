"""Sphinx configuration of cadc's documentation site.

Build: ``pip install '.[docs]' && sphinx-build -W -b html docs docs/_build/html``. Warnings are
errors; the examples in ``examples/`` run during the build (sphinx-gallery) and the guide's code
blocks run as doctests (``sphinx-build -b doctest docs docs/_build/doctest``; .ci/run does both).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE / "_ext"))
if not os.environ.get("MPLBACKEND"):  # headless: the examples draw figures
    os.environ["MPLBACKEND"] = "Agg"

project = "cadc"
author = "the cadc developers"
copyright = "the cadc developers, MIT licence"
try:
    from cadc import __version__ as release
except ImportError:  # pragma: no cover - the docs need cadc installed
    release = "unknown"
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    "sphinx_gallery.gen_gallery",
    "cadc_docs",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
smartquotes = False  # keep "--out" and quotes in generated text as written
exclude_patterns = [
    "_build",
    "scripts",
    "data",
    "gallery/*.ipynb",
    "gallery/*.py.md5",
    "**/README.md",
]
templates_path: list[str] = []

# Markdown: headings get anchors (links to #sections), $...$ maths, ::: fences.
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# numpy-style docstrings
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_ivar = True
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"  # no type list for pydantic fields
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
nitpicky = False
suppress_warnings = ["myst.header"]

# The examples run in the build; rotorpy_square.py takes about a minute (RotorPy's integrator),
# so it is shown but not run (filename_pattern picks the ones that run).
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "gallery",
    "filename_pattern": r"/(quickstart|custom_vehicle|loop_margins)\.py$",
    "ignore_pattern": r"__init__\.py",
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "matplotlib_animations": False,
    "within_subsection_order": "FileNameSortKey",
    "show_signature": False,
}

html_theme = "furo"
html_title = f"cadc {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
html_copy_source = False

# No network: intersphinx is not used, and linkcheck (if run) leaves http(s) alone; .ci/run
# checks the internal links of the built HTML with tools/check_links.py.
linkcheck_ignore = [r"https?://.*"]

doctest_global_setup = """
import os
os.environ.setdefault("MPLBACKEND", "Agg")
import numpy as np
import cadc
"""
