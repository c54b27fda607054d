"""Plot data (pure functions of results) and the Bokeh figures of the explorer.

The functions at the top turn engine results into plain column dicts; they hold no state
and are what the non-browser tests check.  :class:`ExplorerFigures` owns the Bokeh figures
and their ``ColumnDataSource``s; the explorer fills the sources with those dicts.  Every
figure keeps Bokeh's save tool (PNG, client side).  :func:`standalone_html` renders the same
data into a self-contained HTML file with inlined resources (works offline).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "MEASURE_LABELS", "PALETTE", "branch_columns", "segments", "special_columns", "multiplier_columns",
    "reconstruct", "locus_columns", "ExplorerFigures", "standalone_html",
]

MEASURE_LABELS = {
    "amp": "half peak-to-peak",
    "a1": "first-harmonic amplitude",
    "max": "maximum",
    "min": "minimum",
}

CURRENT_COLOR = "#1f3b73"
PALETTE = ["#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]


# ---------------------------------------------------------------------------- pure data
def _stability_word(p) -> str:
    st = p.stable
    if st is None:
        return "unknown"
    return "stable" if st else "unstable"


def branch_columns(points, dofs, dof: str, measure: str) -> dict:
    """One row per branch point: index, V, the chosen measure y, omega, Hz, mu_max, stability, kind."""
    j = list(dofs).index(dof)
    n = len(points)
    cols = {
        "i": np.arange(n),
        "V": np.array([p.V for p in points], dtype=float),
        "y": np.array([p.measures[measure][j] for p in points], dtype=float),
        "omega": np.array([p.omega for p in points], dtype=float),
        "f_hz": np.array([p.omega / (2 * math.pi) for p in points], dtype=float),
        "mu": np.array([p.mu_max for p in points], dtype=float),
        "stability": [_stability_word(p) for p in points],
        "kind": [p.kind for p in points],
    }
    return cols


def segments(V, y, stability) -> dict[str, dict]:
    """Split a branch into runs of equal stability for line styles.

    Returns ``{"stable": {"xs", "ys"}, "unstable": {...}, "unknown": {...}}``; consecutive
    runs share their boundary point so the drawn line is continuous.
    """
    out = {k: {"xs": [], "ys": []} for k in ("stable", "unstable", "unknown")}
    n = len(V)
    if n == 0:
        return out
    start = 0
    for k in range(1, n + 1):
        if k == n or stability[k] != stability[start]:
            end = min(k + 1, n)  # include the first point of the next run
            if end - start >= 2 or n == 1:
                out[stability[start]]["xs"].append(list(map(float, V[start:end])))
                out[stability[start]]["ys"].append(list(map(float, y[start:end])))
            start = k
    return out


def special_columns(branch, dofs, dof: str, measure: str, points=None) -> dict:
    """Markers with labels: the Hopf point (amplitude 0), folds, stability changes."""
    j = list(dofs).index(dof)
    V, y, kind, label = [], [], [], []
    for h in branch.hopf:
        V.append(h["V"])
        y.append(0.0)
        kind.append("hopf")
        label.append(f"Hopf {h['V']:.4f} m/s")
    pts = branch.points if points is None else points
    for p in pts:
        if p.kind == "fold":
            V.append(p.V)
            y.append(float(p.measures[measure][j]))
            kind.append("fold")
            label.append(f"fold {p.V:.4f} m/s")
        elif p.kind == "stability-change":
            V.append(p.V)
            y.append(float(p.measures[measure][j]))
            kind.append("stability change")
            label.append("")
    return {"V": V, "y": y, "kind": kind, "label": label}


def multiplier_columns(floquet) -> dict:
    """Floquet multipliers of one point: real, imaginary, modulus, trivial or not."""
    if floquet is None:
        return {"re": [], "im": [], "mod": [], "which": []}
    mu = np.asarray(floquet.multipliers, dtype=complex)
    which = ["trivial" if k == floquet.trivial_index else "non-trivial" for k in range(mu.size)]
    return {"re": mu.real.tolist(), "im": mu.imag.tolist(), "mod": np.abs(mu).tolist(), "which": which}


def reconstruct(point, dofs, dof: str, periods: float = 2.0, n: int = 256) -> dict:
    """Time history of ``dof`` over ``periods`` periods from the point's Fourier coefficients."""
    from ..hbm import evaluate

    N = len(dofs)
    j = list(dofs).index(dof)
    theta = np.linspace(0.0, 2 * math.pi * periods, int(n * periods) + 1)
    X = evaluate(point.states, theta)
    return {"t": (theta / point.omega).tolist(), "x": X[:, N + j].tolist()}


def locus_columns(locus) -> dict:
    """Root-locus lines (one per eigenvalue with Im >= 0): damping ratio and frequency in Hz."""
    V = np.asarray(locus.V, dtype=float)
    lam = np.asarray(locus.eigenvalues)
    # oscillatory modes only (one of each conjugate pair); real (lag, divergence) roots are left out
    keep = [k for k in range(lam.shape[1]) if np.nanmedian(lam[:, k].imag) > 1e-9]
    colors = [PALETTE[i % len(PALETTE)] for i in range(len(keep))]
    return {
        "xs": [V.tolist() for _ in keep],
        "damping": [np.asarray(locus.damping_ratio)[:, k].tolist() for k in keep],
        "freq": [np.asarray(locus.frequency_hz)[:, k].tolist() for k in keep],
        "color": colors,
        "mode": [f"mode {i + 1}" for i in range(len(keep))],
    }


# ---------------------------------------------------------------------------- figures
class ExplorerFigures:
    """The explorer's Bokeh figures and sources (one set per session).

    Sources: ``points`` (current branch, shared by the bifurcation diagram and the mu_max
    plot so that a selection in one shows in the other), ``stable``/``unstable``/``unknown``
    (line segments), ``special`` (Hopf, fold, stability-change markers), ``kept_*`` (kept
    branches), ``mult`` (multipliers of the selected point), ``th_rec``/``th_int`` (time
    histories), ``locus`` (root locus).
    """

    def __init__(self, width: int = 620, height: int = 420):
        from bokeh.models import (ColumnDataSource, CustomJS, HoverTool, LabelSet,
                                  SaveTool, Span, TapTool)
        from bokeh.plotting import figure

        def S(data, name):
            return ColumnDataSource(data=data, name=f"src_{name}")

        self.points = S(_empty_points(), "points")
        self.stable = S({"xs": [], "ys": []}, "stable")
        self.unstable = S({"xs": [], "ys": []}, "unstable")
        self.unknown = S({"xs": [], "ys": []}, "unknown")
        self.special = S({"V": [], "y": [], "kind": [], "label": []}, "special")
        self.kept_stable = S({"xs": [], "ys": [], "color": [], "label": []}, "kept_stable")
        self.kept_unstable = S({"xs": [], "ys": [], "color": [], "label": []}, "kept_unstable")
        self.mult = S({"re": [], "im": [], "mod": [], "which": []}, "mult")
        self.mult_other = S({"re": [], "im": [], "mod": [], "which": []}, "mult_other")
        self.th_rec = S({"t": [], "x": []}, "th_rec")
        self.th_int = S({"t": [], "x": []}, "th_int")
        self.locus = S({"xs": [], "damping": [], "freq": [], "color": [], "mode": []}, "locus")
        self.observations = S({"V": [], "y": [], "stability": []}, "observations")
        # run marker, changed after the branch data of every update (tests and the benchmark wait on it)
        self.run = S({"generation": [0], "label": [""], "final": [False], "n": [0]}, "run")

        tools = "pan,wheel_zoom,box_zoom,reset"
        # ---- bifurcation diagram
        bif = figure(width=width, height=height, tools=tools, title="Bifurcation diagram",
                     x_axis_label="V (m/s)", y_axis_label="amplitude", name="bifurcation")
        bif.add_tools(SaveTool(filename="bifurcation"))
        r_ks = bif.multi_line("xs", "ys", source=self.kept_stable, line_color="color", line_width=1.6,
                              line_alpha=0.8, legend_field="label")
        bif.multi_line("xs", "ys", source=self.kept_unstable, line_color="color", line_width=1.6,
                       line_alpha=0.8, line_dash="dashed")
        bif.multi_line("xs", "ys", source=self.stable, line_color=CURRENT_COLOR, line_width=2.6, name="stable")
        bif.multi_line("xs", "ys", source=self.unstable, line_color=CURRENT_COLOR, line_width=2.2,
                       line_dash="dashed", name="unstable")
        bif.multi_line("xs", "ys", source=self.unknown, line_color=CURRENT_COLOR, line_width=2.0,
                       line_dash="dotted", name="unknown")
        r_obs = bif.scatter("V", "y", source=self.observations, marker="square", size=8, fill_color="white",
                            line_color="black", legend_label="observations")
        r_pts = bif.scatter("V", "y", source=self.points, size=6, color=CURRENT_COLOR, alpha=0.7,
                            selection_color="#ff2200", selection_alpha=1.0, nonselection_alpha=0.5,
                            hover_color="#ff8800", name="points")
        r_pts.selection_glyph.size = 13
        r_sp = bif.scatter("V", "y", source=self.special, marker="diamond", size=14, color="#e6a100",
                           line_color="black", name="special")
        bif.add_layout(LabelSet(x="V", y="y", text="label", source=self.special, x_offset=10, y_offset=-4,
                                text_font_size="11px", text_color="#333333", background_fill_color="white",
                                background_fill_alpha=0.85, text_baseline="middle"))
        bif.legend.location = "top_left"
        bif.legend.label_text_font_size = "10px"
        bif.legend.background_fill_alpha = 0.6
        r_obs.visible = False
        self.r_obs = r_obs
        hover = HoverTool(renderers=[r_pts], tooltips=[("point", "@i"), ("V", "@V{0.0000} m/s"), ("amplitude", "@y{0.00000}"),
                                                       ("f", "@f_hz{0.0000} Hz"), ("mu_max", "@mu{0.0000}"),
                                                       ("", "@stability @kind")])
        hover_sp = HoverTool(renderers=[r_sp], tooltips=[("", "@kind"), ("V", "@V{0.000000} m/s"), ("amplitude", "@y{0.00000}")])
        self._hover_select = CustomJS(args=dict(src=self.points), code=_HOVER_SELECT_JS)
        hover.callback = self._hover_select
        bif.add_tools(hover, hover_sp, TapTool(renderers=[r_pts]))
        self.bifurcation = bif
        bif.tags = [self.run]  # keeps the run marker in the page's document
        self.hover = hover
        del r_ks

        # ---- Floquet: multipliers in the complex plane
        fl = figure(width=340, height=340, tools=tools, title="Floquet multipliers", match_aspect=True,
                    x_axis_label="Re mu", y_axis_label="Im mu", name="floquet")
        fl.add_tools(SaveTool(filename="floquet"))
        th = np.linspace(0, 2 * np.pi, 241)
        fl.line(np.cos(th), np.sin(th), line_color="#888888", line_dash="dashed", legend_label="unit circle")
        fl.scatter("re", "im", source=self.mult_other, marker="circle", size=12, fill_alpha=0,
                   line_color="#2ca02c", line_width=2, legend_label="recomputed")
        fl.scatter("re", "im", source=self.mult, marker="x", size=11, line_width=2.5, color="#d62728",
                   legend_label="multipliers")
        fl.add_tools(HoverTool(tooltips=[("mu", "@re{0.00000} + @im{0.00000}i"), ("|mu|", "@mod{0.000000}"), ("", "@which")]))
        fl.legend.location = "bottom_left"
        fl.legend.label_text_font_size = "9px"
        fl.legend.background_fill_alpha = 0.0
        fl.legend.border_line_alpha = 0.0
        fl.legend.padding = 2
        fl.legend.spacing = 0
        self.floquet = fl

        # ---- mu_max along the branch (shares the points source: linked selection)
        mu = figure(width=340, height=220, tools=tools, title="Largest non-trivial |multiplier|",
                    x_axis_label="V (m/s)", y_axis_label="mu_max", x_range=bif.x_range, name="mu_max")
        mu.add_tools(SaveTool(filename="mu_max"))
        mu.add_layout(Span(location=1.0, dimension="width", line_color="#888888", line_dash="dashed"))
        mu.line("V", "mu", source=self.points, line_color=CURRENT_COLOR, nonselection_line_alpha=1.0,
                selection_line_color=CURRENT_COLOR)
        r_mu = mu.scatter("V", "mu", source=self.points, size=5, color=CURRENT_COLOR, selection_color="#ff2200",
                          nonselection_alpha=0.5, hover_color="#ff8800")
        r_mu.selection_glyph.size = 11
        hover_mu = HoverTool(renderers=[r_mu], tooltips=[("point", "@i"), ("V", "@V{0.0000}"), ("mu_max", "@mu{0.00000}")],
                             callback=self._hover_select)
        mu.add_tools(hover_mu, TapTool(renderers=[r_mu]))
        self.mu_max = mu
        self.hover_mu = hover_mu

        # ---- time history of the selected point
        tf = figure(width=620, height=260, tools=tools, title="Time history of the selected LCO",
                    x_axis_label="t (s)", y_axis_label="displacement", name="time_history")
        tf.add_tools(SaveTool(filename="time_history"))
        tf.line("t", "x", source=self.th_rec, line_width=2, color=CURRENT_COLOR, legend_label="reconstructed (HBM)")
        tf.line("t", "x", source=self.th_int, line_width=1.5, color="#d62728", line_dash="dashed",
                legend_label="time integration")
        tf.legend.location = "top_right"
        tf.legend.label_text_font_size = "10px"
        tf.legend.background_fill_alpha = 0.6
        self.time_history = tf

        # ---- root locus figures are built when first shown (see locus_figures)
        self._tools = tools
        self._locus_figs = None
        self._flutter = (None, None)
        self.flutter_spans = []
        self.flutter_labels = []
        sp = Span(location=0.0, dimension="height", line_color="#e6a100", line_width=1.5, line_dash="dotdash",
                  visible=False)
        bif.add_layout(sp)
        self.flutter_spans.append(sp)

    def locus_figures(self):
        """The root-locus figures (damping ratio and frequency against V), built on first use."""
        if self._locus_figs is not None:
            return self._locus_figs
        from bokeh.models import Label, SaveTool, Span
        from bokeh.plotting import figure

        tools = self._tools
        ld = figure(width=340, height=260, tools=tools, title="Root locus: damping ratio", x_axis_label="V (m/s)",
                    y_axis_label="zeta", name="locus_damping")
        ld.add_tools(SaveTool(filename="locus_damping"))
        ld.multi_line("xs", "damping", source=self.locus, line_color="color", line_width=1.8)
        ld.add_layout(Span(location=0.0, dimension="width", line_color="#888888", line_dash="dashed"))
        lf = figure(width=340, height=260, tools=tools, title="Root locus: frequency", x_axis_label="V (m/s)",
                    y_axis_label="f (Hz)", x_range=ld.x_range, name="locus_frequency")
        lf.add_tools(SaveTool(filename="locus_frequency"))
        lf.multi_line("xs", "freq", source=self.locus, line_color="color", line_width=1.8)
        for f in (ld, lf):
            sp = Span(location=0.0, dimension="height", line_color="#e6a100", line_width=1.5, line_dash="dotdash",
                      visible=False)
            f.add_layout(sp)
            self.flutter_spans.append(sp)
            lb = Label(x=0.0, y=0, x_units="data", y_units="screen", x_offset=4, y_offset=8, text="",
                       text_font_size="10px", visible=False)
            f.add_layout(lb)
            self.flutter_labels.append(lb)
        self._locus_figs = (ld, lf)
        self.set_flutter(*self._flutter)
        return self._locus_figs

    @property
    def locus_damping(self):
        return self.locus_figures()[0]

    @property
    def locus_frequency(self):
        return self.locus_figures()[1]

    # ------------------------------------------------------------------ api
    @property
    def figures(self) -> dict:
        """All figures by name (builds the lazy ones)."""
        return {"bifurcation": self.bifurcation, "floquet": self.floquet, "mu_max": self.mu_max,
                "time_history": self.time_history, "locus_damping": self.locus_damping,
                "locus_frequency": self.locus_frequency}

    def save_tool(self, name: str):
        from bokeh.models import SaveTool

        fig = self.figures[name]
        return next(t for t in fig.toolbar.tools if isinstance(t, SaveTool))

    def set_hover_select(self, on: bool):
        cb = self._hover_select if on else None
        self.hover.callback = cb
        self.hover_mu.callback = cb

    def set_branch(self, cols: dict, segs: dict, special: dict):
        self.points.data = cols
        self.stable.data = segs["stable"]
        self.unstable.data = segs["unstable"]
        self.unknown.data = segs["unknown"]
        self.special.data = special

    def set_kept(self, kept_stable: dict, kept_unstable: dict):
        self.kept_stable.data = kept_stable
        self.kept_unstable.data = kept_unstable

    def set_flutter(self, V_f: float | None, f_hz: float | None = None):
        self._flutter = (V_f, f_hz)
        for sp in self.flutter_spans:
            sp.visible = V_f is not None
            if V_f is not None:
                sp.location = float(V_f)
        for lb in self.flutter_labels:
            lb.visible = V_f is not None
            if V_f is not None:
                lb.x = float(V_f)
                lb.text = f"flutter {V_f:.4f} m/s" + (f", {f_hz:.3f} Hz" if f_hz else "")

    def set_axis_labels(self, dof: str, measure: str, unit: str):
        u = f" ({unit})" if unit else ""
        self.bifurcation.yaxis.axis_label = f"{dof}: {MEASURE_LABELS.get(measure, measure)}{u}"
        self.time_history.yaxis.axis_label = f"{dof}{u}"


_HOVER_SELECT_JS = """
const idx = cb_data.index.indices;
if (idx.length > 0) {
  const cur = src.selected.indices;
  if (cur.length !== 1 || cur[0] !== idx[0]) { src.selected.indices = [idx[0]]; }
}
"""


def _empty_points():
    return {"i": [], "V": [], "y": [], "omega": [], "f_hz": [], "mu": [], "stability": [], "kind": []}


def copy_figures(src: ExplorerFigures) -> ExplorerFigures:
    """A fresh set of figures holding the same data (a Bokeh model lives in one document only)."""
    dst = ExplorerFigures()
    for name in ("points", "stable", "unstable", "unknown", "special", "kept_stable", "kept_unstable", "mult",
                 "mult_other", "th_rec", "th_int", "locus", "observations"):
        getattr(dst, name).data = {k: list(v) for k, v in getattr(src, name).data.items()}
    dst.points.selected.indices = list(src.points.selected.indices)
    dst.r_obs.visible = src.r_obs.visible
    dst.locus_figures()
    dst.set_flutter(*src._flutter)
    dst.bifurcation.yaxis.axis_label = src.bifurcation.yaxis.axis_label
    dst.time_history.yaxis.axis_label = src.time_history.yaxis.axis_label
    dst.bifurcation.title.text = src.bifurcation.title.text
    dst.set_hover_select(False)
    return dst


def standalone_html(figs: ExplorerFigures, title: str = "flutterlab") -> str:
    """Self-contained HTML (inlined BokehJS) of all explorer plots with their current data."""
    from bokeh.embed import file_html
    from bokeh.layouts import column, row
    from bokeh.resources import INLINE

    c = copy_figures(figs)
    layout = column(row(c.bifurcation, column(c.floquet, c.mu_max)),
                    row(c.time_history, c.locus_damping, c.locus_frequency))
    return file_html(layout, INLINE, title)
