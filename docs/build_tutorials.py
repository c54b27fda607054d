"""Execute the example notebooks and store them, with static outputs, as the docs' tutorial pages.

    python docs/build_tutorials.py            # writes docs/tutorials/<notebook>.ipynb

Each ``examples/*.ipynb`` runs top to bottom in a fresh kernel with
``FLUTTERLAB_STATIC_OUTPUTS=1`` (so :meth:`flutterlab.ui.narrative.Narrative.show` returns static
stand-ins: Markdown, tables, PNG plots, a note for live widgets), and the JavaScript that Panel and
HoloViews emit for live notebooks is dropped.  The Sphinx build renders the stored outputs and
never executes a notebook; ``tests/test_docs.py`` checks that the sources of these copies equal
the examples', so re-run this script after editing a notebook.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "tutorials"
LIVE_MIME = ("application/javascript", "application/vnd.holoviews_load.v0+json",
             "application/vnd.holoviews_exec.v0+json", "application/vnd.bokehjs_load.v0+json",
             "application/vnd.bokehjs_exec.v0+json")


def _static(outputs):
    keep = []
    for out in outputs:
        if out.get("output_type") in ("display_data", "execute_result"):
            if any(k in LIVE_MIME for k in out.get("data", {})):  # a live object or a JS loader (logos)
                continue
            data = dict(out.get("data", {}))
            if not data or set(data) <= {"text/plain"} and "Panel" in str(data.get("text/plain", "")):
                continue
            if "text/html" in data and ("<script" in data["text/html"] or "bk-root" in data["text/html"]):
                data.pop("text/html")
                if set(data) <= {"text/plain"}:
                    continue
            out["data"] = data
            out["metadata"] = {}
        keep.append(out)
    return keep


def build(paths=None):
    OUT.mkdir(parents=True, exist_ok=True)
    env = {"FLUTTERLAB_STATIC_OUTPUTS": "1", "OPENBLAS_NUM_THREADS": "1",
           "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
    os.environ.update(env)
    for path in paths or sorted((ROOT / "examples").glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}).execute()
        for cell in nb.cells:
            if cell.cell_type == "code":
                cell.outputs = _static(cell.outputs)
        nb.metadata.pop("widgets", None)
        nbformat.write(nb, OUT / path.name)
        print(f"wrote {OUT / path.name} ({(OUT / path.name).stat().st_size / 1024:.0f} kB)")


if __name__ == "__main__":
    build([Path(p).resolve() for p in sys.argv[1:]] or None)
