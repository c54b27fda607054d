"""The iterations viewer: one identification's records, one iteration at a time (see :mod:`flutterlab.ui.identify`)."""

from __future__ import annotations

import numpy as np
import param

from .. import _escape as _esc
from .records import arclength_columns, iteration_columns, records_table

__all__ = ["IterationViewer"]

_NEW, _HELD, _VAL = "#d62728", "#1f77b4", "#7f7f7f"
# P(stable) from 0 (red, unstable) to 1 (green, stable): ColorBrewer RdYlGn, low to high
_P_STABLE_PALETTE = ("#a50026", "#d73027", "#f46d43", "#fdae61", "#fee08b", "#ffffbf", "#d9ef8b", "#a6d96a",
                     "#66bd63", "#1a9850", "#006837")
_UNITS = {"h": "m", "alpha": "rad", "tip_deflection": "m"}


def _hist(x, w, lo, hi, bins=30):
    if len(x) == 0 or not (hi > lo):
        return {"left": [], "right": [], "top": []}
    h, e = np.histogram(x, bins=bins, range=(lo, hi), weights=w, density=True)
    return {"left": e[:-1].tolist(), "right": e[1:].tolist(), "top": h.tolist()}


def _support(x, w, lo, hi):
    """Histogram range: the 0.1-99.9 % weighted quantiles widened by 10 %, inside the box."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return float(lo), float(hi)
    w = np.full(x.size, 1.0 / x.size) if w is None else np.asarray(w, dtype=float) / np.sum(w)
    o = np.argsort(x)
    c = np.cumsum(w[o])
    a, b = x[o][np.searchsorted(c, 0.001)], x[o][min(np.searchsorted(c, 0.999), x.size - 1)]
    pad = 0.1 * (b - a) if b > a else 0.05 * (hi - lo)
    return float(max(lo, a - pad)), float(min(hi, b + pad))


class IterationViewer(param.Parameterized):
    """Step through the iterations of an identification (see :mod:`flutterlab.ui.identify`)."""

    index = param.Integer(default=0, bounds=(0, None), doc="iteration shown (0-based into records)")
    observations = param.Parameter(default=None, doc="Observations drawn on the diagram")
    x_param = param.Selector(default=None, objects=[], doc="parameter on the horizontal axis")
    y_param = param.Selector(default=None, objects=[], doc="parameter on the vertical axis")
    n_scatter = param.Integer(default=1500, bounds=(10, 20000), doc="posterior draws shown")
    n_records = param.Integer(default=0, doc="number of records (read only)")
    diagram = param.Selector(default="amplitude", objects=["amplitude", "arclength"],
                             doc="kind of bifurcation diagram drawn (read only): bands over the amplitude grid, "
                                 "or curves and ellipses along the arclength")

    def __init__(self, records=None, observations=None, **params):
        super().__init__(**params)
        self.records: list = []
        self.units = dict(_UNITS)  # DoF -> unit of its amplitude (IdentifyViewer adds the model's)
        self._layout = None
        self._build_figures()
        self.observations = observations
        if records:
            self.set_records(records)

    # ---------------------------------------------------------------- records
    def set_records(self, records, observations=None, follow: bool = True):
        """Replace the records (e.g. the ones of a finished identification)."""
        self.records = list(records)
        if observations is not None:
            self.observations = observations
        elif self.records and getattr(self.records[0], "observations", None) is not None:
            self.observations = self.records[0].observations
        self._update_names()
        self.n_records = len(self.records)
        self.param.index.bounds = (0, max(len(self.records) - 1, 0))
        new_index = len(self.records) - 1 if follow else min(self.index, max(len(self.records) - 1, 0))
        if new_index == self.index:
            self._draw()
        else:
            self.index = max(new_index, 0)

    def preview(self, names, prior: dict):
        """Before any iteration: draw the prior box that the first iteration will train in."""
        if self.records or len(names) < 1:
            return
        names = list(names)
        x, y = names[0], names[1] if len(names) > 1 else None
        lx, hx = prior.get(x, (0.0, 1.0))
        ly, hy = prior.get(y, (-0.5, 0.5)) if y else (-0.5, 0.5)
        box = {"left": [float(lx)], "right": [float(hx)], "bottom": [float(ly)], "top": [float(hy)]}
        self.src["box0"].data = dict(box)
        self.src["box"].data = dict(box)
        self.fig_box.xaxis.axis_label = x
        self.fig_box.yaxis.axis_label = y or ""
        self.fig_box.title.text = "Prior box of iteration 1 (no runs yet)"
        self._preview_names = names
        self._draw_truth(None, names)
        self._sync_legends()

    def append(self, record, follow: bool = True):
        self.set_records(self.records + [record], follow=follow)

    def clear(self):
        self.records = []
        self.n_records = 0
        self.index = 0
        self._draw()

    def _update_names(self):
        names = list(self.records[0].names) if self.records else []
        if list(self.param.x_param.objects) != names:
            self.param.x_param.objects = names
            self.param.y_param.objects = names
            self._quiet = True
            try:
                self.param.update(x_param=names[0] if names else None,
                                  y_param=names[1] if len(names) > 1 else (names[0] if names else None))
            finally:
                self._quiet = False

    @property
    def record(self):
        if 0 <= self.index < len(self.records):
            return self.records[self.index]
        return None

    def next(self):
        if self.index < len(self.records) - 1:
            self.index += 1

    def previous(self):
        if self.index > 0:
            self.index -= 1

    # ---------------------------------------------------------------- figures
    def _build_figures(self):
        from bokeh.models import AdaptiveTicker, ColorBar, ColumnDataSource as S, HoverTool, LinearColorMapper, SaveTool, Span
        from bokeh.plotting import figure

        tools = "pan,wheel_zoom,box_zoom,reset"
        self.src = {
            "box0": S(data={"left": [], "right": [], "bottom": [], "top": []}),
            "box": S(data={"left": [], "right": [], "bottom": [], "top": []}),
            "train_new": S(data={"x": [], "y": []}),
            "train_held": S(data={"x": [], "y": []}),
            "validation": S(data={"x": [], "y": []}),
            "post": S(data={"x": [], "y": []}),
            "mean": S(data={"x": [], "y": []}),
            "hx": S(data={"left": [], "right": [], "top": []}),
            "hy": S(data={"left": [], "right": [], "top": []}),
            "conv": S(data={"iteration": [], "sigma_p": [], "surrogate_std": [], "accuracy": [], "current": []}),
            "bands": S(data={"amplitude": [], "mean": [], "aleatory_lo": [], "aleatory_hi": [], "polymorphic_lo": [],
                             "polymorphic_hi": [], "stability_probability": []}),
            "obs": S(data={"V": [], "amplitude": [], "stability": [], "inside": [], "color": [], "fill": []}),
            # arclength records (bands along s): the mean curve split by stability, the ellipses, P(stable) of s
            "arc_mean_stable": S(data={"xs": [], "ys": []}),
            "arc_mean_unstable": S(data={"xs": [], "ys": []}),
            "arc_ellipses": S(data={"xs": [], "ys": [], "s": [], "V": [], "amp": [], "V_half": [], "amp_half": [],
                                    "p_stable": []}),
            "arc_aleatory": S(data={"xs": [], "ys": []}),
            "stab": S(data={"x": [], "p": []}),
            "truth": S(data={"x": [], "y": []}),
        }
        for k, v in self.src.items():
            v.name = f"it_{k}"
        s = self.src
        bf = figure(width=380, height=360, tools=tools, title="Prior box and training runs", name="prior_box")
        bf.add_tools(SaveTool(filename="prior_box"))
        bf.quad(left="left", right="right", bottom="bottom", top="top", source=s["box0"], fill_alpha=0.0,
                line_color="#999999", line_dash="dotted", legend_label="initial prior")
        bf.quad(left="left", right="right", bottom="bottom", top="top", source=s["box"], fill_alpha=0.08,
                fill_color="#1f77b4", line_color="#1f77b4", line_width=2, legend_label="prior box")
        bf.scatter("x", "y", source=s["train_held"], size=7, fill_color="white", line_color=_HELD, line_width=1.5,
                   legend_label="held training")
        bf.scatter("x", "y", source=s["train_new"], size=6, color=_NEW, legend_label="new training")
        bf.scatter("x", "y", source=s["validation"], marker="x", size=7, color=_VAL, legend_label="validation")
        bf.scatter("x", "y", source=s["truth"], marker="star", size=13, fill_color="#ffd92f", line_color="black")
        bf.legend.label_text_font_size = "9px"
        bf.legend.orientation = "horizontal"
        bf.legend.glyph_width = 12
        bf.legend.label_standoff = 2
        bf.legend.spacing = 4
        bf.legend.padding = 2
        bf.add_layout(bf.legend[0], "below")  # outside the frame: never over the runs
        self.fig_box = bf

        pf = figure(width=360, height=330, tools=tools, title="Posterior", name="posterior")
        pf.add_tools(SaveTool(filename="posterior"))
        pf.scatter("x", "y", source=s["post"], size=3, alpha=0.35, color="#2c7fb8")
        pf.scatter("x", "y", source=s["mean"], marker="cross", size=16, line_width=3, color="#d62728")
        pf.scatter("x", "y", source=s["truth"], marker="star", size=15, fill_color="#ffd92f", line_color="black",
                   legend_label="truth (pseudo data)")
        pf.legend.label_text_font_size = "9px"
        pf.legend.background_fill_alpha = 0.0
        pf.legend.border_line_alpha = 0.0
        pf.add_layout(pf.legend[0], "below")  # outside the frame
        pf.legend.visible = False  # shown with a truth
        self.fig_post = pf
        hx = figure(width=360, height=160, tools=tools, title="marginal", x_range=pf.x_range, name="hist_x")
        hx.quad(left="left", right="right", bottom=0, top="top", source=s["hx"], fill_color="#2c7fb8", line_color="white")
        # not pf.y_range: BokehJS would take that shared range's bounds over every plot in the dimension of
        # the plot updating it, so the histogram's zero baseline would stretch the posterior's y axis to 0
        hy = figure(width=360, height=160, tools=tools, title="marginal", name="hist_y")
        hy.quad(left="left", right="right", bottom=0, top="top", source=s["hy"], fill_color="#2c7fb8", line_color="white")
        self.fig_hx, self.fig_hy = hx, hy

        cf = figure(width=360, height=250, tools=tools, title="Surrogate std and sigma_p^n", x_axis_label="iteration",
                    y_axis_label="m/s", name="convergence")
        cf.add_tools(SaveTool(filename="convergence"))
        cf.line("iteration", "surrogate_std", source=s["conv"], line_width=2, color="#d62728", legend_label="surrogate std")
        cf.scatter("iteration", "surrogate_std", source=s["conv"], size=7, color="#d62728")
        cf.line("iteration", "sigma_p", source=s["conv"], line_width=2, color="#1f77b4", line_dash="dashed",
                legend_label="sigma_p^n")
        cf.scatter("iteration", "sigma_p", source=s["conv"], size=7, color="#1f77b4")
        self.conv_span = Span(location=1, dimension="height", line_color="#999999", line_width=8, line_alpha=0.25)
        cf.add_layout(self.conv_span)
        cf.legend.label_text_font_size = "9px"
        cf.legend.orientation = "horizontal"
        cf.add_layout(cf.legend[0], "below")  # outside the frame
        for f in (cf,):
            f.xaxis.ticker = AdaptiveTicker(min_interval=1, num_minor_ticks=0)  # iterations are integers
        af = figure(width=360, height=200, tools=tools, title="Surrogate accuracy (1 - RRMS)", x_axis_label="iteration",
                    x_range=cf.x_range, name="accuracy")
        af.line("iteration", "accuracy", source=s["conv"], line_width=2, color="#2ca02c")
        af.scatter("iteration", "accuracy", source=s["conv"], size=7, color="#2ca02c")
        af.xaxis.ticker = AdaptiveTicker(min_interval=1, num_minor_ticks=0)
        self.acc_span = Span(location=1, dimension="height", line_color="#999999", line_width=8, line_alpha=0.25)
        af.add_layout(self.acc_span)
        self.fig_conv, self.fig_acc = cf, af

        df = figure(width=520, height=360, tools=tools, title="Probabilistic bifurcation diagram", x_axis_label="V (m/s)",
                    y_axis_label="amplitude", name="pbd")
        df.add_tools(SaveTool(filename="probabilistic_bifurcation"))
        # amplitude records: bands over the amplitude grid
        amp_r = [df.harea(x1="polymorphic_lo", x2="polymorphic_hi", y="amplitude", source=s["bands"],
                          fill_color="#9ecae1", fill_alpha=0.45, legend_label="polymorphic 95 %"),
                 df.harea(x1="aleatory_lo", x2="aleatory_hi", y="amplitude", source=s["bands"], fill_color="#3182bd",
                          fill_alpha=0.45, legend_label="aleatory 95 %"),
                 df.line("mean", "amplitude", source=s["bands"], line_width=2, color="black", legend_label="mean")]
        # arclength records: envelope ellipses coloured by P(stable), aleatory ellipses, mean curve by stability
        cmap = LinearColorMapper(palette=_P_STABLE_PALETTE, low=0.0, high=1.0, nan_color="#bdbdbd")
        r_ell = df.patches("xs", "ys", source=s["arc_ellipses"], fill_color={"field": "p_stable", "transform": cmap},
                           fill_alpha=0.3, line_color={"field": "p_stable", "transform": cmap}, line_alpha=0.9,
                           line_width=1, legend_label="p-box ellipses (fill: P(stable))", name="pbd_ellipses")
        arc_r = [r_ell,
                 df.patches("xs", "ys", source=s["arc_aleatory"], fill_alpha=0.0, line_color="#08519c", line_width=1,
                            line_dash="dotted", legend_label="aleatory 95 % ellipses", name="pbd_aleatory"),
                 df.multi_line("xs", "ys", source=s["arc_mean_stable"], line_width=2.5, color="black",
                               legend_label="mean, stable", name="pbd_mean_stable"),
                 df.multi_line("xs", "ys", source=s["arc_mean_unstable"], line_width=2.5, color="black",
                               line_dash="dashed", legend_label="mean, unstable", name="pbd_mean_unstable")]
        df.add_tools(HoverTool(renderers=[r_ell], tooltips=[("s", "@s{0.000}"), ("V", "@V{0.0} +- @V_half{0.0} m/s"),
                                                            ("amplitude", "@amp{0.0000} +- @amp_half{0.0000}"),
                                                            ("P(stable)", "@p_stable{0.00}")]))
        r_obs = df.scatter("V", "amplitude", source=s["obs"], size=9, line_color="color", fill_color="fill",
                           line_width=2, legend_field="stability")
        df.add_tools(HoverTool(renderers=[r_obs], tooltips=[("V", "@V m/s"), ("amplitude", "@amplitude"),
                                                            ("", "@stability"), ("in band", "@inside")]))
        df.legend.label_text_font_size = "9px"
        df.legend.background_fill_alpha = 0.0
        df.legend.click_policy = "hide"
        df.add_layout(df.legend[0], "right")  # outside the data
        self._colorbar = ColorBar(color_mapper=cmap, title="P(stable)", width=10, title_text_font_size="9px",
                                  major_label_text_font_size="9px", visible=False)
        df.add_layout(self._colorbar, "right")
        items = list(df.legend[0].items)
        self._legend_items = {
            "amplitude": [it for it in items if not any(r in arc_r for r in it.renderers)],
            "arclength": [it for it in items if not any(r in amp_r for r in it.renderers)],
        }
        self._mode_renderers = {"amplitude": amp_r, "arclength": arc_r}
        self.fig_pbd = df
        sf = figure(width=520, height=200, tools=tools, title="Stability likelihood P(stable)", x_axis_label="amplitude",
                    y_axis_label="P", y_range=(-0.05, 1.05), name="stability_likelihood")
        sf.line("x", "p", source=s["stab"], line_width=2, color="#2ca02c")
        self.fig_stab = sf
        self._set_mode("amplitude")

    def _set_mode(self, mode: str):
        """Show the glyphs of amplitude records or of arclength records on the diagram."""
        self.diagram = mode
        for m, rs in self._mode_renderers.items():
            for r in rs:
                r.visible = m == mode
        leg = self.fig_pbd.legend[0]
        leg.items = list(self._legend_items[mode])
        # a branch from a subcritical Hopf point leaves the lower left of the axes empty
        leg.location = "bottom_left" if mode == "arclength" else "top_left"
        self._colorbar.visible = mode == "arclength"

    def figures(self) -> dict:
        return {"prior_box": self.fig_box, "posterior": self.fig_post, "hist_x": self.fig_hx, "hist_y": self.fig_hy,
                "convergence": self.fig_conv, "accuracy": self.fig_acc, "pbd": self.fig_pbd,
                "stability_likelihood": self.fig_stab}

    def _set_run_counts(self, n_new, n_held, n_val):
        """The run counts in the prior box's legend: new + held training runs, validation runs."""
        from bokeh.core.property.vectorization import value

        names = {"held training": n_held, "new training": n_new, "validation": n_val}
        for item in self.fig_box.legend[0].items:
            lab = item.label.value if hasattr(item.label, "value") else (item.label or {}).get("value", "")
            base = str(lab).split(" (")[0]
            if base in names:
                item.label = value(f"{base} ({names[base]})")

    def _sync_legends(self):
        from ..plots import sync_legend

        for f in self.figures().values():  # an entry shows only with data
            sync_legend(f)

    @param.depends("index", "x_param", "y_param", watch=True)
    def _draw(self):
        self._draw_figures()
        self._sync_legends()

    def _draw_figures(self):
        if getattr(self, "_quiet", False):
            return
        s = self.src
        rec = self.record
        empty4 = {"left": [], "right": [], "bottom": [], "top": []}
        if rec is None:
            for k in ("box0", "box"):
                s[k].data = dict(empty4)
            for k in ("train_new", "train_held", "validation", "post", "mean"):
                s[k].data = {"x": [], "y": []}
            for k in ("hx", "hy"):
                s[k].data = {"left": [], "right": [], "top": []}
            s["conv"].data = iteration_columns([], -1)
            self._draw_bands(None)
            self._draw_observations(None)
            self._draw_truth(None)
            self._draw_table()
            return
        names = list(rec.names)
        jx = names.index(self.x_param) if self.x_param in names else 0
        jy = names.index(self.y_param) if self.y_param in names else min(1, len(names) - 1)
        one_d = len(names) == 1
        first = self.records[0]

        def box(r):
            # every mode box of the iteration (one box when the posterior had one mode)
            bx = list(getattr(r, "boxes", None) or [(r.prior_lower, r.prior_upper)])
            if one_d:
                return {"left": [float(b[0][0]) for b in bx], "right": [float(b[1][0]) for b in bx],
                        "bottom": [-0.5] * len(bx), "top": [0.5] * len(bx)}
            return {"left": [float(b[0][jx]) for b in bx], "right": [float(b[1][jx]) for b in bx],
                    "bottom": [float(b[0][jy]) for b in bx], "top": [float(b[1][jy]) for b in bx]}

        s["box0"].data = box(first)
        s["box"].data = box(rec)

        def xy(X):
            X = np.asarray(X, dtype=float).reshape(-1, len(names))
            return {"x": X[:, jx].tolist(), "y": (np.zeros(len(X)) if one_d else X[:, jy]).tolist()}

        new = np.asarray(rec.is_new, dtype=bool)
        s["train_new"].data = xy(rec.theta_train[new])
        s["train_held"].data = xy(rec.theta_train[~new])
        s["validation"].data = xy(rec.theta_validation)
        # the reported posterior: both mirror images of a sign symmetry, widened when not converged
        post = getattr(rec, "reported_posterior", rec.posterior)
        draws = post.resample(min(self.n_scatter, max(len(post.samples), 1)), np.random.default_rng(0))
        s["post"].data = xy(draws)
        modes = getattr(rec, "modes", None) or []
        if len(modes) > 1:  # a mark at every mode's mean
            s["mean"].data = xy(np.array([[m["mean"][n] for n in names] for m in modes]))
        else:
            s["mean"].data = xy(np.asarray(post.mean())[None, :])
        w = post.weights
        lo, hi = np.min(post.samples, axis=0), np.max(post.samples, axis=0)
        lo, hi = np.minimum(lo, rec.prior_lower), np.maximum(hi, rec.prior_upper)
        s["hx"].data = _hist(post.samples[:, jx], w, *_support(post.samples[:, jx], w, lo[jx], hi[jx]))
        s["hy"].data = _hist(post.samples[:, jy], w, *_support(post.samples[:, jy], w, lo[jy], hi[jy]))
        xn, yn = names[jx], names[jy]
        for f in (self.fig_box, self.fig_post):
            f.xaxis.axis_label = xn
            f.yaxis.axis_label = "" if one_d else yn
        self.fig_hx.title.text = f"{xn}: {rec.mean[jx]:.5g} +- {rec.std[jx]:.3g} (COV {100 * rec.cov[jx]:.1f} %)"
        self.fig_hy.title.text = f"{yn}: {rec.mean[jy]:.5g} +- {rec.std[jy]:.3g} (COV {100 * rec.cov[jy]:.1f} %)"
        n_val = int(np.asarray(rec.theta_validation).reshape(-1, len(names)).shape[0])
        self.fig_box.title.text = f"Iteration {rec.index}: prior box and runs"
        self._set_run_counts(int(new.sum()), int((~new).sum()), n_val)
        self.fig_post.title.text = f"Iteration {rec.index}: posterior (sigma_p^n = {rec.sigma_p:.3g} m/s)"
        s["conv"].data = iteration_columns(self.records, self.index)
        self.conv_span.location = int(rec.index)
        self.acc_span.location = int(rec.index)
        self._draw_bands(rec)
        self._draw_observations(rec)
        self._draw_truth(rec)
        if self.diagram == "arclength":
            self.fig_pbd.title.text = (f"Iteration {rec.index}: bifurcation diagram, {100 * rec.fraction_in_band:.0f} % "
                                       "of the data in the p-box ellipses")
        else:
            self.fig_pbd.title.text = (f"Iteration {rec.index}: probabilistic bifurcation diagram, "
                                       f"{100 * rec.fraction_in_band:.0f} % of the data in the 95 % p-box")
        self._draw_table()

    _ARC_SOURCES = ("arc_mean_stable", "arc_mean_unstable", "arc_ellipses", "arc_aleatory")

    def _draw_bands(self, rec):
        """The diagram of ``rec``: amplitude bands, or curves and ellipses of an arclength record."""
        s = self.src
        b = getattr(rec, "bands", None) or {}
        arcl = "s" in b and "V_mean" in b
        new = {k: {c: [] for c in s[k].data} for k in self._ARC_SOURCES + ("stab", "bands")}
        if rec is not None:
            self._set_mode("arclength" if arcl else "amplitude")
        if rec is not None and arcl:
            cols = arclength_columns(b)
            new.update({"arc_mean_stable": cols["mean_stable"], "arc_mean_unstable": cols["mean_unstable"],
                        "arc_ellipses": cols["ellipses"], "arc_aleatory": cols["aleatory"], "stab": cols["stability"]})
            self.fig_stab.xaxis.axis_label = "normalised arclength s (0: Hopf point)"
            self.fig_stab.title.text = "Stability likelihood P(stable) along the branch"
        elif rec is not None:
            new["bands"] = {k: np.asarray(b[k], dtype=float).tolist() for k in s["bands"].data}
            new["stab"] = {"x": new["bands"]["amplitude"], "p": new["bands"]["stability_probability"]}
            self.fig_stab.title.text = "Stability likelihood P(stable)"
        for k, d in new.items():  # one update per source and step
            s[k].data = d

    def _draw_truth(self, rec, names=None):
        """The parameters the pseudo observations were made with (``observations.meta["truth"]``), if known,
        on the prior box and the posterior."""
        obs = self.observations if self.observations is not None else getattr(rec, "observations", None)
        truth = (getattr(obs, "meta", None) or {}).get("truth") or {}
        if names is None:
            names = list(rec.names) if rec is not None else list(getattr(self, "_preview_names", []))
        xn = self.x_param if self.x_param in names else (names[0] if names else None)
        yn = self.y_param if self.y_param in names else (names[min(1, len(names) - 1)] if names else None)
        if xn in truth and (yn in truth or len(names) == 1):
            self.src["truth"].data = {"x": [float(truth[xn])], "y": [float(truth[yn]) if len(names) > 1 else 0.0]}
        else:
            self.src["truth"].data = {"x": [], "y": []}
        self.fig_post.legend.visible = bool(self.src["truth"].data["x"])

    @param.depends("observations", watch=True)
    def _observations_changed(self):
        if self.record is None:
            self._draw_observations(None)
            self._draw_truth(None)
            self._sync_legends()

    def _draw_observations(self, rec):
        s = self.src
        obs = self.observations if self.observations is not None else getattr(rec, "observations", None)
        if obs is None:
            s["obs"].data = {k: [] for k in s["obs"].data}
            return
        n = len(obs.V)
        inside = np.zeros(n, dtype=bool)
        if rec is not None and rec.in_band is not None and len(rec.in_band) == n:
            inside = np.asarray(rec.in_band, dtype=bool)
        stab = ["stable" if bool(x) else "unstable" for x in obs.stable]
        s["obs"].data = {"V": np.asarray(obs.V, float).tolist(), "amplitude": np.asarray(obs.amplitude, float).tolist(),
                         "stability": [f"{w} (data)" for w in stab],
                         "inside": ["yes" if x else "no" for x in inside] if rec is not None else ["n/a"] * n,
                         "color": ["#2ca02c" if w == "stable" else "#d62728" for w in stab],
                         "fill": ["#2ca02c" if w == "stable" else "white" for w in stab]}
        unit = self.units.get(getattr(obs, "dof", ""), "")
        self.fig_pbd.yaxis.axis_label = f"{obs.dof} amplitude" + (f" ({unit})" if unit else "")
        if self.diagram == "amplitude":
            self.fig_stab.xaxis.axis_label = self.fig_pbd.yaxis.axis_label

    def _draw_table(self):
        if self._layout is None:
            return
        table = records_table(self.records)
        self._table.param.update(value=table, titles=_esc.titles(table.columns))  # titles render as HTML
        self._table.visible = bool(self.records)
        self._info.object = self._info_text()

    def _info_text(self) -> str:
        rec = self.record
        if rec is None:
            return "_no iterations yet_"
        params = "; ".join(f"{_esc.markdown_text(n)} = {rec.mean[j]:.5g} +- {rec.std[j]:.3g}"
                           for j, n in enumerate(rec.names))
        lz = "n/a" if rec.log_evidence is None else f"{rec.log_evidence:.3f}"
        new = np.asarray(rec.is_new, dtype=bool)
        n_val = int(np.asarray(rec.theta_validation).reshape(-1, max(len(rec.names), 1)).shape[0])
        return (f"**Iteration {rec.index} of {len(self.records)}**{' (last)' if rec.last else ''}: {rec.message}.  "
                f"Runs: {len(new)} training ({int(new.sum())} new, {rec.runs_held} held from earlier iterations) "
                f"and {n_val} validation (they check the surrogate's accuracy); {rec.runs_new} runs drawn in this "
                f"iteration ({int(new.sum())} training + {n_val} validation): {rec.runs_made} computed, "
                f"{rec.runs_reused} from the store; "
                f"accuracy {100 * (1 - rec.rrms):.2f} %, surrogate std {rec.surrogate_std:.4g} m/s, "
                f"sigma_p^n {rec.sigma_p:.4g} m/s.  {params}.  log evidence {lz}.  Surrogate on the "
                f"{'normalised arclength' if self.diagram == 'arclength' else 'amplitude grid'}.")

    # ---------------------------------------------------------------- widgets
    def __panel__(self):
        import panel as pn

        if self._layout is not None:
            return self._layout
        from ..stepper import iteration_stepper

        stepper = iteration_stepper(self)
        table = records_table(self.records)
        self._table = pn.widgets.Tabulator(table, disabled=True, show_index=False, titles=_esc.titles(table.columns),
                                           sizing_mode="stretch_width", height=200, css_classes=["it-table"],
                                           layout="fit_data_table")  # scrolls sideways inside the pane
        self._info = pn.pane.Markdown(self._info_text(), sizing_mode="stretch_width", css_classes=["it-info"],
                                      styles={"font-size": "12px"})
        from ..plots import placeholder

        for f in self.figures().values():
            f.toolbar.autohide = True  # toolbars show on hover: they never overflow a pane
        s = self.src
        wait = "appears with the first iteration"
        P = lambda fig, keys, text=wait: placeholder(fig, [s[k] for k in keys], text)  # noqa: E731
        pbd = ("bands", "obs", "arc_ellipses", "arc_mean_stable", "arc_mean_unstable")
        self._layout = pn.Column(
            pn.Row(stepper,
                   pn.widgets.Select.from_param(self.param.x_param, label="x", width=90),
                   pn.widgets.Select.from_param(self.param.y_param, label="y", width=90)),
            self._info,
            pn.FlexBox(P(self.fig_box, ["box"], "the prior box appears when observations and a prior are set"),
                       P(self.fig_post, ["post"]), pn.Column(P(self.fig_hx, ["hx"]), P(self.fig_hy, ["hy"])),
                       P(self.fig_pbd, pbd, "the observations and the bands appear here"),
                       pn.Column(P(self.fig_conv, ["conv"]), P(self.fig_acc, ["conv"])),
                       P(self.fig_stab, ["stab"]), sizing_mode="stretch_width"),
            pn.pane.Markdown("#### All iterations (thesis Table 5.2)"),
            self._table,
            sizing_mode="stretch_width",
        )
        self._draw_table()
        return self._layout

    def close(self):
        pass
