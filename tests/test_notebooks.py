"""The teaching notebooks run top to bottom headless, and the notebooks and app/app.py serve.

Each notebook is executed with nbclient in a fresh kernel (in ``tests/artifacts`` copies; the
committed notebooks stay without outputs).  Then one ``panel serve`` process serves
``app/app.py`` and every notebook, and each page must answer with a Bokeh document.
"""

import os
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
        import re

        for name, (status, html) in got.items():
            assert status == 200, name
            assert "bokeh" in html.lower(), name
            # every script and stylesheet is served by this server (the page works offline)
            refs = re.findall(r"<(?:script|link)[^>]*\b(?:src|href)=[\"']([^\"']+)", html)
            assert refs, name
            external = [u for u in refs if re.match(r"(https?:)?//", u) and "127.0.0.1" not in u]
            assert external == [], (name, external)
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
