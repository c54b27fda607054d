"""Identification viewers: set up and run SDB / IDB / PIDB, step through its iterations, rank models.

* :class:`IterationViewer` shows a list of :class:`flutterlab.identify.IterationRecord` one
  iteration at a time (``index``; previous / next / slider / play): the prior box with the
  training runs (new and held), the posterior scatter with marginal histograms, surrogate
  accuracy and std against sigma_p^n over the iterations, the probabilistic bifurcation diagram
  (mean, aleatory and polymorphic 95 % bands) with the observations, the stability likelihood,
  and a table of all iterations (the columns of thesis Table 5.2).  It never recomputes: every
  plot is drawn from the records.
* :class:`IdentifyViewer` loads observations (the Bristol rig file as it is when present, or an
  uploaded CSV in the documented format or with a column mapping), takes the model, DoF,
  parameters, prior box, sigma_p, scheme and sampler, runs the identification in the session's
  worker thread with progress and Stop, and feeds its records to an :class:`IterationViewer` as
  they arrive.
* :class:`SelectionViewer` ranks candidate nonlinearities by evidence and quality.
"""

from __future__ import annotations

import html
import io
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import param

from .. import FlutterlabError, get_model, list_presets
from ._worker import Dispatcher, Job, Worker, current_document
from .explorer import rig_data_path

__all__ = ["IterationViewer", "IdentifyViewer", "SelectionViewer", "MAX_DATA_BYTES", "records_table",
           "BUDGETS", "iteration_columns"]

MAX_DATA_BYTES = 1024 * 1024  # an observation file has tens of rows; 1 MB is generous

# settings of Identification for the "budget" choice: "demo" runs in seconds (teaching, tests),
# "thesis" uses the engine's defaults (Table 5.1).
BUDGETS = {
    "demo": dict(n_increment=6, n_validation=4, max_train=12, n_iterations=2, max_iterations=3, n_samples=300,
                 n_band_samples=200, n_grid=20, max_points=80),
    "standard": dict(n_increment=10, n_validation=10, max_train=60, n_iterations=3, max_iterations=4,
                     n_samples=600, n_band_samples=500),
    "thesis": {},
}

_NEW, _HELD, _VAL = "#d62728", "#1f77b4", "#7f7f7f"


# ------------------------------------------------------------------------- pure data
def iteration_columns(records, index: int) -> dict:
    """Summary columns over iterations (for the convergence plot); ``current`` marks ``index``."""
    it = [int(r.index) for r in records]
    return {
        "iteration": it,
        "sigma_p": [float(r.sigma_p) for r in records],
        "surrogate_std": [float(r.surrogate_std) for r in records],
        "accuracy": [float(1.0 - r.rrms) for r in records],
        "current": [k == index for k in range(len(records))],
    }


def records_table(records):
    """A pandas DataFrame of all iterations with the columns of thesis Table 5.2."""
    import pandas as pd

    rows = []
    for r in records:
        row = {"iteration": int(r.index), "f runs": int(r.runs_new), "held": int(r.runs_held),
               "made": int(r.runs_made), "accuracy %": round(100 * (1 - r.rrms), 2),
               "f^ std (m/s)": round(float(r.surrogate_std), 4), "sigma_p^n (m/s)": round(float(r.sigma_p), 4)}
        for j, nm in enumerate(r.names):
            row[f"{nm} mean"] = float(r.mean[j])
            row[f"{nm} std"] = float(r.std[j])
            row[f"{nm} COV %"] = round(100 * float(r.cov[j]), 2)
        row["log evidence"] = None if r.log_evidence is None else round(float(r.log_evidence), 3)
        row["in band %"] = round(100 * float(r.fraction_in_band), 1)
        row["wall s"] = round(float(r.wall_time_s), 2)
        rows.append(row)
    return pd.DataFrame(rows)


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
    """Step through the iterations of an identification (see the module docstring)."""

    index = param.Integer(default=0, bounds=(0, None), doc="iteration shown (0-based into records)")
    observations = param.Parameter(default=None, doc="Observations drawn on the diagram")
    x_param = param.Selector(default=None, objects=[], doc="parameter on the horizontal axis")
    y_param = param.Selector(default=None, objects=[], doc="parameter on the vertical axis")
    n_scatter = param.Integer(default=1500, bounds=(10, 20000), doc="posterior draws shown")
    n_records = param.Integer(default=0, doc="number of records (read only)")

    def __init__(self, records=None, observations=None, **params):
        super().__init__(**params)
        self.records: list = []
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
        from bokeh.models import ColumnDataSource as S, HoverTool, SaveTool, Span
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
                   legend_label="held runs")
        bf.scatter("x", "y", source=s["train_new"], size=6, color=_NEW, legend_label="new runs")
        bf.scatter("x", "y", source=s["validation"], marker="x", size=7, color=_VAL, legend_label="comparison runs")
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
        self.fig_post = pf
        hx = figure(width=360, height=160, tools=tools, title="marginal", x_range=pf.x_range, name="hist_x")
        hx.quad(left="left", right="right", bottom=0, top="top", source=s["hx"], fill_color="#2c7fb8", line_color="white")
        hy = figure(width=360, height=160, tools=tools, title="marginal", name="hist_y", x_range=pf.y_range)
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
        cf.legend.background_fill_alpha = 0.5
        af = figure(width=360, height=200, tools=tools, title="Surrogate accuracy (1 - RRMS)", x_axis_label="iteration",
                    x_range=cf.x_range, name="accuracy")
        af.line("iteration", "accuracy", source=s["conv"], line_width=2, color="#2ca02c")
        af.scatter("iteration", "accuracy", source=s["conv"], size=7, color="#2ca02c")
        self.acc_span = Span(location=1, dimension="height", line_color="#999999", line_width=8, line_alpha=0.25)
        af.add_layout(self.acc_span)
        self.fig_conv, self.fig_acc = cf, af

        df = figure(width=520, height=360, tools=tools, title="Probabilistic bifurcation diagram", x_axis_label="V (m/s)",
                    y_axis_label="amplitude", name="pbd")
        df.add_tools(SaveTool(filename="probabilistic_bifurcation"))
        df.harea(x1="polymorphic_lo", x2="polymorphic_hi", y="amplitude", source=s["bands"], fill_color="#9ecae1",
                 fill_alpha=0.45, legend_label="polymorphic 95 %")
        df.harea(x1="aleatory_lo", x2="aleatory_hi", y="amplitude", source=s["bands"], fill_color="#3182bd",
                 fill_alpha=0.45, legend_label="aleatory 95 %")
        df.line("mean", "amplitude", source=s["bands"], line_width=2, color="black", legend_label="mean")
        r_obs = df.scatter("V", "amplitude", source=s["obs"], size=9, line_color="color", fill_color="fill",
                           line_width=2, legend_field="stability")
        df.add_tools(HoverTool(renderers=[r_obs], tooltips=[("V", "@V m/s"), ("amplitude", "@amplitude"),
                                                            ("", "@stability"), ("in band", "@inside")]))
        df.legend.location = "top_left"
        df.legend.label_text_font_size = "9px"
        df.legend.background_fill_alpha = 0.5
        self.fig_pbd = df
        sf = figure(width=520, height=200, tools=tools, title="Stability likelihood P(stable)", x_axis_label="amplitude",
                    y_axis_label="P", y_range=(-0.05, 1.05), name="stability_likelihood")
        sf.line("amplitude", "stability_probability", source=s["bands"], line_width=2, color="#2ca02c")
        self.fig_stab = sf

    def figures(self) -> dict:
        return {"prior_box": self.fig_box, "posterior": self.fig_post, "hist_x": self.fig_hx, "hist_y": self.fig_hy,
                "convergence": self.fig_conv, "accuracy": self.fig_acc, "pbd": self.fig_pbd,
                "stability_likelihood": self.fig_stab}

    @param.depends("index", "x_param", "y_param", watch=True)
    def _draw(self):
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
            s["bands"].data = {k: [] for k in s["bands"].data}
            self._draw_observations(None)
            self._draw_table()
            return
        names = list(rec.names)
        jx = names.index(self.x_param) if self.x_param in names else 0
        jy = names.index(self.y_param) if self.y_param in names else min(1, len(names) - 1)
        one_d = len(names) == 1
        first = self.records[0]

        def box(r):
            lo, hi = r.prior_lower, r.prior_upper
            if one_d:
                return {"left": [float(lo[0])], "right": [float(hi[0])], "bottom": [-0.5], "top": [0.5]}
            return {"left": [float(lo[jx])], "right": [float(hi[jx])], "bottom": [float(lo[jy])], "top": [float(hi[jy])]}

        s["box0"].data = box(first)
        s["box"].data = box(rec)

        def xy(X):
            X = np.asarray(X, dtype=float).reshape(-1, len(names))
            return {"x": X[:, jx].tolist(), "y": (np.zeros(len(X)) if one_d else X[:, jy]).tolist()}

        new = np.asarray(rec.is_new, dtype=bool)
        s["train_new"].data = xy(rec.theta_train[new])
        s["train_held"].data = xy(rec.theta_train[~new])
        s["validation"].data = xy(rec.theta_validation)
        post = rec.posterior
        draws = post.resample(min(self.n_scatter, max(len(post.samples), 1)), np.random.default_rng(0))
        s["post"].data = xy(draws)
        s["mean"].data = xy(np.asarray(rec.mean)[None, :])
        w = post.weights
        lo, hi = rec.prior_lower, rec.prior_upper
        s["hx"].data = _hist(post.samples[:, jx], w, *_support(post.samples[:, jx], w, lo[jx], hi[jx]))
        s["hy"].data = _hist(post.samples[:, jy], w, *_support(post.samples[:, jy], w, lo[jy], hi[jy]))
        xn, yn = names[jx], names[jy]
        for f in (self.fig_box, self.fig_post):
            f.xaxis.axis_label = xn
            f.yaxis.axis_label = "" if one_d else yn
        self.fig_hx.title.text = f"{xn}: {rec.mean[jx]:.5g} +- {rec.std[jx]:.3g} (COV {100 * rec.cov[jx]:.1f} %)"
        self.fig_hy.title.text = f"{yn}: {rec.mean[jy]:.5g} +- {rec.std[jy]:.3g} (COV {100 * rec.cov[jy]:.1f} %)"
        self.fig_box.title.text = (f"Iteration {rec.index}: prior box, {int(new.sum())} new + {int((~new).sum())} held runs")
        self.fig_post.title.text = f"Iteration {rec.index}: posterior (sigma_p^n = {rec.sigma_p:.3g} m/s)"
        s["conv"].data = iteration_columns(self.records, self.index)
        self.conv_span.location = int(rec.index)
        self.acc_span.location = int(rec.index)
        b = rec.bands
        s["bands"].data = {k: np.asarray(b[k], dtype=float).tolist() for k in s["bands"].data}
        self._draw_observations(rec)
        self.fig_pbd.title.text = (f"Iteration {rec.index}: probabilistic bifurcation diagram, "
                                   f"{100 * rec.fraction_in_band:.0f} % of the data in the 95 % p-box")
        self._draw_table()

    @param.depends("observations", watch=True)
    def _observations_changed(self):
        if self.record is None:
            self._draw_observations(None)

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
        unit = {"h": "m", "alpha": "rad"}.get(getattr(obs, "dof", ""), "")
        self.fig_pbd.yaxis.axis_label = f"{obs.dof} amplitude" + (f" ({unit})" if unit else "")
        self.fig_stab.xaxis.axis_label = self.fig_pbd.yaxis.axis_label

    def _draw_table(self):
        if self._layout is None:
            return
        self._table.value = records_table(self.records)
        self._info.object = self._info_text()

    def _info_text(self) -> str:
        rec = self.record
        if rec is None:
            return "_no iterations yet_"
        params = "; ".join(f"{n} = {rec.mean[j]:.5g} +- {rec.std[j]:.3g}" for j, n in enumerate(rec.names))
        lz = "n/a" if rec.log_evidence is None else f"{rec.log_evidence:.3f}"
        return (f"**Iteration {rec.index} of {len(self.records)}**{' (last)' if rec.last else ''}: {rec.message}.  "
                f"Runs: {rec.runs_made} made, {rec.runs_reused} from the store, {rec.runs_held} held; "
                f"accuracy {100 * (1 - rec.rrms):.2f} %, surrogate std {rec.surrogate_std:.4g} m/s, "
                f"sigma_p^n {rec.sigma_p:.4g} m/s.  {params}.  log evidence {lz}.")

    # ---------------------------------------------------------------- widgets
    def __panel__(self):
        import panel as pn

        if self._layout is not None:
            return self._layout
        prev_btn = pn.widgets.Button(label="< Previous", width=100, css_classes=["it-prev"])
        next_btn = pn.widgets.Button(label="Next >", width=100, css_classes=["it-next"])
        prev_btn.on_click(lambda e: self.previous())
        next_btn.on_click(lambda e: self.next())
        player = pn.widgets.Player(start=0, end=max(len(self.records) - 1, 1), value=self.index, interval=1200,
                                   loop_policy="once", width=330, show_loop_controls=False,
                                   visible_buttons=["first", "previous", "pause", "play", "next", "last"])
        slider = pn.widgets.IntSlider(label="iteration", start=1, end=max(len(self.records), 2),
                                      value=self.index + 1, width=220, css_classes=["it-slider"])

        def sync_from_index(event=None):
            n = len(self.records)
            player.end = max(n - 1, 1)
            slider.end = max(n, 2)
            slider.disabled = n < 2
            player.disabled = n < 2
            if player.value != self.index:
                player.value = self.index
            if slider.value != self.index + 1:
                slider.value = self.index + 1

        def from_player(event):
            if 0 <= event.new < len(self.records) and event.new != self.index:
                self.index = event.new

        def from_slider(event):
            if 1 <= event.new <= len(self.records) and event.new - 1 != self.index:
                self.index = event.new - 1

        player.param.watch(from_player, "value")
        slider.param.watch(from_slider, "value")
        self.param.watch(sync_from_index, ["index", "n_records"])
        sync_from_index()
        self._table = pn.widgets.Tabulator(records_table(self.records), disabled=True, show_index=False,
                                           sizing_mode="stretch_width", height=200, css_classes=["it-table"])
        self._info = pn.pane.Markdown(self._info_text(), sizing_mode="stretch_width", css_classes=["it-info"],
                                      styles={"font-size": "12px"})
        B = pn.pane.Bokeh
        self._layout = pn.Column(
            pn.Row(prev_btn, next_btn, slider, player,
                   pn.widgets.Select.from_param(self.param.x_param, label="x", width=90),
                   pn.widgets.Select.from_param(self.param.y_param, label="y", width=90)),
            self._info,
            pn.Row(B(self.fig_box), pn.Column(B(self.fig_post)), pn.Column(B(self.fig_hx), B(self.fig_hy))),
            pn.Row(B(self.fig_pbd), pn.Column(B(self.fig_conv), B(self.fig_acc))),
            B(self.fig_stab),
            pn.pane.Markdown("#### All iterations (thesis Table 5.2)"),
            self._table,
            sizing_mode="stretch_width",
        )
        self._draw_table()
        return self._layout

    def close(self):
        pass


class IdentifyViewer(param.Parameterized):
    """Set up and run an identification; its records stream into :attr:`iterations`."""

    data_source = param.Selector(default="upload", objects=["upload"], doc="where the observations come from")
    columns = param.String(default="", doc="column mapping, e.g. V=wind_speed_m_s,amplitude=heave_amp_m")
    where = param.String(default="", doc="row filters, e.g. config=1,in_8_11_subset=1")
    model = param.Selector(default="rig-cfg1-lee", objects=["rig-cfg1-lee"], doc="model to identify")
    dof = param.Selector(default="h", objects=["h"], doc="DoF of the observed amplitudes")
    params = param.ListSelector(default=[], objects=[], doc="parameters to identify")
    prior = param.Dict(default={}, doc="{name: (low, high)} uniform prior box")
    sigma = param.Number(default=0.6, bounds=(0, None), inclusive_bounds=(False, True), doc="sigma_p (m/s)")
    method = param.Selector(default="pidb", objects=["sdb", "idb", "pidb"], doc="scheme")
    sampler = param.Selector(default="tmcmc", objects=["tmcmc", "mcmc", "smc"])
    harmonics = param.Integer(default=5, bounds=(1, 30))
    seed = param.Integer(default=1)
    budget = param.Selector(default="demo", objects=list(BUDGETS), doc="run budget (demo: seconds; thesis: Table 5.1)")
    executor = param.Selector(default="processes", objects=["processes", "thread"],
                              doc="HBM runs in local processes or in the session's worker thread")
    use_store = param.Boolean(default=True, doc="keep HBM runs in a store so that repeated runs reuse them")
    settings = param.Dict(default={}, doc="extra Identification settings (override the budget)")

    status = param.String(default="")
    error = param.String(default="")
    running = param.Boolean(default=False)
    progress = param.Number(default=0.0, bounds=(0, 1))
    observations = param.Parameter(default=None, doc="the loaded Observations")

    def __init__(self, threaded: bool | None = None, store_path=None, **params):
        super().__init__(**params)
        doc = current_document()
        if threaded is None:
            threaded = doc is not None
        self.threaded = threaded
        self.dispatcher = Dispatcher(doc)
        self.worker = Worker("flutterlab-identify", threaded=threaded)
        self.iterations = IterationViewer()
        self.identification = None
        self.result = None
        self._uploaded_path: Path | None = None
        self._tmpdir = tempfile.mkdtemp(prefix="flutterlab-ui-")
        # one store shared by the server's sessions (runs are reused); FLUTTERLAB_APP_STORE overrides it
        default_store = os.environ.get("FLUTTERLAB_APP_STORE") or Path(tempfile.gettempdir()) / "flutterlab-app-runs.sqlite"
        self.store_path = Path(store_path) if store_path else Path(default_store)
        self._layout = None
        self._run_id = 0
        presets = [p for p in list_presets()]
        self.param.model.objects = presets
        sources = []
        if rig_data_path() is not None:
            sources += ["rig data, configuration 1", "rig data, configuration 2"]
        sources.append("upload")
        self.param.data_source.objects = sources
        if "data_source" not in params:
            self.data_source = sources[0]
        self._model_changed()
        self._source_changed()
        self._preview()

    @param.depends("params", "prior", watch=True)
    def _preview(self):
        self.iterations.preview(self.params, self.prior)

    # ----------------------------------------------------------------- setup
    @param.depends("model", watch=True)
    def _model_changed(self):
        try:
            system = get_model(self.model)
        except FlutterlabError as exc:  # pragma: no cover
            self.error = str(exc)
            return
        self.param.dof.objects = list(system.dofs)
        if self.dof not in system.dofs:
            self.dof = system.dofs[0]
        names = list(system.nonlinear_parameters)
        self.param.params.objects = names
        self.params = [n for n in self.params if n in names] or names
        prior = {}
        for n in names:
            prior[n] = tuple(self.prior.get(n, _default_prior(n, system.nonlinear_parameters[n])))
        self.prior = prior

    @param.depends("data_source", watch=True)
    def _source_changed(self):
        src = self.data_source
        if src.startswith("rig data"):
            cfg = src[-1]
            self.columns = "V=wind_speed_m_s,amplitude=" + ("heave_amp_m" if self.dof == "h" else "pitch_amp_rad")
            self.where = f"config={cfg},in_8_11_subset=1"
            model = f"rig-cfg{cfg}-lee"
            if model in self.param.model.objects:
                self.model = model
            if self.sigma in (0.6, 0.85):
                self.sigma = 0.6 if cfg == "1" else 0.85
        self.load_observations()

    @param.depends("dof", "columns", "where", watch=True)
    def _mapping_changed(self):
        if self.data_source.startswith("rig data") or self._uploaded_path is not None:
            self.load_observations()

    def _data_path(self):
        if self.data_source.startswith("rig data"):
            return rig_data_path()
        return self._uploaded_path

    def load_observations(self) -> bool:
        """Read the observations of the current source, mapping and filters (error shown on failure)."""
        from ..identify import read_observations

        path = self._data_path()
        if path is None:
            self.observations = None
            if self.data_source == "upload":
                self.status = "upload an observation file (CSV: V, amplitude, stability[, frequency_Hz])"
            return False
        try:
            obs = read_observations(path, dof=self.dof, columns=_mapping(self.columns, "columns"),
                                    where=_mapping(self.where, "where"))
        except (FlutterlabError, OSError) as exc:
            self.error = f"{type(exc).__name__}: {exc}".replace(str(self._tmpdir) + os.sep, "")
            return False
        self.error = ""
        self.observations = obs
        self.iterations.observations = obs
        self.status = (f"{len(obs)} observations of {obs.dof} ({obs.n_stable} stable, {obs.n_unstable} unstable), "
                       f"V {obs.V.min():.4g}-{obs.V.max():.4g} m/s")
        return True

    def load_bytes(self, data: bytes | None, filename: str | None = None) -> bool:
        """Take an uploaded observation file (size-limited; parsed as CSV text, nothing executed)."""
        label = Path(filename or "observations.csv").name
        if data is None:
            return False
        if len(data) > MAX_DATA_BYTES:
            self.error = (f"{label}: file is {len(data) / 1024:.0f} kB, larger than the limit of "
                          f"{MAX_DATA_BYTES // 1024} kB for an observation file")
            return False
        path = Path(self._tmpdir) / (label if label.endswith(".csv") else label + ".csv")
        path.write_bytes(data)
        self._uploaded_path = path
        with param.parameterized.discard_events(self):
            self.data_source = "upload"
        header = data.split(b"\n", 1)[0].decode("utf-8", "replace")
        with param.parameterized.discard_events(self):
            if "wind_speed_m_s" in header:  # the Bristol file as it is
                self.columns = "V=wind_speed_m_s,amplitude=" + ("heave_amp_m" if self.dof == "h" else "pitch_amp_rad")
                if "config" not in self.where:
                    self.where = "config=1,in_8_11_subset=1"
            else:  # the documented format
                self.columns, self.where = "", ""
        return self.load_observations()

    # ------------------------------------------------------------------- run
    def _settings(self) -> dict:
        st = dict(BUDGETS[self.budget])
        st.update(self.settings)
        return st

    def run(self):
        """Start the identification in the background (cancels a running one)."""
        from ..identify import Identification

        if self.observations is None and not self.load_observations():
            if not self.error:
                self.error = "no observations loaded"
            return None
        try:
            prior = {n: tuple(float(v) for v in self.prior[n]) for n in self.params}
            for n, (lo, hi) in prior.items():
                if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                    raise FlutterlabError(f"prior of {n}: need low < high, got {lo:g}, {hi:g}")
            executor = None
            if self.executor == "thread" or not self.threaded:
                from ..execution import SerialExecutor

                executor = SerialExecutor()
            store = str(self.store_path) if self.use_store else None
            disp = self.dispatcher
            self._run_id += 1
            run_id = self._run_id

            def progress(frac, message):
                disp.throttled("ident-progress", lambda: self._show_progress(run_id, frac, message), 0.25)

            kwargs = dict(model=self.model, dof=self.dof, params=tuple(self.params), prior=prior,
                          observations=self.observations, method=self.method, sampler=self.sampler,
                          sigma=float(self.sigma), harmonics=int(self.harmonics), seed=int(self.seed),
                          store=store, executor=executor, progress=progress, **self._settings())
        except (FlutterlabError, KeyError) as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            return None
        self.error = ""
        self.identification = None
        self.iterations.clear()
        self._preview()
        self.running = True
        self.progress = 0.0
        self.status = f"starting {self.method.upper()} with {self.sampler.upper()} on {self.model} ..."
        t0 = time.perf_counter()
        holder = {}

        def work(job):
            # set-up (speed range, run store) runs here too, so the click answers at once
            ident = Identification(**kwargs)
            holder["ident"] = ident
            self.identification = ident
            job.on_cancel = ident.cancel
            if job.cancelled:
                ident.cancel()
            disp.call(lambda: self._show_progress(run_id, 0.0, f"{self.method.upper()} with {self.sampler.upper()} "
                                                               f"on {self.model}"))
            for rec in ident.iterate():
                disp.call(lambda rec=rec: self._show_record(run_id, rec))

        def done():
            ident = holder.get("ident")
            if ident is None:
                disp.call(lambda: setattr(self, "running", False))
                return
            res = ident.result
            disp.flush_now("ident-progress", lambda: self._show_done(run_id, res, time.perf_counter() - t0))

        def failed(msg):
            disp.call(lambda: self._show_error(run_id, msg))

        return self.worker.submit(Job(work, "identification", on_error=failed, on_done=done))

    def stop(self):
        self.worker.cancel()

    def wait(self, timeout: float = 600.0) -> bool:
        return self.worker.wait(timeout)

    def _show_progress(self, run_id, frac, message):
        if run_id != self._run_id or not self.running:
            return
        self.progress = min(max(float(frac), 0.0), 1.0)
        self.status = f"running: {message}"

    def _show_record(self, run_id, rec):
        if run_id != self._run_id:
            return
        self.iterations.append(rec, follow=True)
        self.status = f"iteration {rec.index} done: {rec.message}"

    def _show_done(self, run_id, res, wall):
        if run_id != self._run_id:
            return
        self.result = res
        self.running = False
        self.progress = 1.0
        s = res.summary()
        params = ", ".join(f"{n} = {v['mean']:.5g} (COV {100 * v['cov']:.1f} %)" for n, v in s["parameters"].items())
        state = res.status if res.status != "running" else "stopped by an error"
        self.status = (f"{state}: {len(res.records)} iteration(s), {s['runs_made']} HBM runs made, "
                       f"{s['runs_reused']} reused, {wall:.1f} s. {params}")

    def _show_error(self, run_id, msg):
        if run_id != self._run_id:
            return
        self.error = f"identification failed: {msg} (completed iterations are kept)"
        self.running = False

    # ---------------------------------------------------------------- export
    def iterations_csv(self) -> str:
        return records_table(self.iterations.records).to_csv(index=False)

    def posterior_csv(self) -> str:
        rec = self.iterations.record
        if rec is None:
            return ""
        p = Path(self._tmpdir) / "posterior.csv"
        rec.posterior.to_csv(p)
        return p.read_text()

    # --------------------------------------------------------------- widgets
    def __panel__(self):
        import panel as pn

        if self._layout is not None:
            return self._layout
        w = pn.widgets
        upload = w.FileInput(accept=".csv,.txt", sizing_mode="stretch_width")
        upload.param.watch(lambda e: e.new is not None and self.load_bytes(e.new, upload.filename), "value")
        prior_box = pn.Column(sizing_mode="stretch_width")

        def build_prior(*_):
            rows = []
            for n in self.params:
                lo, hi = self.prior.get(n, (-1.0, 1.0))
                wlo = w.FloatInput(label=f"{n} low", value=float(lo), width=120)
                whi = w.FloatInput(label=f"{n} high", value=float(hi), width=120)

                def upd(event, n=n, which=0):
                    d = dict(self.prior)
                    cur = list(d.get(n, (-1.0, 1.0)))
                    cur[which] = float(event.new) if event.new is not None else cur[which]
                    d[n] = tuple(cur)
                    self.prior = d

                wlo.param.watch(lambda e, n=n: upd(e, n, 0), "value")
                whi.param.watch(lambda e, n=n: upd(e, n, 1), "value")
                rows.append(pn.Row(wlo, whi))
            prior_box.objects = rows

        self.param.watch(build_prior, ["params", "model"])
        build_prior()
        run_btn = w.Button(label="Run identification", color="primary", width=150, css_classes=["ident-run"])
        stop_btn = w.Button(label="Stop", color="danger", width=80, css_classes=["ident-stop"])
        run_btn.on_click(lambda e: self.run())
        stop_btn.on_click(lambda e: self.stop())
        progress = pn.indicators.Progress(value=0, max=100, width=200, height=14, visible=False)

        def on_prog(*_):
            progress.visible = self.running
            progress.value = int(100 * self.progress)

        self.param.watch(on_prog, ["progress", "running"])
        alert = pn.pane.Alert(html.escape(self.error), alert_type="danger", visible=bool(self.error), sizing_mode="stretch_width",
                              css_classes=["ident-error"])

        def on_error(event):
            alert.object = html.escape(event.new)
            alert.visible = bool(event.new)

        self.param.watch(on_error, "error")
        status = pn.pane.Markdown(self.param.status, sizing_mode="stretch_width", styles={"font-size": "12px"},
                                  css_classes=["ident-status"])
        it_dl = w.FileDownload(callback=lambda: io.StringIO(self.iterations_csv()), filename="iterations.csv",
                               label="Iterations CSV", color="light", width=130)
        post_dl = w.FileDownload(callback=lambda: io.StringIO(self.posterior_csv()), filename="posterior.csv",
                                 label="Posterior CSV", color="light", width=130)
        controls = pn.Column(
            pn.pane.Markdown("### Observations"),
            w.Select.from_param(self.param.data_source, label="Data", sizing_mode="stretch_width"),
            pn.pane.Markdown(f"or upload a CSV (V, amplitude, stability[, frequency_Hz]; up to "
                             f"{MAX_DATA_BYTES // 1024} kB):", styles={"font-size": "12px"}),
            upload,
            w.TextInput.from_param(self.param.columns, label="Column mapping", sizing_mode="stretch_width"),
            w.TextInput.from_param(self.param.where, label="Row filters", sizing_mode="stretch_width"),
            pn.pane.Markdown("### Model and prior"),
            w.Select.from_param(self.param.model, label="Model", sizing_mode="stretch_width"),
            pn.Row(w.Select.from_param(self.param.dof, label="DoF", width=100),
                   w.FloatInput.from_param(self.param.sigma, label="sigma_p (m/s)", width=120)),
            w.CheckBoxGroup.from_param(self.param.params, label="Parameters", inline=True),
            prior_box,
            pn.pane.Markdown("### Scheme"),
            w.RadioButtonGroup.from_param(self.param.method, label="Scheme"),
            w.RadioButtonGroup.from_param(self.param.sampler, label="Sampler"),
            pn.Row(w.IntInput.from_param(self.param.harmonics, label="Harmonics", width=100),
                   w.IntInput.from_param(self.param.seed, label="Seed", width=100)),
            pn.Row(w.Select.from_param(self.param.budget, label="Budget", width=110),
                   w.Select.from_param(self.param.executor, label="HBM runs in", width=110)),
            w.Checkbox.from_param(self.param.use_store, label="reuse stored runs"),
            pn.Row(run_btn, stop_btn), progress, status, alert,
            pn.Row(it_dl, post_dl),
            width=330, sizing_mode=None,
        )
        self._layout = pn.Row(controls, self.iterations, sizing_mode="stretch_width")
        return self._layout

    def close(self):
        self.dispatcher.close()
        self.worker.close()
        import shutil

        shutil.rmtree(self._tmpdir, ignore_errors=True)


class _Stopped(Exception):
    pass


class SelectionViewer(param.Parameterized):
    """Rank candidate nonlinearities by evidence and quality (thesis Tables 4.4-4.6).

    Runs :func:`flutterlab.identify.select_models` on the observations of ``source`` (an
    :class:`IdentifyViewer`, whose model, DoF, sampler, harmonics, seed and budget it shares) and
    shows the ranking as a table and bar charts; the iterations of any candidate open in an
    :class:`IterationViewer`.  ``set_rows`` shows a ranking computed elsewhere.
    """

    candidates = param.ListSelector(default=[], objects=[], doc="candidate nonlinear forms")
    method = param.Selector(default="sdb", objects=["sdb", "idb", "pidb"], doc="scheme for every candidate")
    sigma = param.Number(default=0.6, bounds=(0, None), inclusive_bounds=(False, True))
    candidate = param.Selector(default=None, objects=[], allow_None=True, doc="candidate whose iterations are shown")
    status = param.String(default="")
    error = param.String(default="")
    running = param.Boolean(default=False)

    def __init__(self, source: "IdentifyViewer | None" = None, threaded: bool | None = None, **params):
        super().__init__(**params)
        doc = current_document()
        if threaded is None:
            threaded = doc is not None
        self.threaded = threaded
        self.source = source
        self.dispatcher = Dispatcher(doc)
        self.worker = Worker("flutterlab-selection", threaded=threaded)
        self.rows: list[dict] = []
        self.result = None
        self.iterations = IterationViewer()
        self._layout = None
        self._stop = False
        try:
            from ..identify import CANDIDATES

            self._labels = {k: v.get("label", k) for k, v in CANDIDATES.items()}
        except Exception:  # pragma: no cover - engine without model selection
            self._labels = {}
        self.param.candidates.objects = list(self._labels)
        self.candidates = list(self._labels)
        if source is not None and "sigma" not in params:
            self.sigma = source.sigma
        from bokeh.models import ColumnDataSource, FactorRange
        from bokeh.plotting import figure

        self.src = ColumnDataSource(data={"candidate": [], "log_evidence": [], "quality": []}, name="sel_rank")
        self.fig_ev = figure(width=420, height=220, y_range=FactorRange(), title="Log evidence (higher is better)",
                             tools="save,reset", x_axis_label="log evidence", name="selection_evidence")
        self.fig_ev.hbar(y="candidate", right="log_evidence", left=0, height=0.6, source=self.src, color="#3182bd")
        self.fig_q = figure(width=420, height=220, y_range=self.fig_ev.y_range, title="Quality (lower is better)",
                            tools="save,reset", x_axis_label="sqrt(bias^2 + COV^2)", name="selection_quality")
        self.fig_q.hbar(y="candidate", right="quality", left=0, height=0.6, source=self.src, color="#e6550d")

    def set_rows(self, rows):
        """Show a ranking: dicts with ``candidate`` and ``log_evidence`` (and ``quality`` ...), best first."""
        rows = sorted([dict(r) for r in rows], key=lambda r: -(r["log_evidence"] if r.get("log_evidence")
                                                                 is not None else -np.inf))
        self.rows = rows
        cands = [str(r["candidate"]) for r in rows]
        self.fig_ev.y_range.factors = cands[::-1]
        self.src.data = {"candidate": cands,
                         "log_evidence": [float(r["log_evidence"]) if r.get("log_evidence") is not None else np.nan
                                          for r in rows],
                         "quality": [float(r["quality"]) if r.get("quality") is not None else np.nan for r in rows]}
        if self._layout is not None:
            import pandas as pd

            self._table.value = pd.DataFrame(rows)

    def _show_result(self, res, wall):
        self.result = res
        self.set_rows(res.rows())
        names = list(res.results)
        self.param.candidate.objects = names
        self.candidate = res.by_evidence[0] if res.by_evidence else None
        self._candidate_changed()
        self.status = (f"ranked {len(names)} candidates in {wall:.1f} s: by evidence {', '.join(res.by_evidence)}; "
                       f"by quality {', '.join(res.by_quality)}")

    @param.depends("candidate", watch=True)
    def _candidate_changed(self):
        if self.result is None or self.candidate not in getattr(self.result, "results", {}):
            return
        res = self.result.results[self.candidate]
        self.iterations.set_records(res.records, observations=res.observations)

    def run(self, observations=None, model=None, **settings):
        """Run the model selection in the background on the source's (or the given) observations."""
        from ..identify import select_models

        src = self.source
        obs = observations if observations is not None else (src.observations if src is not None else None)
        if obs is None:
            self.error = "no observations: load them in the Identify tab first"
            return None
        if not self.candidates:
            self.error = "choose at least one candidate"
            return None
        kw = dict(BUDGETS[src.budget] if src is not None else BUDGETS["demo"])
        kw.update(src.settings if src is not None else {})
        kw.update(settings)
        opts = dict(model=model or (src.model if src is not None else "rig-cfg1-lee"), observations=obs,
                    dof=obs.dof or (src.dof if src is not None else "h"), candidates=list(self.candidates),
                    sigma=float(self.sigma), method=self.method,
                    sampler=src.sampler if src is not None else "tmcmc",
                    harmonics=int(src.harmonics) if src is not None else 5, seed=int(src.seed) if src is not None else 1,
                    store=str(src.store_path) if (src is not None and src.use_store) else None)
        if not self.threaded or (src is not None and src.executor == "thread"):
            from ..execution import SerialExecutor

            opts["executor"] = SerialExecutor()
        disp = self.dispatcher
        self._stop = False
        t0 = time.perf_counter()

        def progress(frac, message):
            if self._stop:
                raise _Stopped("stopped")
            disp.throttled("sel-progress", lambda: setattr(self, "status", f"running: {message}"), 0.25)

        def work(job):
            job.on_cancel = lambda: setattr(self, "_stop", True)
            res = select_models(progress=progress, **opts, **kw)
            disp.call(lambda: self._show_result(res, time.perf_counter() - t0))

        def failed(msg):
            text = "model selection stopped" if "_Stopped" in msg else f"model selection failed: {msg}"
            disp.call(lambda: setattr(self, "error", text))

        def done():
            disp.flush_now("sel-progress", lambda: setattr(self, "running", False))

        self.running = True
        self.error = ""
        self.status = f"running model selection over {', '.join(self.candidates)} ..."
        return self.worker.submit(Job(work, "selection", on_error=failed, on_done=done))

    def stop(self):
        self.worker.cancel()

    def wait(self, timeout: float = 600.0) -> bool:
        return self.worker.wait(timeout)

    def __panel__(self):
        import pandas as pd
        import panel as pn

        if self._layout is not None:
            return self._layout
        w = pn.widgets
        self._table = w.Tabulator(pd.DataFrame(self.rows), disabled=True, show_index=False,
                                  sizing_mode="stretch_width", height=160, css_classes=["sel-table"])
        alert = pn.pane.Alert(html.escape(self.error), alert_type="danger", visible=bool(self.error),
                              css_classes=["sel-error"])
        self.param.watch(lambda e: (setattr(alert, "object", html.escape(e.new)), setattr(alert, "visible", bool(e.new))),
                         "error")
        run_btn = w.Button(label="Rank candidates", color="primary", width=150)
        stop_btn = w.Button(label="Stop", color="danger", width=80)
        run_btn.on_click(lambda e: self.run())
        stop_btn.on_click(lambda e: self.stop())
        labels = ", ".join(f"{k}: {v}" for k, v in self._labels.items())
        self._layout = pn.Column(
            pn.pane.Markdown("### Model selection\nCandidate pitch nonlinearities identified on the observations of "
                             "the Identify tab and ranked by TMCMC evidence and by quality (thesis Tables 4.4-4.6). "
                             f"Candidates: {labels}.", sizing_mode="stretch_width"),
            pn.Row(w.CheckBoxGroup.from_param(self.param.candidates, inline=True),
                   w.RadioButtonGroup.from_param(self.param.method),
                   w.FloatInput.from_param(self.param.sigma, label="sigma_p (m/s)", width=110)),
            pn.Row(run_btn, stop_btn),
            pn.pane.Markdown(self.param.status, css_classes=["sel-status"], sizing_mode="stretch_width"), alert,
            pn.Row(pn.pane.Bokeh(self.fig_ev), pn.pane.Bokeh(self.fig_q)),
            self._table,
            pn.Row(pn.pane.Markdown("#### Iterations of"), w.Select.from_param(self.param.candidate, label="", width=140)),
            self.iterations,
            sizing_mode="stretch_width")
        return self._layout

    def close(self):
        self.dispatcher.close()
        self.worker.close()


def _default_prior(name: str, value: float):
    # thesis Table 5.1 for the rig's stiffnesses; otherwise +-3 |value| around zero
    table = {"Ka2": (-1000.0, 1000.0), "Ka3": (-10000.0, 10000.0)}
    if name in table:
        return table[name]
    span = 3 * abs(value) if value else 1.0
    return (-span, span)


def _mapping(text: str, what: str) -> dict | None:
    text = (text or "").strip()
    if not text:
        return None
    out = {}
    for part in text.replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise FlutterlabError(f"{what}: expected NAME=VALUE, got {part!r}")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out
