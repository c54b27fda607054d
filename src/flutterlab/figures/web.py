"""Standalone interactive figures (one HTML file, Bokeh with inline resources: works offline, no CDN).

:func:`render_html` draws the same panels as :mod:`flutterlab.figures.static` (stable solid,
unstable dashed, special points labelled, units on the axes) with hover and zoom.
"""

from __future__ import annotations

import html as _html
import math
import re
from pathlib import Path

import numpy as np

from .data import Output
from .static import STABLE, UNKNOWN, UNSTABLE, iteration_rows, runs, special_amp, stat_text, unit_label

__all__ = ["render_html", "build_layout"]

# Bokeh names of this module, imported by _load_bokeh() when a figure is first built: importing the module
# loads no Bokeh (the engine imports no app library, tests/test_layers.py)
file_html = column = gridplot = row = ColumnDataSource = DataTable = Div = Label = TableColumn = figure = None
INLINE = None


def _load_bokeh() -> None:
    """Import the Bokeh names the builders use into this module (once)."""
    global file_html, column, gridplot, row, ColumnDataSource, DataTable, Div, Label, TableColumn, figure, INLINE
    if figure is not None:
        return
    from bokeh.embed import file_html
    from bokeh.layouts import column, gridplot, row
    from bokeh.models import ColumnDataSource, DataTable, Div, Label, TableColumn
    from bokeh.plotting import figure
    from bokeh.resources import INLINE

_W, _H = 620, 420


def _fig(title, x, y, **kw):
    p = figure(title=title, x_axis_label=x, y_axis_label=y, width=kw.pop("width", _W), height=kw.pop("height", _H),
               tools="pan,wheel_zoom,box_zoom,reset,save,hover", **kw)
    return p


def _curve(p, x, y, flags, legend=True):
    seen = set()
    for a, b, f in runs(flags):
        if np.isnan(f):
            style = dict(line_dash="dotted", line_color=UNKNOWN, legend_label="stability not computed (dotted)")
        elif f:
            style = dict(line_dash="solid", line_color=STABLE, legend_label="stable LCO (solid)")
        else:
            style = dict(line_dash="dashed", line_color=UNSTABLE, legend_label="unstable LCO (dashed)")
        if not legend:
            style.pop("legend_label")
        seen.add(style.get("legend_label"))
        p.line(np.asarray(x[a:b], dtype=float), np.asarray(y[a:b], dtype=float), line_width=2, **style)


def _obs(p, obs, x="V", y="amplitude"):
    if not obs:
        return
    st = np.asarray(obs["stable"], dtype=bool)
    X, Y = np.asarray(obs[x], dtype=float), np.asarray(obs[y], dtype=float)
    p.scatter(X[st], Y[st], size=8, color="black", legend_label="measured, stable (filled)")
    p.scatter(X[~st], Y[~st], size=8, line_color="black", fill_color=None, legend_label="measured, unstable (open)")


def _label(p, x, y, text, color):
    p.add_layout(Label(x=x, y=y, text=text, text_font_size="9pt", text_color=color, x_offset=5, y_offset=5))


def _continuation(out: Output):
    d = out.data
    plots = []
    for diag in d["diagrams"]:
        dof = diag["dof"]
        p = _fig(f"bifurcation diagram: {dof}", "wind speed V (m/s)",
                 unit_label(f"{dof} amplitude, half peak-to-peak", diag["unit"]))
        _curve(p, d["V"], diag["amp"], d["stable"])
        for h in d["hopf"]:
            p.scatter([h["V"]], [0.0], marker="diamond", size=11, color="#2ca02c", legend_label="Hopf point")
            _label(p, h["V"], 0.0, f"Hopf {h['V']:.3f} m/s", "#2ca02c")
        for f in d["folds"]:
            y = special_amp(f, dof)
            p.scatter([f["V"]], [y], marker="square", size=9, color="#9467bd", legend_label="fold")
            _label(p, f["V"], y, f"fold {f['V']:.3f} m/s", "#9467bd")
        for s in d["stability_changes"]:
            if s.get("kind") == "fold":
                continue
            y = special_amp(s, dof)
            p.scatter([s["V"]], [y], marker="triangle", size=10, color="#ff7f0e", legend_label="stability change")
            _label(p, s["V"], y, f"{s.get('kind', 'change')} {s['V']:.3f} m/s", "#ff7f0e")
        _obs(p, diag["observations"])
        p.legend.click_policy = "hide"
        p.add_layout(p.legend[0], "right")  # beside the diagram: nothing hidden under it
        plots.append(p)
    mu = d["multipliers"]
    p = _fig("Floquet multipliers (trivial one left out)", "Re mu (1)", "Im mu (1)", match_aspect=True)
    ok = np.isfinite(mu)
    if ok.any():
        Vs = np.repeat(d["V"][:, None], mu.shape[1], axis=1)
        src = ColumnDataSource({"re": mu.real[ok], "im": mu.imag[ok], "V": Vs[ok]})
        from bokeh.transform import linear_cmap

        p.scatter("re", "im", source=src, size=4, color=linear_cmap("V", "Viridis256", float(Vs[ok].min()),
                                                                  float(Vs[ok].max())), legend_label="multipliers")
        th = np.linspace(0, 2 * math.pi, 361)
        p.line(np.cos(th), np.sin(th), line_dash="dashed", color="black", legend_label="unit circle |mu| = 1")
    plots.append(p)
    p = _fig("largest non-trivial |mu| (> 1: unstable)", "wind speed V (m/s)", "largest |mu| (1)")
    _curve(p, d["V"], d["mu_max"], d["stable"])
    plots.append(p)
    return gridplot(plots, ncols=2, width=760, height=440)


def _convergence(out: Output):
    d = out.data
    H = d["H"]
    p1 = _fig("fold speed", "harmonic order H (1)", "first fold speed (m/s)")
    if d["fold_V"] is not None:
        p1.line(H, d["fold_V"]); p1.scatter(H, d["fold_V"], size=7)  # noqa: E702
    p2 = _fig("convergence of the fold speed", "harmonic order H (1)",
              "|fold speed - fold speed at largest H| (m/s)", y_axis_type="log")
    if d["fold_dV"] is not None:
        dv = np.abs(d["fold_dV"])
        keep = dv > 0
        p2.line(H[keep], dv[keep]); p2.scatter(H[keep], dv[keep], size=7)  # noqa: E702
    p3 = _fig("LCO amplitudes at the given speeds", "harmonic order H (1)", unit_label(f"amplitude of {d['dof']}", d["unit"]))
    for k, v in d["amplitudes"].items():
        p3.line(H, v, legend_label=k); p3.scatter(H, v, size=6, legend_label=k)  # noqa: E702
    return gridplot([p1, p2, p3], ncols=3, width=460, height=380)


def _time_history(out: Output):
    d = out.data
    plots = []
    for dof in d["dofs"] or list(d["x"]):
        p = _fig(f"displacement {dof}", "time t (s)", unit_label(dof, d["units"].get(dof, "")), width=1100, height=260)
        p.line(d["t"], d["x"][dof])
        if plots:
            p.x_range = plots[0].x_range
        plots.append(p)
    return column(plots)


def _pseudo(out: Output):
    d = out.data
    p = _fig("pseudo observations", "wind speed V (m/s)", unit_label(f"amplitude of {d['dof']}", d["unit"]))
    st = d["stable"]
    p.scatter(d["V"][st], d["amplitude"][st], size=9, color=STABLE, legend_label="stable (noisy)")
    p.scatter(d["V"][~st], d["amplitude"][~st], size=9, line_color=UNSTABLE, fill_color=None,
              legend_label="unstable (noisy)")
    if d["V_true"].size == d["V"].size:
        p.scatter(d["V_true"], d["amplitude_true"], marker="x", size=9, color="black", legend_label="noise-free point")
    return p


def _identification(out: Output):
    d = out.data
    b = d["bands"]
    p = _fig("probabilistic bifurcation diagram", "wind speed V (m/s)", unit_label(f"amplitude of {d['dof']}", d["unit"]))
    pp = _fig("probability of a stable LCO", "P(stable) (1)", "", width=260)
    if "amplitude" in b and b["amplitude"].size:
        a = b["amplitude"]
        p.harea(y=a, x1=b["polymorphic_lo"], x2=b["polymorphic_hi"], color="#aec7e8", alpha=0.6,
                legend_label="polymorphic (p-box) 95 % band")
        p.harea(y=a, x1=b["aleatory_lo"], x2=b["aleatory_hi"], color="#1f77b4", alpha=0.5, legend_label="aleatory 95 % band")
        p.line(b["mean"], a, color="black", line_width=2, legend_label="mean")
        pp.line(b["stability_probability"], a, color="black", line_width=2)
        pp.y_range = p.y_range
        pp.yaxis.axis_label = unit_label(f"amplitude of {d['dof']}", d["unit"])
    elif "s" in b and b["s"].size:
        for kind, col, al in (("polymorphic", "#aec7e8", 0.25), ("aleatory", "#1f77b4", 0.35)):
            cV = 0.5 * (b[f"V_{kind}_lo"] + b[f"V_{kind}_hi"])
            cA = 0.5 * (b[f"amp_{kind}_lo"] + b[f"amp_{kind}_hi"])
            p.ellipse(cV, cA, width=b[f"V_{kind}_hi"] - b[f"V_{kind}_lo"], height=b[f"amp_{kind}_hi"] - b[f"amp_{kind}_lo"],
                      color=col, alpha=al, legend_label=f"{kind} 95 % ellipses")
        p.line(b["V_mean"], b["amp_mean"], color="black", line_width=2, legend_label="mean")
        pp.line(b["stability_probability"], b["s"], color="black", line_width=2)
        pp.yaxis.axis_label = "normalised arclength s (1)"
    _obs(p, d["observations"])
    # pair plot
    names, x, w = d["names"], d["samples"], d["weights"]
    pairs = []
    if names and x.shape[0]:
        w = np.full(x.shape[0], 1.0 / x.shape[0]) if w is None or not np.all(np.isfinite(w)) else w / w.sum()
        idx = np.random.default_rng(0).choice(x.shape[0], size=min(2000, x.shape[0]), replace=True, p=w)
        units = d["param_units"]
        truth = d["truth"]
        k = len(names)
        for i in range(k):
            for j in range(k):
                xl = unit_label(names[j], units.get(names[j], ""))
                if i == j:
                    q = _fig(f"posterior of {names[i]}", xl, "density", width=300, height=260)
                    hist, edges = np.histogram(x[:, i], bins=40, weights=w, density=True)
                    q.quad(top=hist, bottom=0, left=edges[:-1], right=edges[1:], fill_color=STABLE, alpha=0.6)
                    if names[i] in truth:
                        q.ray([truth[names[i]]], [0], length=0, angle=math.pi / 2, color="black", line_dash="dashed",
                              legend_label="truth")
                    pairs.append(q)
                elif i > j:
                    q = _fig(f"{names[i]} against {names[j]}", xl, unit_label(names[i], units.get(names[i], "")),
                             width=300, height=260)
                    q.scatter(x[idx, j], x[idx, i], size=3, alpha=0.3, color=STABLE)
                    if names[i] in truth and names[j] in truth:
                        q.scatter([truth[names[j]]], [truth[names[i]]], marker="star", size=16, color="#ffdd00",
                                  line_color="black", legend_label="truth")
                    pairs.append(q)
                else:
                    pairs.append(None)
        pair_grid = gridplot(pairs, ncols=k)
    else:
        pair_grid = Div(text="<p>no posterior samples</p>")
    header, rows = iteration_rows(d)
    table = DataTable(source=ColumnDataSource({f"c{i}": [r[i] for r in rows] for i in range(len(header))}),
                      columns=[TableColumn(field=f"c{i}", title=h) for i, h in enumerate(header)],
                      width=1200, height=40 + 28 * max(1, len(rows)), index_position=None)
    caption = Div(text="<b>iterations</b> (accuracy: fraction; surrogate std, sigma_p: m/s)")
    return column(row(p, pp), pair_grid, caption, table)


def _boundary(out: Output):
    d = out.data
    cols, param = d["columns"], d["param"]
    p = _fig(f"two-parameter {d['kind']} curve", unit_label(param, d["param_unit"]), "wind speed V (m/s)")
    if param in cols and "V" in cols:
        p.line(cols[param], cols["V"], line_width=2, color=STABLE, legend_label=f"{d['kind']} curve")
    for sp in d["special_points"]:
        if param in sp and "V" in sp:
            p.scatter([sp[param]], [sp["V"]], marker="diamond", size=11, color="#ff7f0e",
                      legend_label="special point (Bautin, cusp ...)")
            _label(p, sp[param], sp["V"], f"{sp.get('kind', '')} V = {sp['V']:.3f} m/s", "#ff7f0e")
    return p


def _flutter(out: Output):
    from bokeh.palettes import Category10_10

    d = out.data
    pg = _fig("V-g: damping ratio of each mode", "wind speed V (m/s)", "damping ratio zeta (1; negative: unstable)")
    pf = _fig("V-f: frequency of each mode", "wind speed V (m/s)", "damped frequency (Hz)")
    for k, m in enumerate(d["modes"], start=1):
        c = Category10_10[(k - 1) % 10]
        pg.line(d["V"], m["damping_ratio"], color=c, line_width=2, legend_label=f"mode {k}")
        pf.line(d["V"], m["frequency_hz"], color=c, line_width=2, legend_label=f"mode {k}")
    for c in d["flutter"]:
        kind = "flutter onset" if c.get("direction", 1) > 0 else "restabilisation"
        pg.scatter([c["V"]], [0.0], marker="diamond", size=11, color="#2ca02c", legend_label=kind)
        _label(pg, c["V"], 0.0, f"{kind} {c['V']:.3f} m/s", "#2ca02c")
    for c in d["divergence"]:
        pg.scatter([c["V"]], [0.0], marker="square", size=9, color="#9467bd", legend_label="divergence")
        _label(pg, c["V"], 0.0, f"divergence {c['V']:.3f} m/s", "#9467bd")
    return row(pg, pf)


def _selection(out: Output):
    d = out.data
    cols = d["columns"]
    names = [str(c) for c in cols.get("candidate", [])]
    p1 = figure(x_range=names, title="evidence (higher is better)", x_axis_label="candidate nonlinear form",
                y_axis_label="log evidence ln Z (1)", width=_W, height=_H)
    p1.vbar(x=names, top=np.nan_to_num(np.asarray(cols.get("log_evidence", [np.nan] * len(names)), dtype=float)),
            width=0.7, color=STABLE)
    p2 = figure(x_range=names, title="quality of the identification", x_axis_label="candidate nonlinear form",
                y_axis_label="quality (%; lower is better)", width=_W, height=_H)
    p2.vbar(x=names, top=np.nan_to_num(100 * np.asarray(cols.get("quality", [np.nan] * len(names)), dtype=float)),
            width=0.7, color="#ff7f0e")
    return row(p1, p2)


def _onset(out: Output):

    d = out.data
    cols, summ = d["columns"], d["summary"]
    p = _fig("onset speeds", "wind speed V (m/s)", "cumulative probability (1)")
    V = cols.get("V")
    if V is not None and "cdf_onset_lower" in cols and "cdf_onset_upper" in cols:
        p.varea(x=V, y1=cols["cdf_onset_lower"], y2=cols["cdf_onset_upper"], color="#aec7e8", alpha=0.7,
                legend_label="LCO onset: p-box of the CDF")
    if V is not None and "cdf_onset" in cols:
        p.line(V, cols["cdf_onset"], color=STABLE, line_width=2,
               legend_label=f"LCO onset speed CDF ({stat_text(summ, 'onset_speed')})")
    if V is not None and "cdf_flutter" in cols:
        p.line(V, cols["cdf_flutter"], color=UNSTABLE, line_width=2, line_dash="dashed",
               legend_label=f"flutter speed CDF ({stat_text(summ, 'flutter_speed')})")
    p.legend.location = "bottom_right"
    return p


_BUILD = {"onset": _onset, "flutter": _flutter, "selection": _selection, "continuation": _continuation, "convergence": _convergence, "time_history": _time_history,
          "pseudo": _pseudo, "identification": _identification, "boundary": _boundary}


def build_layout(out: Output):
    """The Bokeh layout of ``out`` with its title."""
    _load_bokeh()
    return column(Div(text=f"<h3>{_html.escape(out.title)}</h3>"), _BUILD[out.kind](out))


_SERVER_SCRIPT = re.compile(r'<script\s+src="static/extensions/[^"]*"[^>]*>\s*</script>\s*')


def render_html(out: Output, path=None) -> Path:
    """Write the standalone HTML of ``out`` (default ``out.stem.html``); all JavaScript inline."""
    path = Path(path) if path is not None else out.stem.with_suffix(".html")
    _load_bokeh()
    text = file_html(build_layout(out), resources=INLINE, title=out.title)
    # In a process that has imported Panel (the app's export), Bokeh's bundle also names Panel's module shim
    # by a server-relative src; a plain Bokeh figure does not need it, and the file must work offline.
    text = _SERVER_SCRIPT.sub("", text)
    path.write_text(text, encoding="utf-8")
    return path
