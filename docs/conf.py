"""Sphinx configuration of the flutterlab documentation (PyData theme).

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (warnings are errors; tests/test_docs.py
runs the same).  The tutorials are the example notebooks with stored outputs (docs/tutorials,
written by docs/build_tutorials.py); nothing is executed at build time.  The validation figures and
tables are drawn from bench/results/*.json when the build starts (docs/_ext/flutterlab_validation.py).
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(DOCS / "_ext"))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import flutterlab  # noqa: E402

project = "flutterlab"
author = "the flutterlab developers"
copyright = "2026, the flutterlab developers"
release = flutterlab.__version__
version = release

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinxarg.ext",
    "flutterlab_validation",
    "flutterlab_api",
]

exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "_generated/*.md"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"

# notebooks: rendered with their stored outputs, never executed here
nb_execution_mode = "off"
nb_output_stderr = "remove"
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# API reference
autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_mock_imports = []
numpydoc_show_class_members = False
numpydoc_validation_checks = set()
numpydoc_xref_param_type = False

html_theme = "pydata_sphinx_theme"
html_title = f"flutterlab {release}"
html_static_path = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_end": ["navbar-icon-links"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"**": ["sidebar-nav-bs"]}
html_show_sourcelink = False

suppress_warnings = ["mystnb.unknown_mime_type"]
nitpicky = False
