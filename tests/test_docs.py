"""The documentation site builds without a warning, by the command the README names, and is complete.

The build is the README's ``python -m sphinx -W -b html docs docs/_build/html`` line with the output
folder moved to a temporary one (``-W``: every warning is an error).  Then the built site must hold
a page for every public module, every subcommand and option of the CLI, every key the model-file
loader reads, and the tutorials rendered with their stored outputs, whose sources are those of
``examples/*.ipynb`` (re-run ``python docs/build_tutorials.py`` after editing a notebook).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("sphinx")
pytest.importorskip("pydata_sphinx_theme")
pytest.importorskip("myst_nb")
pytest.importorskip("sphinxarg")
pytest.importorskip("numpydoc")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def readme_build_command() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = [ln.split("#")[0].strip() for ln in text.splitlines() if ln.strip().startswith("python -m sphinx")]
    assert len(lines) == 1, f"the README names one docs build command, found {lines}"
    return shlex.split(lines[0])


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    argv = readme_build_command()
    assert argv[:3] == ["python", "-m", "sphinx"] and "-W" in argv, argv
    out = tmp_path_factory.mktemp("docs") / "html"
    assert argv[-2:] == ["docs", "docs/_build/html"], argv
    cmd = [sys.executable, "-m", "sphinx", *argv[3:-1], str(out), "-q", "-d", str(out.parent / "doctrees")]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"docs build failed (warnings are errors):\n{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}"
    assert "WARNING" not in proc.stderr, proc.stderr[-4000:]
    return out


def _text(path: Path) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", path.read_text(encoding="utf-8")))


@pytest.mark.slow
def test_docs_build_without_warnings(site):
    for page in ("index", "getting-started", "model-files", "cli", "methods", "validation", "api/index",
                 "tutorials/index"):
        assert (site / f"{page}.html").exists(), page


@pytest.mark.slow
def test_api_reference_has_every_public_module(site):
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        from flutterlab_api import public_modules
    finally:
        sys.path.pop(0)
    mods = public_modules()
    assert "flutterlab.continuation.solver" in mods and "flutterlab.ui.narrative" in mods
    for m in mods:
        page = site / "api" / f"{m}.html"
        assert page.exists(), m
    # constructor options are named, not hidden in **options
    cont = _text(site / "api" / "flutterlab.continuation.solver.html")
    for option in ("max_points", "amplitude_max", "newton_tol", "rel_tol_special", "hill_sorting", "hill_tracking"):
        assert option in cont, option


@pytest.mark.slow
def test_cli_reference_lists_every_subcommand_and_option(site):
    from flutterlab.cli import build_parser

    text = _text(site / "cli.html")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert name in text, name
        for action in p._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt != "--help":
                    assert opt in text, (name, opt)


def _model_file_keys() -> set[str]:
    """Every key the model-file loader reads (from its source, so a new key shows up here)."""
    src = (ROOT / "src" / "flutterlab" / "models" / "modelfile.py").read_text(encoding="utf-8")
    keys = set()
    m = re.search(r"_TOP_KEYS\s*=\s*\{([^}]*)\}", src)
    keys |= set(re.findall(r'"(\w+)"', m.group(1)))
    keys |= set(re.findall(r'(?:entry|doc|t)\.get\("(\w+)"', src))
    keys |= set(re.findall(r'"(\w+)" (?:not )?in t\b', src))
    for tup in re.findall(r"for key in \(([^)]*)\)", src):
        keys |= set(re.findall(r'"(\w+)"', tup))
    return keys


@pytest.mark.slow
def test_model_file_page_documents_every_key(site):
    keys = _model_file_keys()
    assert {"name", "dofs", "Q", "q_n", "M", "K", "powers", "gap"} <= keys, keys
    # each key has its own row in a key table of docs/model-files.md: | `key` | ...
    source = (DOCS / "model-files.md").read_text(encoding="utf-8")
    rows = set(re.findall(r"^\| `(\w+)` \|", source, flags=re.M))
    missing = sorted(keys - rows)
    assert not missing, f"model-file keys without a row in docs/model-files.md: {missing}"
    text = _text(site / "model-files.html")
    for k in ("first_order", "second_order", "coefficients", "stiffness"):
        assert k in text, k


def test_tutorial_pages_are_the_examples_with_outputs():
    examples = sorted((ROOT / "examples").glob("*.ipynb"))
    assert examples
    for ex in examples:
        copy = DOCS / "tutorials" / ex.name
        assert copy.exists(), f"run python docs/build_tutorials.py ({ex.name} has no tutorial page)"
        a, b = nbformat.read(ex, as_version=4), nbformat.read(copy, as_version=4)
        assert [(c.cell_type, c.source) for c in a.cells] == [(c.cell_type, c.source) for c in b.cells], \
            f"{copy} is out of date: run python docs/build_tutorials.py"
        outputs = [o for c in b.cells if c.cell_type == "code" for o in c.get("outputs", [])]
        assert outputs, copy
        assert not [o for o in outputs if o.get("output_type") == "error"], copy
        # static: no live-notebook JavaScript
        assert "application/javascript" not in str([o.get("data", {}).keys() for o in outputs]), copy
        assert copy.stat().st_size < 2_000_000, copy
    index = (DOCS / "tutorials" / "index.md").read_text(encoding="utf-8")
    for ex in examples:
        assert ex.stem in index, ex.stem


@pytest.mark.slow
def test_tutorials_render_with_outputs(site):
    for ex in sorted((ROOT / "examples").glob("*.ipynb")):
        page = site / "tutorials" / f"{ex.stem}.html"
        assert page.exists(), page
        html = page.read_text(encoding="utf-8")
        assert "cell_output" in html or "output" in html, page
    nb01 = _text(site / "tutorials" / "01_rig_hopf_and_folds.html")
    assert "Flutter (Hopf) speed" in nb01 and "fold at V = 14.68" in nb01
