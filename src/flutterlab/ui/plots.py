"""Plot data (pure functions of results) and the Bokeh figures of the explorer.

The functions at the top turn engine results into plain column dicts; they hold no state
and are what the non-browser tests check.  :class:`ExplorerFigures` owns the Bokeh figures
and their ``ColumnDataSource``s; the explorer fills the sources with those dicts.  Every
figure keeps Bokeh's save tool (PNG, client side); the app's exports use the CLI's figures
(:mod:`flutterlab.figures`, see :meth:`flutterlab.ui.explorer.Explorer.png`).
"""

from __future__ import annotations

import math
import re

import numpy as np

__all__ = [
    "MEASURE_LABELS", "PALETTE", "BRANCH_COLORS", "split_unit", "axis_label", "branch_columns", "segments", "special_columns", "multiplier_columns",
    "reconstruct", "locus_columns", "branches_columns", "kept_columns", "branch_label", "sync_legend", "ExplorerFigures",
    "SpeedUnits",
]

MEASURE_LABELS = {
    "amp": "half peak-to-peak",
    "a1": "first-harmonic amplitude",
    "max": "maximum",
    "min": "minimum",
}

CURRENT_COLOR = "#1f3b73"
#: one colour per branch of the current run (branch k continues from the k-th flutter onset)
BRANCH_COLORS = ["#1f3b73", "#e6550d", "#2ca02c", "#9467bd", "#8c564b", "#17becf"]
#: colours of kept branches (lighter lines, distinct from the current branches)
PALETTE = ["#d62728", "#ff7f0e", "#e377c2", "#bcbd22", "#7f7f7f", "#17becf", "#8c564b", "#9467bd", "#2ca02c"]

_SUPERSCRIPTS = str.maketrans("0123456789-", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079\u207b")


def split_unit(unit: str) -> tuple[str, str]:
    """``"m/m (tip displacement / y_Tw)"`` -> ``("m/m", "tip displacement / y_Tw")``: the unit as
    it reads on an axis (powers as superscripts, Omega as a letter) and its explanation (for a tooltip)."""
    unit = (unit or "").strip()
    note = ""
    m = re.match(r"^(.*?)\s*\((.*)\)\s*$", unit)
    if m and m.group(1):
        unit, note = m.group(1).strip(), m.group(2).strip()
    unit = re.sub(r"\^(-?\d+)", lambda g: g.group(1).translate(_SUPERSCRIPTS), unit)
    unit = unit.replace("Omega", "\u03a9").replace(" / ", "/")
    return ("" if unit == "-" else unit), note


def axis_label(name: str, unit: str = "", what: str = "") -> str:
    """``q1, half peak-to-peak [m/m]``: words first, the unit in brackets."""
    short, _ = split_unit(unit)
    return f"{name}{', ' + what if what else ''}" + (f" [{short}]" if short else "")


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



class SpeedUnits:
    """Labels of speed and frequency from a model's units table (``System.unit_table``) or a Branch's
    ``units`` dict: ``V [m/s]`` and Hz in SI, the model's own symbols (``U*``, rad per unit of tau) for a
    nondimensional model (which has no Hz).
    """

    def __init__(self, system: str = "SI", speed: str = "m/s", time: str = "s", angular_frequency: str = "rad/s"):
        self.nondimensional = str(system) == "nondimensional"
        self.symbol = speed.split("=")[0].strip() if self.nondimensional else "V"
        self.unit = "" if self.nondimensional else speed
        self.hz = not self.nondimensional and time == "s"
        self.omega_unit = angular_frequency
        self.time_axis = f"{time.split('=')[0].strip()} (nondimensional)" if self.nondimensional else f"t [{time}]"

    @classmethod
    def of(cls, obj=None) -> "SpeedUnits":
        """From a System (``unit_table``), a Branch (``units`` dict), a units dict or None (SI)."""
        u = getattr(obj, "unit_table", None)
        if u is not None:
            return cls(u.system, u.speed, u.time, u.angular_frequency)
        d = getattr(obj, "units", obj)
        if isinstance(d, dict) and "system" in d:
            return cls(d.get("system", "SI"), d.get("speed", "m/s"), d.get("time", "s"),
                       d.get("angular_frequency", "rad/s"))
        return cls()

    def speed(self, V, fmt: str = ".4g") -> str:
        """``17.96 m/s`` (SI) or ``0.8321`` (nondimensional)."""
        return f"{V:{fmt}}" + (f" {self.unit}" if self.unit else "")

    def eq(self, V, fmt: str = ".4f") -> str:
        """``V = 17.9600 m/s`` or ``U* = 0.8321``."""
        return f"{self.symbol} = {self.speed(V, fmt)}"

    def freq(self, omega, fmt: str = ".4f") -> str:
        """``f = 3.2100 Hz`` (SI) or ``omega = 0.3100 rad per unit of tau`` (no Hz without SI time)."""
        if self.hz:
            return f"f = {omega / (2 * math.pi):{fmt}} Hz"
        return f"\u03c9 = {omega:{fmt}} {self.omega_unit}"

    def axis(self) -> str:
        return f"{self.symbol} [{self.unit}]" if self.unit else f"{self.symbol} (nondimensional)"

    def freq_axis(self) -> str:
        return "f [Hz]" if self.hz else f"\u03c9 [{self.omega_unit}]"


def special_columns(branch, dofs, dof: str, measure: str, points=None, color: str = CURRENT_COLOR) -> dict:
    """Markers with labels: the Hopf point (amplitude 0), folds, stability changes.

    Every marker has a label; a stability change at the speed of a fold (within 0.1 %) is the
    fold's own and is not marked twice.
    """
    j = list(dofs).index(dof)
    su = SpeedUnits.of(branch)
    V, y, kind, label = [], [], [], []
    for h in branch.hopf:
        V.append(h["V"])
        y.append(0.0)
        kind.append("hopf")
        label.append(f"Hopf {su.speed(h['V'])}")
    pts = branch.points if points is None else points
    folds = [p.V for p in pts if p.kind == "fold"]
    for p in pts:
        if p.kind == "fold":
            V.append(p.V)
            y.append(float(p.measures[measure][j]))
            kind.append("fold")
            label.append(f"fold {su.speed(p.V, '.4f')}")
        elif p.kind == "stability-change":
            if any(abs(p.V - f) <= 1e-3 * max(abs(f), 1e-9) for f in folds):
                continue
            V.append(p.V)
            y.append(float(p.measures[measure][j]))
            kind.append("stability change")
            label.append(f"stability change {su.speed(p.V)}")
    marker = ["triangle" if k == "stability change" else "diamond" for k in kind]
    words = {"hopf": "Hopf point (flutter onset)", "fold": "fold (turning point)", "stability change": "stability change"}
    return {"V": V, "y": y, "kind": kind, "label": label, "color": [color] * len(V), "marker": marker,
            "what": [words[k] for k in kind]}


def marker_labels(special: dict) -> dict:
    """The text labels drawn next to the markers: Hopf points and folds (stability changes are
    told apart by their triangle marker and their hover text, so that labels never pile up)."""
    keep = [i for i, k in enumerate(special["kind"]) if k != "stability change"]
    out = {c: [special[c][i] for i in keep] for c in ("V", "y", "label")}
    # Hopf points all sit at amplitude 0: their labels are stacked, one line each, so they never overlap
    n_hopf, dy = 0, []
    for i in keep:
        if special["kind"][i] == "hopf":
            dy.append(-4 + 15 * n_hopf)
            n_hopf += 1
        else:
            dy.append(-4)
    out["dy"] = dy
    return out


def branch_label(k: int, branch) -> str:
    """Legend entry of branch ``k`` (0-based) of a run: the onset it continues from."""
    su = SpeedUnits.of(branch)
    if not branch.hopf and branch.points and branch.points[0].kind == "restart":
        return f"branch {k + 1}: from a picked point at {su.eq(branch.points[0].V, '.4g')}"
    h = branch.hopf[0]["V"] if branch.hopf else float("nan")
    return f"branch {k + 1}: from Hopf {su.speed(h)}"


def kept_columns(kept, dof: str, measure: str) -> tuple:
    """``(stable, unstable)`` multi-line columns (``xs, ys, color, label``) of the kept branches (dicts
    with ``branch``, ``points``, ``color``, ``label``) for ``dof`` and ``measure``; points of unknown
    stability go with the stable lines; branches without ``dof`` are left out."""
    ks = {"xs": [], "ys": [], "color": [], "label": []}
    ku = {"xs": [], "ys": [], "color": [], "label": []}
    for k in kept:
        if dof not in k["branch"].dofs:
            continue
        cols = branch_columns(k["points"], k["branch"].dofs, dof, measure)
        segs = segments(cols["V"], cols["y"], cols["stability"])
        for name, tgt in (("stable", ks), ("unknown", ks), ("unstable", ku)):
            for xs, ys in zip(segs[name]["xs"], segs[name]["ys"]):
                tgt["xs"].append(xs)
                tgt["ys"].append(ys)
                tgt["color"].append(k["color"])
                tgt["label"].append(k["label"])
    return ks, ku


def branches_columns(branches, dof: str, measure: str) -> dict:
    """Plot data of the branches of one run (one colour each), as the sources of
    :class:`ExplorerFigures` take them: ``points`` (all points, columns of :func:`branch_columns`
    plus ``branch``, ``color``, ``label``), ``stable``/``unstable``/``unknown`` (line segments with
    ``color``), ``mu`` (mu_max lines), ``special`` (labelled markers)."""
    pts_cols = {k: [] for k in _empty_points()}
    segs = {k: {"xs": [], "ys": [], "color": []} for k in ("stable", "unstable", "unknown")}
    mu = {"xs": [], "ys": [], "color": []}
    spec = {"V": [], "y": [], "kind": [], "label": [], "color": [], "marker": [], "what": []}
    offset = 0
    for k, (branch, points) in enumerate(branches):
        if not points or dof not in branch.dofs:
            offset += len(points)
            continue
        color = BRANCH_COLORS[k % len(BRANCH_COLORS)]
        cols = branch_columns(points, branch.dofs, dof, measure)
        n = len(points)
        cols["i"] = np.arange(offset, offset + n)
        cols["branch"] = [k + 1] * n
        cols["color"] = [color] * n
        cols["branch_label"] = [branch_label(k, branch)] * n
        for c in pts_cols:
            pts_cols[c].extend(list(cols[c]))
        sg = segments(cols["V"], cols["y"], cols["stability"])
        for name in segs:
            segs[name]["xs"] += sg[name]["xs"]
            segs[name]["ys"] += sg[name]["ys"]
            segs[name]["color"] += [color] * len(sg[name]["xs"])
        mu["xs"].append(cols["V"].tolist())
        mu["ys"].append(cols["mu"].tolist())
        mu["color"].append(color)
        sp = special_columns(branch, branch.dofs, dof, measure, points, color)
        for c in spec:
            spec[c] += sp[c]
        offset += n
    return {"points": pts_cols, **segs, "mu": mu, "special": spec}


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


def locus_columns(locus, hz: bool = True) -> dict:
    """Root-locus lines (one per eigenvalue with Im >= 0): damping ratio and frequency in Hz
    (``hz=False``, a nondimensional model: the angular frequency omega in its own time unit)."""
    V = np.asarray(locus.V, dtype=float)
    lam = np.asarray(locus.eigenvalues)
    # oscillatory modes only (one of each conjugate pair); real (lag, divergence) roots are left out
    keep = [k for k in range(lam.shape[1]) if np.nanmedian(lam[:, k].imag) > 1e-9]
    colors = [PALETTE[i % len(PALETTE)] for i in range(len(keep))]
    return {
        "xs": [V.tolist() for _ in keep],
        "damping": [np.asarray(locus.damping_ratio)[:, k].tolist() for k in keep],
        "freq": [(np.asarray(locus.frequency_hz)[:, k] * (1.0 if hz else 2 * math.pi)).tolist() for k in keep],
        "color": colors,
        "mode": [f"mode {i + 1}" for i in range(len(keep))],
    }


# ---------------------------------------------------------------------------- figures
def _legend_outside(fig, where: str = "right", **kw):
    """Move the figure's legend out of the data frame (clicking an entry hides its lines)."""
    leg = fig.legend[0]
    fig.add_layout(leg, where)
    leg.click_policy = "hide"
    leg.label_text_font_size = kw.pop("font", "10px")
    leg.background_fill_alpha = 0.0
    leg.border_line_alpha = 0.0
    leg.padding = kw.pop("padding", 2)
    leg.spacing = kw.pop("spacing", 0)
    leg.margin = kw.pop("margin", 4)
    leg.glyph_width = kw.pop("glyph_width", 16)
    for k, v in kw.items():
        setattr(leg, k, v)
    return leg


def sync_legend(fig):
    """Show a legend entry only when one of its renderers has data (no entry without data).

    An entry made by ``legend_field`` has one item per value already; the whole legend is hidden
    when no entry is left.
    """
    for leg in fig.legend:
        any_shown = False
        for item in leg.items:
            has = False
            for r in item.renderers:
                src = getattr(r, "data_source", None)
                data = getattr(src, "data", {}) or {}
                col = next(iter(data.values()), [])
                has = has or (len(col) > 0 and r.visible is not False)
            item.visible = bool(has)
            any_shown = any_shown or has
        leg.visible = any_shown


class ExplorerFigures:
    """The explorer's Bokeh figures and sources (one set per session).

    Sources: ``points`` (the points of every branch of the run, shared by the bifurcation
    diagram and the mu_max plot so that a selection in one shows in the other),
    ``stable``/``unstable``/``unknown`` (line segments, coloured by branch), ``mu_lines``,
    ``special`` (Hopf, fold, stability-change markers, each labelled), ``onsets`` (flutter
    onsets, vertical lines), ``kept_*`` (kept branches), ``mult`` (multipliers of the selected
    point), ``th_rec``/``th_int`` (time histories), ``locus`` (root locus).  Legends sit outside
    the data; an entry shows only when it has data.
    """

    def __init__(self, width: int = 620, height: int = 420, responsive: bool = True):
        from bokeh.models import (ColumnDataSource, CustomJS, HoverTool, LabelSet,
                                  SaveTool, Span, TapTool)
        from bokeh.plotting import figure

        def S(data, name):
            return ColumnDataSource(data=data, name=f"src_{name}")

        self.points = S(_empty_points(), "points")
        self.stable = S({"xs": [], "ys": [], "color": []}, "stable")
        self.unstable = S({"xs": [], "ys": [], "color": []}, "unstable")
        self.unknown = S({"xs": [], "ys": [], "color": []}, "unknown")
        self.mu_lines = S({"xs": [], "ys": [], "color": []}, "mu_lines")
        self.special = S({"V": [], "y": [], "kind": [], "label": [], "color": [], "marker": [], "what": []}, "special")
        self.special_labels = S({"V": [], "y": [], "label": [], "dy": []}, "special_labels")
        self.onsets = S({"V": [], "label": [], "color": []}, "onsets")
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
        sizing = {"sizing_mode": "stretch_width"} if responsive else {}
        self._sizing = sizing

        tools = "pan,wheel_zoom,box_zoom,reset"
        # ---- bifurcation diagram
        bif = figure(width=width, height=height, tools=tools, title="Bifurcation diagram", min_width=380,
                     x_axis_label="V [m/s]", y_axis_label="amplitude", name="bifurcation", **sizing)
        bif.add_tools(SaveTool(filename="bifurcation"))
        bif.toolbar.autohide = True
        bif.multi_line("xs", "ys", source=self.kept_stable, line_color="color", line_width=1.6,
                       line_alpha=0.8, legend_field="label")  # (each legend field its own column name)
        r_ku = bif.multi_line("xs", "ys", source=self.kept_unstable, line_color="color", line_width=1.6,
                              line_alpha=0.8, line_dash="dashed")
        r_st = bif.multi_line("xs", "ys", source=self.stable, line_color="color", line_width=2.6, name="stable",
                              legend_label="stable LCO")
        r_un = bif.multi_line("xs", "ys", source=self.unstable, line_color="color", line_width=2.2,
                              line_dash="dashed", name="unstable", legend_label="unstable LCO")
        r_uk = bif.multi_line("xs", "ys", source=self.unknown, line_color="color", line_width=2.0,
                              line_dash="dotted", name="unknown", legend_label="stability not computed")
        r_obs = bif.scatter("V", "y", source=self.observations, marker="square", size=8, fill_color="white",
                            line_color="black", legend_label="measured LCOs (rig)")
        r_pts = bif.scatter("V", "y", source=self.points, size=6, color="color", alpha=0.7,
                            selection_color="#ff2200", selection_alpha=1.0, nonselection_alpha=0.5,
                            hover_color="#ff8800", name="points", legend_field="branch_label")
        r_pts.selection_glyph.size = 13
        bif.vspan(x="V", source=self.onsets, line_color="color", line_width=1.2, line_dash="dotdash", line_alpha=0.8)
        r_sp = bif.scatter("V", "y", source=self.special, marker="marker", size=13, fill_color="color",
                           line_color="black", name="special", legend_field="what")
        bif.add_layout(LabelSet(x="V", y="y", text="label", source=self.special_labels, x_offset=10, y_offset="dy",
                                text_font_size="11px", text_color="#333333", background_fill_color="white",
                                background_fill_alpha=0.85, text_baseline="middle"))
        self._bif_legend = _legend_outside(bif, "right")
        r_obs.visible = False
        self.r_obs = r_obs
        hover = HoverTool(renderers=[r_pts], tooltips=[("point", "@i (branch @branch)"), ("V", "@V{0.0000} m/s"),
                                                       ("amplitude", "@y{0.00000}"), ("f", "@f_hz{0.0000} Hz"),
                                                       ("mu_max", "@mu{0.0000}"), ("", "@stability @kind point")])
        hover_sp = HoverTool(renderers=[r_sp], tooltips=[("", "@label"), ("V", "@V{0.000000} m/s"), ("amplitude", "@y{0.00000}")])
        self._hover_select = CustomJS(args=dict(src=self.points), code=_HOVER_SELECT_JS)
        hover.callback = self._hover_select
        bif.add_tools(hover, hover_sp, TapTool(renderers=[r_pts]))
        self.bifurcation = bif
        bif.tags = [self.run]  # keeps the run marker in the page's document
        self.hover = hover
        self.hover_sp = hover_sp
        del r_ku, r_st, r_un, r_uk

        # ---- Floquet: multipliers in the complex plane
        fl = figure(width=300, height=300, tools=tools, title="Floquet multipliers", match_aspect=True,
                    x_axis_label="Re \u03bc", y_axis_label="Im \u03bc", name="floquet")
        fl.add_tools(SaveTool(filename="floquet"))
        fl.toolbar.autohide = True
        fl.title.text_font_size = "12px"
        th = np.linspace(0, 2 * np.pi, 241)
        fl.line(np.cos(th), np.sin(th), line_color="#888888", line_dash="dashed", legend_label="unit circle")
        fl.scatter("re", "im", source=self.mult, marker="x", size=11, line_width=2.5, color="#d62728",
                   legend_label="multipliers")
        fl.scatter("re", "im", source=self.mult_other, marker="circle", size=12, fill_alpha=0,
                   line_color="#2ca02c", line_width=2, legend_label="recomputed")
        fl.add_tools(HoverTool(tooltips=[("\u03bc", "@re{0.00000} + @im{0.00000}i"), ("|\u03bc|", "@mod{0.000000}"),
                                         ("", "@which")]))
        _legend_outside(fl, "below", font="9px", orientation="horizontal", glyph_width=12, spacing=6)
        self.floquet = fl

        # ---- mu_max along the branch (shares the points source: linked selection)
        mu = figure(width=300, height=210, tools=tools, title="Largest non-trivial |\u03bc|",
                    x_axis_label="V [m/s]", y_axis_label="\u03bc_max", x_range=bif.x_range, name="mu_max")
        mu.add_tools(SaveTool(filename="mu_max"))
        mu.toolbar.autohide = True
        mu.title.text_font_size = "12px"
        mu.add_layout(Span(location=1.0, dimension="width", line_color="#888888", line_dash="dashed"))
        mu.multi_line("xs", "ys", source=self.mu_lines, line_color="color")
        r_mu = mu.scatter("V", "mu", source=self.points, size=5, color="color", selection_color="#ff2200",
                          nonselection_alpha=0.5, hover_color="#ff8800")
        r_mu.selection_glyph.size = 11
        hover_mu = HoverTool(renderers=[r_mu], tooltips=[("point", "@i (branch @branch)"), ("V", "@V{0.0000} m/s"),
                                                         ("mu_max", "@mu{0.00000}")],
                             callback=self._hover_select)
        mu.add_tools(hover_mu, TapTool(renderers=[r_mu]))
        self.mu_max = mu
        self.hover_mu = hover_mu

        # ---- time history of the selected point
        tf = figure(width=620, height=260, tools=tools, title="Time history of the selected LCO", min_width=380,
                    x_axis_label="t [s]", y_axis_label="displacement", name="time_history", **sizing)
        tf.add_tools(SaveTool(filename="time_history"))
        tf.toolbar.autohide = True
        tf.line("t", "x", source=self.th_rec, line_width=2, color=CURRENT_COLOR, legend_label="reconstructed (HBM)")
        tf.line("t", "x", source=self.th_int, line_width=1.5, color="#d62728", line_dash="dashed",
                legend_label="time integration")
        _legend_outside(tf, "right")
        self.time_history = tf

        # ---- root locus figures are built when first shown (see locus_figures)
        self._tools = tools
        self._locus_figs = None
        self._onsets = []
        self.refresh_legends()

    def locus_figures(self):
        """The root-locus figures (damping ratio and frequency against V), built on first use."""
        if self._locus_figs is not None:
            return self._locus_figs
        from bokeh.models import LabelSet, SaveTool, Span
        from bokeh.plotting import figure

        tools = self._tools
        ld = figure(width=420, height=280, tools=tools, title="Root locus: damping ratio", x_axis_label="V [m/s]",
                    y_axis_label="damping ratio \u03b6 [-]", name="locus_damping", **self._sizing)
        ld.add_tools(SaveTool(filename="locus_damping"))
        ld.multi_line("xs", "damping", source=self.locus, line_color="color", line_width=1.8)
        ld.add_layout(Span(location=0.0, dimension="width", line_color="#888888", line_dash="dashed"))
        lf = figure(width=420, height=280, tools=tools, title="Root locus: frequency", x_axis_label="V [m/s]",
                    y_axis_label="f [Hz]", x_range=ld.x_range, name="locus_frequency", **self._sizing)
        lf.add_tools(SaveTool(filename="locus_frequency"))
        lf.multi_line("xs", "freq", source=self.locus, line_color="color", line_width=1.8)
        for f in (ld, lf):
            f.toolbar.autohide = True
            f.vspan(x="V", source=self.onsets, line_color="color", line_width=1.5, line_dash="dotdash")
            f.add_layout(LabelSet(x="V", y=6, y_units="screen", text="label", source=self.onsets, x_offset=4,
                                  text_font_size="10px", text_color="color", angle=math.pi / 2))
        self._locus_figs = (ld, lf)
        if getattr(self, "units", None) is not None:
            self.set_units(self.units)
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

    def refresh_legends(self):
        """Legend entries follow the data (see :func:`sync_legend`)."""
        for f in (self.bifurcation, self.floquet, self.time_history):
            sync_legend(f)

    def save_tool(self, name: str):
        from bokeh.models import SaveTool

        fig = self.figures[name]
        return next(t for t in fig.toolbar.tools if isinstance(t, SaveTool))

    def set_hover_select(self, on: bool):
        cb = self._hover_select if on else None
        self.hover.callback = cb
        self.hover_mu.callback = cb

    def set_branches(self, cols: dict):
        """Draw the branches of a run (the dict of :func:`branches_columns`)."""
        self.points.data = cols["points"]
        self.stable.data = cols["stable"]
        self.unstable.data = cols["unstable"]
        self.unknown.data = cols["unknown"]
        self.mu_lines.data = cols["mu"]
        self.special.data = cols["special"]
        self.special_labels.data = marker_labels(cols["special"])
        self.refresh_legends()

    def set_kept(self, kept_stable: dict, kept_unstable: dict):
        self.kept_stable.data = kept_stable
        self.kept_unstable.data = kept_unstable
        self.refresh_legends()

    def set_units(self, units: SpeedUnits):
        """Speed and frequency axis labels and hover texts in the model's units (:class:`SpeedUnits`)."""
        self.units = units
        for f in (self.bifurcation, self.mu_max) + tuple(self._locus_figs or ()):
            f.xaxis.axis_label = units.axis()
        self.time_history.xaxis.axis_label = units.time_axis
        if self._locus_figs is not None:
            self._locus_figs[1].yaxis.axis_label = units.freq_axis()
        sym, un = units.symbol, (f" {units.unit}" if units.unit else "")
        fcol = ("f", "@f_hz{0.0000} Hz") if units.hz else ("\u03c9", "@omega{0.0000} " + units.omega_unit)
        if not hasattr(self, "_si_tips"):  # the SI tooltips as built, the source of every relabelling
            self._si_tips = {id(h): list(h.tooltips) for h in (self.hover, self.hover_mu, self.hover_sp)}
        for hv in (self.hover, self.hover_mu, self.hover_sp):
            hv.tooltips = [fcol if n == "f" else (sym if n == "V" else n, v.replace(" m/s", un))
                           for n, v in self._si_tips[id(hv)]]

    def set_onsets(self, onsets):
        """Flutter onsets ``[(V, f Hz), ...]`` (speed in the model's unit) as vertical lines, coloured as their branches."""
        su = getattr(self, "units", None) or SpeedUnits()
        self._onsets = [(float(V), None if f is None else float(f)) for V, f in onsets]
        self.onsets.data = {
            "V": [V for V, _ in self._onsets],
            "label": [f"flutter {su.speed(V)}" + (f", {su.freq(2 * math.pi * f, '.3g')}" if f else "")
                      for V, f in self._onsets],
            "color": [BRANCH_COLORS[k % len(BRANCH_COLORS)] for k in range(len(self._onsets))],
        }

    def set_flutter(self, V_f: float | None, f_hz: float | None = None):
        """One flutter onset (or none): :meth:`set_onsets` with a single entry."""
        self.set_onsets([] if V_f is None else [(V_f, f_hz)])

    def set_axis_labels(self, dof: str, measure: str, unit: str):
        self.bifurcation.yaxis.axis_label = axis_label(dof, unit, MEASURE_LABELS.get(measure, measure))
        self.time_history.yaxis.axis_label = axis_label(dof, unit)


_HOVER_SELECT_JS = """
const idx = cb_data.index.indices;
if (idx.length > 0) {
  const cur = src.selected.indices;
  if (cur.length !== 1 || cur[0] !== idx[0]) { src.selected.indices = [idx[0]]; }
}
"""


def _empty_points():
    return {"i": [], "V": [], "y": [], "omega": [], "f_hz": [], "mu": [], "stability": [], "kind": [],
            "branch": [], "color": [], "branch_label": []}


def has_data(sources) -> bool:
    """Whether any of the ``ColumnDataSource``s holds a row."""
    for src in sources:
        col = next(iter(src.data.values()), [])
        if len(col):
            return True
    return False


def placeholder(fig, sources, text: str, **kw):
    """The figure once one of ``sources`` has data; until then a short note of the same size.

    An empty Bokeh figure shows a blank frame and makes BokehJS warn "could not set initial
    ranges"; the figure goes to the page only when it has something to show, and stays there.
    """
    import panel as pn

    from . import _escape as _esc  # a title can hold a model's DoF names: escaped
    from ._worker import after_updates

    width = kw.pop("width", None) or (fig.width if fig.sizing_mode in (None, "fixed") else None)
    height = fig.height or 200
    note = pn.pane.HTML(
        f"<div style='border:1px dashed #bbb;color:#666;font-size:12px;height:{height - 22}px;display:flex;"
        f"align-items:center;justify-content:center;text-align:center;padding:0 8px'>"
        f"<span><b>{_esc.text(fig.title.text if fig.title is not None else '')}</b><br>{_esc.text(text)}</span></div>",
        height=height, sizing_mode="stretch_width" if width is None else None, css_classes=["fl-placeholder"],
        **({"width": width} if width else {}))
    holder = pn.Column(sizing_mode=kw.pop("sizing_mode", None) or ("stretch_width" if width is None else None),
                       **({"width": width} if width else {}))
    pane = pn.pane.Bokeh(fig, **kw)
    holder.objects = [pane if has_data(sources) else note]

    def show() -> bool:
        """Swap the note for the figure once there are data; True once the figure is shown."""
        if holder.objects and holder.objects[0] is note and has_data(sources):
            holder.objects = [pane]
        return not (holder.objects and holder.objects[0] is note)

    # a change made in a page update (the app's own, inside a hold of the document) is seen by the
    # check that runs after every update; a change made elsewhere (no server, a notebook) by Bokeh's
    # own callback
    after_updates(show)
    for src in sources:
        src.on_change("data", lambda attr, old, new: show())
    return holder
