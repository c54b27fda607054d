"""A served notebook tells its story: its markdown cells become panes, in order, with its results.

``panel serve NOTEBOOK.ipynb`` serves only the objects marked ``.servable()`` (Panel renders every
cell output only when nothing is servable, and that template fails on Bokeh panes), so a notebook's
narrative would be lost.  :class:`Narrative` keeps it::

    story = Narrative()                                   # first code cell
    ...
    story.show("hopf", pn.pane.Markdown(f"V_H = {hopf.V:.6f} m/s"))   # any cell: shown in Jupyter too
    ...
    story.servable(title="Rig: Hopf and folds")           # last cell: the page, when served

When served, the page is the notebook's cells in order: each markdown cell as a Markdown pane,
each code cell as the objects it passed to :meth:`Narrative.show` (found by the literal key in the
cell's source).  In Jupyter (or headless with nbclient) :meth:`Narrative.show` just returns the
object, so it is the cell's output, and :meth:`Narrative.servable` does nothing.

With the environment variable ``FLUTTERLAB_STATIC_OUTPUTS=1`` (how ``docs/build_tutorials.py``
executes the notebooks for the documentation site) :meth:`Narrative.show` returns a static stand-in
instead: Markdown as Markdown, tables as pandas tables, HoloViews plots as PNG (matplotlib), and a
note in place of live widgets, so the stored outputs render in a static page.
"""

from __future__ import annotations

import inspect
import io
import json
import os
import re
from pathlib import Path

import panel as pn

__all__ = ["Narrative", "notebook_cells"]

_SHOW = re.compile(r"""\.show\(\s*(['"])(?P<key>[^'"]+)\1""")


def notebook_cells(path) -> list[tuple[str, str]]:
    """``[(cell_type, source), ...]`` of the notebook at ``path`` (plain JSON, nbformat 4)."""
    with open(path, encoding="utf-8") as f:
        nb = json.load(f)
    out = []
    for cell in nb.get("cells", []):
        src = cell.get("source", "")
        out.append((cell.get("cell_type", ""), "".join(src) if isinstance(src, list) else str(src)))
    return out


class Narrative:
    """The served page of a notebook: markdown cells and shown results in notebook order.

    Parameters
    ----------
    path : str or Path, optional
        The notebook file.  Default: the ``__file__`` of the calling code, which ``panel serve``
        sets to the notebook's path (Jupyter does not set it, and then nothing is served).
    """

    def __init__(self, path=None):
        if path is None:
            caller = inspect.currentframe().f_back
            path = caller.f_globals.get("__file__") if caller is not None else None
        self.path = Path(path) if path and str(path).endswith(".ipynb") else None
        self.shown: dict[str, list] = {}

    def show(self, key: str, obj):
        """Record ``obj`` under ``key`` for the served page and return it (the cell's output).

        ``key`` must appear literally in the cell's source (``story.show("key", ...)``): that is
        how the page places the object after the markdown cells before it.
        """
        self.shown.setdefault(str(key), []).append(obj)
        if os.environ.get("FLUTTERLAB_STATIC_OUTPUTS", "").strip() not in ("", "0"):
            return static_output(obj, key)
        return obj

    def page(self) -> pn.Column:
        """The notebook's markdown cells as panes with the shown objects of each code cell, in order."""
        if self.path is None:
            raise ValueError("Narrative has no notebook path: pass path=... or serve the notebook with panel serve")
        items, placed = [], set()
        for kind, src in notebook_cells(self.path):
            if kind == "markdown" and src.strip():
                items.append(pn.pane.Markdown(src, sizing_mode="stretch_width"))
            elif kind == "code":
                for m in _SHOW.finditer(src):
                    key = m.group("key")
                    if key in self.shown and key not in placed:
                        placed.add(key)
                        items.extend(self.shown[key])
        # objects shown under a key that no cell names literally still appear, at the end
        for key, objs in self.shown.items():
            if key not in placed:
                items.extend(objs)
        return pn.Column(*items, sizing_mode="stretch_width", max_width=1400)

    def servable(self, title: str | None = None) -> None:
        """Mark the page servable when the notebook is served (``panel serve``); no-op in Jupyter.

        Returns None, so that as a cell's last expression it adds no cell output (Panel renders
        cell outputs in its own template when a session has no servable roots yet).
        """
        doc = pn.state.curdoc  # (pn.state.served looks at its caller's module, which is this one)
        if self.path is None or doc is None or doc.session_context is None:
            return None
        self.page().servable(title=title)
        return None


def static_output(obj, key: str = ""):
    """A static (no JavaScript) stand-in of ``obj`` (shown under ``key``) for a rendered notebook page."""
    from IPython.display import Image, Markdown

    import holoviews as hv

    if isinstance(obj, pn.pane.Markdown):
        return Markdown(str(obj.object))
    if isinstance(obj, pn.pane.DataFrame):
        return obj.object
    if isinstance(obj, pn.pane.HoloViews):
        obj = obj.object
    if isinstance(obj, hv.core.Dimensioned):
        import holoviews.plotting.mpl  # noqa: F401  (registers the matplotlib renderer)

        buf = io.BytesIO()
        hv.save(obj, buf, fmt="png", backend="matplotlib", dpi=110)
        return Image(data=buf.getvalue(), format="png")
    try:
        import pandas as pd

        if isinstance(obj, pd.DataFrame):
            return obj
        if isinstance(obj, pn.widgets.Tabulator):
            return obj.value
    except ImportError:  # pragma: no cover
        pass
    return Markdown(f"*Here the notebook shows live widgets (`{key}`): run it in Jupyter, or serve it with "
                    "`panel serve`, to use them.*")
