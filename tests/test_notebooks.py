"""The teaching notebooks run top to bottom headless, and the notebooks and app/app.py serve.

Each notebook is executed with nbclient in a fresh kernel (in ``tests/artifacts`` copies; the
committed notebooks stay without outputs).  Then one ``panel serve`` process serves
``app/app.py`` and every notebook, and each page must answer with a Bokeh document; each served
notebook's document (pulled over the websocket as a browser would) must hold the text of every
one of its markdown cells, in notebook order, and the results and widgets its code cells show
(:class:`flutterlab.ui.narrative.Narrative`).
"""

import html
import os
import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.ipynb"))
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"


def test_there_are_the_three_notebooks():
    names = [p.name for p in EXAMPLES]
    assert any("hopf" in n for n in names)
    assert any("stability" in n and "convergence" in n for n in names)
    assert any("identification" in n and "pidb" in n for n in names)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_notebook_runs_headless(path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        assert cell.get("outputs", []) == [], f"{path.name}: committed with outputs"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    monkeypatch.setenv("PYTHONPATH", str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    ARTIFACTS.mkdir(exist_ok=True)
    nbformat.write(nb, ARTIFACTS / f"{path.stem}.executed.ipynb")


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_panel_serve_app_and_notebooks(tmp_path):
    """``panel serve app/app.py examples/*.ipynb`` serves every page (the same app as ``flutterlab serve``)."""
    try:  # serving notebooks needs nbconvert (Panel's notebook handler); the app alone does not
        import nbconvert  # noqa: F401

        notebooks = [str(p.relative_to(ROOT)) for p in EXAMPLES]
    except ImportError:
        notebooks = []
    port = _free_port()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    log = (tmp_path / "serve.log").open("w")
    cmd = [sys.executable, "-m", "panel", "serve", "app/app.py", *notebooks,
           "--port", str(port), "--address", "127.0.0.1", "--allow-websocket-origin", f"127.0.0.1:{port}"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        pages = ["app"] + [Path(p).stem for p in notebooks]
        t_end = time.time() + 240
        got = {}
        for name in pages:
            while name not in got:
                assert proc.poll() is None, (tmp_path / "serve.log").read_text()
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/{name}", timeout=120) as r:
                        got[name] = (r.status, r.read().decode("utf-8", "replace"))
                except OSError:
                    if time.time() > t_end:
                        raise
                    time.sleep(0.5)
        for name, (status, page) in got.items():
            assert status == 200, name
            assert "bokeh" in page.lower(), name
            # every script and stylesheet is served by this server (the page works offline)
            refs = re.findall(r"<(?:script|link)[^>]*\b(?:src|href)=[\"']([^\"']+)", page)
            assert refs, name
            external = [u for u in refs if re.match(r"(https?:)?//", u) and "127.0.0.1" not in u]
            assert external == [], (name, external)
        for nb_path in notebooks:
            _check_narrative_served(ROOT / nb_path, f"http://127.0.0.1:{port}/{Path(nb_path).stem}")
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _plain(text: str) -> str:
    """Visible text of (possibly escaped) HTML or markdown, whitespace collapsed."""
    t = html.unescape(html.unescape(text))
    t = re.sub(r"<[^>]+>", " ", t)
    t = re.sub(r"[`*#]|\[|\]\([^)]*\)", " ", t)
    return " ".join(t.replace("\u00b6", " ").split())


def _check_narrative_served(nb_path: Path, url: str):
    """The served document of a notebook shows every markdown cell, in order, and its shown results."""
    import importlib
    import pkgutil

    import panel.models
    from bokeh.client import pull_session

    for mod in pkgutil.iter_modules(panel.models.__path__, "panel.models."):  # every Panel model, for the client
        try:
            importlib.import_module(mod.name)
        except Exception:  # an optional model whose library is missing is not on these pages
            pass
    # the app's own ReactiveHTML components make their Bokeh data models on first use (a generated class such as
    # 'KeyStepper1'); make them here too, so that this client can read a page that holds them
    from flutterlab.ui.stepper import KeyStepper

    KeyStepper().get_root()

    nb = nbformat.read(nb_path, as_version=4)
    markdown = [c.source for c in nb.cells if c.cell_type == "markdown" and c.source.strip()]
    shown = [m.group(2) for c in nb.cells if c.cell_type == "code"
             for m in re.finditer(r"""story\.show\((['"])([^'"]+)\1""", c.source)]
    assert markdown and shown, f"{nb_path.name}: no narrative or no shown results"
    with pull_session(url=url) as session:
        doc = session.document
        # the page is one Column; its children in order
        roots = [r for r in doc.roots if type(r).__name__ == "Column"]
        assert roots, f"{nb_path.name}: no Column root"
        children = roots[0].children
        texts = [_plain(ch.text) if isinstance(getattr(ch, "text", None), str) else "" for ch in children]
        widgets = {type(m).__name__ for m in doc.models}
    # each markdown cell is one pane, in notebook order (its first line, as rendered text)
    positions = []
    for src in markdown:
        first = _plain(next(line for line in src.splitlines() if line.strip()))
        hits = [i for i, t in enumerate(texts) if first in t]
        assert hits, f"{nb_path.name}: markdown cell {first!r} is not on the served page"
        positions.append(hits[0])
    assert positions == sorted(positions), f"{nb_path.name}: markdown cells out of order {positions}"
    # the shown results sit among them: more children than markdown cells, and real widgets/plots
    assert len(children) >= len(markdown) + len(shown), (nb_path.name, len(children), len(markdown), len(shown))
    assert widgets & {"figure", "Figure", "Plot", "GridPlot", "Slider", "FloatSlider", "Button", "DataTabulator", "Tabs", "Select",
                      "FloatInput", "TextInput", "Player", "IntSlider"}, (nb_path.name, sorted(widgets))
