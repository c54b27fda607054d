"""Exports of the explorer's branches: the CSV of several branches, the CLI's figures of one.

Pure functions of :class:`flutterlab.continuation.Branch` objects (no widgets): the viewer decides
which branches and labels; the figures are those of ``flutterlab plot`` (:mod:`flutterlab.figures`).
"""

from __future__ import annotations

import csv
import io
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["branches_csv", "render_branch"]


def _cell(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def branches_csv(entries) -> str:
    """CSV of ``entries`` (dicts with ``branch``, its ``points`` as drawn and a ``label``): the columns of
    ``branch.csv`` (:meth:`flutterlab.continuation.Branch.to_table`) after a ``branch`` column holding the label;
    floats written exactly (``repr``)."""
    out = io.StringIO()
    w = csv.writer(out)
    header = None
    for e in entries:
        b = e["branch"]
        sub = type(b)(model=b.model, dofs=b.dofs, nonlinear_dofs=b.nonlinear_dofs, harmonics=b.harmonics,
                      n_time=b.n_time, stability=b.stability, parameters=b.parameters, points=list(e["points"]))
        table = sub.to_table()
        keys = list(table)
        if header is None:
            header = ["branch"] + keys
            w.writerow(header)
        for i in range(len(sub.points)):
            w.writerow([e["label"]] + [_cell(table[k][i]) for k in keys])
    return out.getvalue()


def render_branch(branch, index: int, kind: str, **kw) -> bytes:
    """The CLI's figure of ``branch`` (number ``index`` from 0) as the bytes of ``kind`` ("png": keyword
    arguments of :func:`flutterlab.figures.render_png`, e.g. ``width_px``; "html": standalone, offline)."""
    from ..figures import branch_output, render_html, render_png

    with tempfile.TemporaryDirectory(prefix="flutterlab-export-") as d:
        out = branch_output(branch, Path(d) / f"branch{index + 1}")
        path = render_png(out, **kw) if kind == "png" else render_html(out)
        return path.read_bytes()
