"""Figures of flutterlab results: a PNG (matplotlib) and a standalone HTML (Bokeh) of any command's output.

This package may import matplotlib and Bokeh; the engine never imports it.  ``flutterlab plot PATH``
and every command's ``--plot`` call :func:`plot_output`::

    from flutterlab.figures import plot_output
    plot_output("out/b1")          # -> [out/b1/figure.png, out/b1/figure.html]

What is drawn (axes labelled with their units; stable LCOs solid, unstable dashed, the legend says so):

* ``continue``: bifurcation diagram(s) with the Hopf point, folds and stability changes labelled and
  the rig's measured LCOs for rig models; Floquet multipliers in the complex plane; largest |mu|.
* ``convergence``: fold speed and its change against H, LCO amplitudes against H.
* ``simulate``: the time history of every DoF.
* ``pseudo``: the noisy observations and their noise-free points.
* ``identify``: the probabilistic bifurcation diagram (aleatory and polymorphic 95 % bands, mean),
  P(stable), the observations; the posterior pair plot with the truth when known (pseudo data);
  the iteration table.
* boundary curves (``curve.csv``): the two-parameter curve with its special points.
"""

from __future__ import annotations

from pathlib import Path

from .data import Output, branch_output, load_output

__all__ = ["plot_output", "draw_plots", "load_output", "branch_output", "Output", "render_png", "render_html"]


def render_png(out: Output, path=None, width_px: int = 1800):
    """PNG of ``out`` (see :mod:`flutterlab.figures.static`)."""
    from .static import render_png as _png

    return _png(out, path, width_px)


def render_html(out: Output, path=None):
    """Standalone offline HTML of ``out`` (see :mod:`flutterlab.figures.web`)."""
    from .web import render_html as _html

    return _html(out, path)


def plot_output(path, width_px: int = 1800, html: bool = True) -> list[Path]:
    """Draw the output at ``path`` (a command's folder, or a simulate/pseudo CSV file).

    Writes ``figure.png`` (``width_px`` wide, 200 dpi) and ``figure.html`` into a folder, or
    ``FILE.png`` and ``FILE.html`` beside a CSV file; returns the paths written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)  # no display needed (the figures draw on an Agg canvas anyway)
    from .static import render_png

    out = load_output(path)
    files = [render_png(out, width_px=width_px)]
    if html:
        from .web import render_html

        files.append(render_html(out))
    return files


def draw_plots(path, enabled: bool = True) -> list[Path]:
    """The CLI's ``--plot`` hook: :func:`plot_output` of ``path`` when ``enabled``, naming each file written."""
    if not enabled:
        return []
    files = plot_output(path)
    for f in files:
        print(f"wrote {f}")
    return files

