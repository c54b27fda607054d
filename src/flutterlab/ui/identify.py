"""Identification viewers: set up and run SDB / IDB / PIDB, step through its iterations, rank models.

* :class:`IterationViewer` shows a list of :class:`flutterlab.identify.IterationRecord` one
  iteration at a time (``index``; previous / next / slider / play): the prior box with the
  training runs (new and held), the posterior scatter with marginal histograms, surrogate
  accuracy and std against sigma_p^n over the iterations, the probabilistic bifurcation diagram
  (mean, aleatory and polymorphic 95 % bands) with the observations, the stability likelihood,
  and a table of all iterations (the columns of thesis Table 5.2).  It never recomputes: every
  plot is drawn from the records.  Records of an arclength identification (bands along the
  normalised arclength ``s``, issue #5) are drawn as V-amplitude curves: the mean curve (solid
  where P(stable) >= 0.5, dashed elsewhere, never joined across a gap), the polymorphic envelope
  ellipses of the predicted points (:class:`flutterlab.surrogate.Ellipse`) filled by P(stable),
  the aleatory ellipses, and P(stable) against ``s``.
* :class:`IdentifyViewer` loads observations (the Bristol rig file as it is when present, or an
  uploaded CSV in the documented format or with a column mapping), takes the model, DoF,
  parameters, prior box, sigma_p, scheme and sampler, runs the identification in the session's
  worker thread with progress and Stop, and feeds its records to an :class:`IterationViewer` as
  they arrive.  With the ``tr9`` model it offers the thesis' TR9 pseudo data (§6.5, dataset 1 on
  the beta_1C amplitude, dataset 2 on the wing-tip deflection; generated in the worker thread by
  :func:`flutterlab.surrogate.tr9_pseudo_data` and kept per (dataset, seed) for the server's
  sessions) and identifies Kb2, Kb3 on the whirl branch from the second flutter onset with
  arclength surrogates.  Saved records (``records.json``) can be downloaded and opened again.
* :class:`SelectionViewer` ranks candidate nonlinearities by evidence and quality.
"""

from __future__ import annotations

import copy
import html
import io
import json
import math
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import param

from .. import FlutterlabError, get_model, list_presets
from ..datasets import dataset_path
from . import _escape as _esc
from ._worker import Dispatcher, Job, Worker, current_document

__all__ = ["IterationViewer", "IdentifyViewer", "SelectionViewer", "MAX_DATA_BYTES", "MAX_RECORDS_BYTES",
           "records_table", "BUDGETS", "ARCLENGTH_BUDGETS", "MODEL_SETTINGS", "TR9_SOURCES", "iteration_columns",
           "arclength_columns", "tr9_observations", "records_json"]

MAX_DATA_BYTES = 1024 * 1024  # an observation file has tens of rows; 1 MB is generous
# a records.json holds every posterior draw (~0.8 MB for a TR9 demo run); uploads travel base64-encoded in
# one websocket message, capped at 16 MB by flutterlab serve (ui.serve.MAX_MESSAGE_BYTES)
MAX_RECORDS_BYTES = 8 * 1024 * 1024

# settings of Identification for the "budget" choice: "default" is the engine's defaults, which converge
# on the rig data (the calibrated accuracy 0.005, min_train 60: PIDB 4 iterations, 300 HBM runs on the
# CLI, under a minute serially in the app test; bench/results/identify_symmetry.json; issue #14), "demo"
# runs in seconds (teaching, tests) and does NOT converge (the result says "not converged"), "thesis"
# uses the engine's defaults (Table 5.1).
BUDGETS = {
    "default": {},
    "demo": dict(n_increment=6, n_validation=4, max_train=12, n_iterations=2, max_iterations=3, n_samples=300,
                 n_band_samples=200, n_grid=20, max_points=80),
    "standard": dict(n_increment=10, n_validation=10, max_train=60, n_iterations=3, max_iterations=4,
                     n_samples=600, n_band_samples=500),
    "thesis": {},
}

# budgets of identifications on the arclength (TR9: one run at H = 5 takes 1-3 s on an idle core, so the
# demo's at most 2 x 11 runs take about a minute; "thesis" is the engine's defaults, n_arclength = 50)
ARCLENGTH_BUDGETS = {
    # converges on TR9 dataset 1 (PIDB at H = 8 on the H = 12 pseudo data, sigma_p 12.4 m/s: 3 iterations,
    # 120 HBM runs, 109 s on two workers, bench/results/shipped_runs.json); the app reuses those runs from
    # the runs shipped with the package (flutterlab.identify.shipped_runs): about 30 s, no run computed
    "default": dict(n_increment=10, n_validation=20, accuracy=0.02, min_train=20, max_train=100, max_iterations=8,
                    n_samples=2000, n_band_samples=1000),
    "demo": dict(n_increment=4, n_validation=3, max_train=8, min_train=4, n_iterations=2, max_iterations=2,
                 n_samples=200, n_band_samples=100, n_arclength=20),
    "standard": dict(n_increment=8, n_validation=6, max_train=32, n_iterations=3, max_iterations=4, n_samples=500,
                     n_band_samples=300, n_arclength=30),
    "thesis": {},
}

# settings every identification of a model needs (user ``settings`` override them): TR9 is identified on
# the whirl branch from its second flutter onset (296.2 m/s) over [150, 350] m/s (thesis §6.5)
MODEL_SETTINGS = {"tr9": dict(hopf_index=1, v_min=150.0, v_max=350.0)}
# presets that features="auto" identifies on the arclength (the engine's rule, IdentificationSettings.features)
_ARCLENGTH_PRESETS = ("tr9",)
# default sigma_p (m/s) per model where the rig's 0.6 m/s does not fit (TR9: 5 % of the mean speed of
# the pseudo data, about 248 m/s, the thesis' rule of §6.7.1, which is also the data's noise; at 10 m/s
# the default budget's surrogate std stayed at 9-11 m/s over five PIDB iterations: not converged)
_SIGMA_DEFAULTS = {"tr9": 12.4}
# default harmonics per model (TR9: H = 8, whose whirl branch at H = 5 is off the H = 12 pseudo data)
_HARMONICS_DEFAULTS = {"tr9": 8}
_HARMONICS_DEFAULT = 5
_RIG_SIGMAS = (0.6, 0.85)

#: data sources of the tr9 model: label -> dataset of flutterlab.surrogate.tr9_pseudo_data
TR9_SOURCES = {"TR9 pseudo data 1 (beta_1C)": 1, "TR9 pseudo data 2 (tip deflection)": 2}
_TR9_QUANTITY = {1: "beta_1C", 2: "tip_deflection"}  # flutterlab.surrogate.TR9_DATASETS[d][0]

_NEW, _HELD, _VAL = "#d62728", "#1f77b4", "#7f7f7f"
# P(stable) from 0 (red, unstable) to 1 (green, stable): ColorBrewer RdYlGn, low to high
_P_STABLE_PALETTE = ("#a50026", "#d73027", "#f46d43", "#fdae61", "#fee08b", "#ffffbf", "#d9ef8b", "#a6d96a",
                     "#66bd63", "#1a9850", "#006837")
_UNITS = {"h": "m", "alpha": "rad", "tip_deflection": "m"}

# ------------------------------------------------------------------ TR9 pseudo data, shared
# (dataset, seed) -> Observations fields.  Pure values (the same call gives the same data), so the
# server's sessions share them; a per-key lock makes a second request wait for the first one's result.
_PSEUDO_CACHE: dict = {}
_PSEUDO_LOCKS: dict = {}
_PSEUDO_GUARD = threading.Lock()


def tr9_observations(dataset: int, seed: int):
    """The TR9 pseudo observations of thesis §6.5 (dataset 1: beta_1C, 2: tip deflection) for ``seed``.

    :func:`flutterlab.surrogate.tr9_pseudo_data` (``dataset, rng=seed``; a continuation at H = 12,
    tens of seconds) the first time, kept for the process afterwards.  Returns a new
    :class:`~flutterlab.identify.Observations` on every call."""
    from ..identify import Observations

    key = (int(dataset), int(seed))
    with _PSEUDO_GUARD:
        fields = _PSEUDO_CACHE.get(key)
        lock = _PSEUDO_LOCKS.setdefault(key, threading.Lock())
    if fields is None:
        with lock:
            fields = _PSEUDO_CACHE.get(key)
            if fields is None:
                from ..surrogate import tr9_pseudo_data

                pd = tr9_pseudo_data(key[0], rng=key[1])
                fields = pd.observation_fields()
                with _PSEUDO_GUARD:
                    _PSEUDO_CACHE[key] = fields
    return Observations(**copy.deepcopy(fields))


def _tr9_cached(dataset: int, seed: int) -> bool:
    with _PSEUDO_GUARD:
        return (int(dataset), int(seed)) in _PSEUDO_CACHE


def _too_large(label: str, size: int, limit: int, what: str) -> str:
    """The message for an upload over its size limit (kB below 1 MB, else MB)."""
    if limit < 1024 ** 2:
        return f"{label}: file is {size / 1024:.0f} kB, larger than the limit of {limit // 1024} kB for {what}"
    return f"{label}: file is {size / 1024 ** 2:.1f} MB, larger than the limit of {limit // 1024 ** 2} MB for {what}"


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


def _finite_runs(mask):
    """``(start, stop)`` of the runs of True in ``mask``."""
    runs, start = [], None
    for k, ok in enumerate(list(mask) + [False]):
        if ok and start is None:
            start = k
        elif not ok and start is not None:
            runs.append((start, k))
            start = None
    return runs


def _ellipse_outlines(s, V, A, hV, hA, p, n: int = 48):
    """Outlines of the ellipses with centres (V, A) and semi-axes (hV, hA) (finite ones only), by
    :meth:`flutterlab.surrogate.Ellipse.polygon`; columns for a Bokeh ``patches`` glyph."""
    from ..surrogate import Ellipse

    out = {"xs": [], "ys": [], "s": [], "V": [], "amp": [], "V_half": [], "amp_half": [], "p_stable": []}
    for j in range(len(s)):
        vals = (V[j], A[j], hV[j], hA[j])
        if not all(math.isfinite(float(x)) for x in vals):
            continue
        e = Ellipse(float(s[j]), float(V[j]), float(A[j]), max(float(hV[j]), 0.0), max(float(hA[j]), 0.0),
                    float("nan"), float(p[j]))
        x, y = e.polygon(1.0, n)
        out["xs"].append(x.tolist())
        out["ys"].append(y.tolist())
        for key, v in (("s", e.s), ("V", e.V), ("amp", e.amp), ("V_half", e.V_std), ("amp_half", e.amp_std),
                       ("p_stable", e.p_stable)):
            out[key].append(float(v) if math.isfinite(v) else float("nan"))
    return out


def arclength_columns(bands: dict) -> dict:
    """Plot columns of the bands of an arclength record (keys ``ARCLENGTH_BAND_KEYS``).

    ``mean_stable`` / ``mean_unstable``: ``{"xs", "ys"}`` pieces of the mean curve (V, amplitude)
    where P(stable) >= 0.5 / < 0.5 (pieces of one stability share their end points; the curve is cut
    where a value is not finite, so no line joins separate pieces); ``ellipses``: the polymorphic
    envelope ellipses (outlines ``xs, ys`` and ``s, V, amp, V_half, amp_half, p_stable`` per ellipse);
    ``aleatory``: the ellipses of the aleatory percentile boxes; ``stability``: ``{"x": s, "p"}``.
    """
    from .plots import segments

    g = {k: np.asarray(bands[k], dtype=float) for k in bands}
    s, V, A, P = g["s"], g["V_mean"], g["amp_mean"], g["stability_probability"]
    ok = np.isfinite(V) & np.isfinite(A)
    mean = {"stable": {"xs": [], "ys": []}, "unstable": {"xs": [], "ys": []}}
    for a, b in _finite_runs(ok):
        word = ["stable" if (math.isfinite(x) and x >= 0.5) else "unstable" for x in P[a:b]]
        seg = segments(V[a:b], A[a:b], word)
        for k in mean:
            mean[k]["xs"] += seg[k]["xs"]
            mean[k]["ys"] += seg[k]["ys"]
    ell = _ellipse_outlines(s, g["ellipse_V"], g["ellipse_amp"], g["ellipse_V_half"], g["ellipse_amp_half"], P)
    al = _ellipse_outlines(s, 0.5 * (g["V_aleatory_lo"] + g["V_aleatory_hi"]),
                           0.5 * (g["amp_aleatory_lo"] + g["amp_aleatory_hi"]),
                           0.5 * (g["V_aleatory_hi"] - g["V_aleatory_lo"]),
                           0.5 * (g["amp_aleatory_hi"] - g["amp_aleatory_lo"]), P)
    return {"mean_stable": mean["stable"], "mean_unstable": mean["unstable"], "ellipses": ell,
            "aleatory": {"xs": al["xs"], "ys": al["ys"]},
            "stability": {"x": s.tolist(), "p": [float(x) if math.isfinite(x) else float("nan") for x in P]}}


def records_json(records, observations=None) -> str:
    """``records.json`` of :meth:`flutterlab.identify.IdentificationResult.save` (``full=True``) for
    ``records`` (and their observations): what :meth:`IdentifyViewer.load_records` opens."""
    obs = observations
    if obs is None and records:
        obs = getattr(records[0], "observations", None)
    od = None
    if obs is not None:
        od = obs.to_dict()
        try:  # the pseudo data's truth and settings (JSON-able); Observations.from_dict ignores the key
            od["meta"] = json.loads(json.dumps(obs.meta or {}))
        except (TypeError, ValueError):
            pass
    return json.dumps({"records": [r.to_dict() for r in records], "observations": od})


def findings_markdown(summary: dict) -> str:
    """Markdown of what a reader must know about a result: status, symmetries, modes, warnings (escaped)."""
    e = _esc.markdown_text
    lines = []
    if summary.get("status") == "not converged":
        lines.append("**Not converged**: the intervals are widened for the surrogate's error; raise the budget.")
    for sym in summary.get("symmetries", []):
        mp = ", ".join(f"{e(k)} &rarr; {e(v)}" for k, v in sym["map"].items())
        lines.append(f"**Exact symmetry** {mp}: {e(sym['reason'])}")
    for note in summary.get("symmetry_notes", []):
        lines.append(f"Symmetry: {e(note)}")
    for n, p in summary.get("parameters", {}).items():
        if not p.get("sign_identifiable", True):
            lines.append(f"{e(p.get('quantity', n))} = {p['mean']:.5g} &plusmn; {p['std']:.3g}, 95 % "
                         f"[{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]; sign not identifiable "
                         f"(P({e(n)} &lt; 0) = {p['p_negative']:.2f})")
    modes = summary.get("modes", [])
    if len(modes) > 1:
        lines.append(f"**{len(modes)} modes**:")
        for i, m in enumerate(modes, 1):
            ps = ", ".join(f"{e(n)} {m['mean'][n]:.5g} &plusmn; {m['std'][n]:.3g}" for n in m["mean"])
            mir = f" (mirror image of mode {m['mirror_image_of']})" if "mirror_image_of" in m else ""
            lines.append(f"- mode {i}: mass {m['mass']:.2f}: {ps}{mir}")
    for w_ in summary.get("warnings", []):
        if not w_.startswith("NOT CONVERGED") and "not identifiable" not in w_ and "separated modes" not in w_:
            lines.append(e(w_))
    return "\n\n".join(lines)


def records_table(records):
    """A pandas DataFrame of all iterations with the columns of thesis Table 5.2."""
    import pandas as pd

    rows = []
    for r in records:
        n_new = int(np.asarray(r.is_new, dtype=bool).sum())
        n_val = int(np.asarray(r.theta_validation).reshape(-1, max(len(r.names), 1)).shape[0])
        row = {"iteration": int(r.index), "training": n_new + int(r.runs_held), "new": n_new, "held": int(r.runs_held),
               "validation": n_val, "computed": int(r.runs_made), "from store": int(r.runs_reused),
               "accuracy %": round(100 * (1 - r.rrms), 2),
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
        from .plots import sync_legend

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
        from .stepper import iteration_stepper

        stepper = iteration_stepper(self)
        table = records_table(self.records)
        self._table = pn.widgets.Tabulator(table, disabled=True, show_index=False, titles=_esc.titles(table.columns),
                                           sizing_mode="stretch_width", height=200, css_classes=["it-table"],
                                           layout="fit_data_table")  # scrolls sideways inside the pane
        self._info = pn.pane.Markdown(self._info_text(), sizing_mode="stretch_width", css_classes=["it-info"],
                                      styles={"font-size": "12px"})
        from .plots import placeholder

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
    budget = param.Selector(default="default", objects=list(BUDGETS),
                            doc="run budget (default: converges on the rig in about a minute; demo: seconds, not "
                                "converged; thesis: Table 5.1)")
    executor = param.Selector(default="processes", objects=["processes", "thread"],
                              doc="HBM runs in local processes or in the session's worker thread")
    use_store = param.Boolean(default=True, doc="keep HBM runs in a store so that repeated runs reuse them")
    settings = param.Dict(default={}, doc="extra Identification settings (override the budget)")
    features = param.Selector(default="auto", objects=["auto", "amplitude", "arclength"],
                              doc="surrogate features: V on an amplitude grid, or V and amplitude along the "
                                  "normalised arclength (folded branches); auto: arclength for tr9, else decided "
                                  "on the first runs")
    data_seed = param.Integer(default=1, doc="random stream of the TR9 pseudo data (their arclengths and noise): "
                                             "rng of flutterlab.surrogate.tr9_pseudo_data")

    #: symmetries, modes and warnings of the last result (Markdown, escaped)
    findings = param.String(default="")
    status = param.String(default="")
    error = param.String(default="")
    running = param.Boolean(default=False)
    loading = param.Boolean(default=False, doc="pseudo data are being generated")
    progress = param.Number(default=0.0, bounds=(0, 1))
    observations = param.Parameter(default=None, doc="the loaded Observations")

    def __init__(self, threaded: bool | None = None, store_path=None, **params):
        model, source = params.pop("model", None), params.pop("data_source", None)  # their choices come below
        super().__init__(**params)
        doc = current_document()
        if threaded is None:
            threaded = doc is not None
        self.threaded = threaded
        self.dispatcher = Dispatcher(doc)
        self.worker = Worker("flutterlab-identify", threaded=threaded)
        # pseudo data have their own lane: generating them neither waits for nor cancels an identification
        self.data_worker = Worker("flutterlab-identify-data", threaded=threaded)
        self.iterations = IterationViewer()
        self.identification = None
        self.result = None
        self._uploaded_path: Path | None = None
        self._tmpdir = tempfile.mkdtemp(prefix="flutterlab-ui-")
        # one store shared by the server's sessions (runs are reused); FLUTTERLAB_APP_STORE overrides it
        # (default: the user's cache folder, owner-only; never a predictable path in the shared /tmp)
        if store_path is None and not os.environ.get("FLUTTERLAB_APP_STORE"):
            from ..execution import default_store_path

            store_path = default_store_path()
        self.store_path = Path(store_path or os.environ["FLUTTERLAB_APP_STORE"])
        self._layout = None
        self._run_id = 0
        presets = [p for p in list_presets()]
        self.param.model.objects = presets
        with param.parameterized.discard_events(self):
            if model is not None:
                self.model = model
            sources = self._sources()
            self.param.data_source.objects = sources
            self.data_source = source if source in sources else sources[0]
        self._model_changed()
        self._source_changed()
        self._preview()

    def _sources(self, model: str | None = None) -> list:
        """Data sources offered with ``model``: the TR9 pseudo data for tr9, the rig file (when present)
        otherwise, and an uploaded file."""
        model = self.model if model is None else model
        if model == "tr9":
            return list(TR9_SOURCES) + ["upload"]
        return ["rig data, configuration 1", "rig data, configuration 2", "upload"]

    def _pseudo_dataset(self):
        """The TR9 dataset (1 or 2) of the current source, or None."""
        return TR9_SOURCES.get(self.data_source) if self.model == "tr9" else None

    def _set_dofs(self, system=None):
        """DoF choices: the dataset's quantity for TR9 pseudo data, else the model's DoFs (and the
        wing-tip deflection of models with wing bending ``q1``)."""
        ds = self._pseudo_dataset()
        if ds is not None:
            choices = [_TR9_QUANTITY[ds]]
        else:
            if system is None:
                try:
                    system = get_model(self.model)
                except FlutterlabError:  # pragma: no cover
                    return
            choices = list(system.dofs) + (["tip_deflection"] if "q1" in system.dofs else [])
        self.param.dof.objects = choices
        if self.dof not in choices:
            self.dof = choices[0]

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
        units = getattr(system, "units", None) or {}
        self.iterations.units.update({d: units[d] for d in system.dofs if d in units and len(units[d]) <= 4})
        names = list(system.nonlinear_parameters)
        self.param.params.objects = names
        self.params = [n for n in self.params if n in names] or names
        prior = {}
        for n in names:
            prior[n] = tuple(self.prior.get(n, _default_prior(n, system.nonlinear_parameters[n])))
        self.prior = prior
        # sigma_p: the model's default while the user has not chosen another value
        defaults = set(_RIG_SIGMAS) | set(_SIGMA_DEFAULTS.values())
        if self.sigma in defaults:
            self.sigma = _SIGMA_DEFAULTS.get(self.model, 0.6 if self.sigma not in _RIG_SIGMAS else self.sigma)
        if self.harmonics in {_HARMONICS_DEFAULT, *_HARMONICS_DEFAULTS.values()}:
            self.harmonics = _HARMONICS_DEFAULTS.get(self.model, _HARMONICS_DEFAULT)
        sources = self._sources()
        self.param.data_source.objects = sources
        if self.data_source not in sources:
            self.data_source = sources[0]  # loads its observations (and sets the DoFs)
        self._set_dofs(system)

    @param.depends("data_source", "data_seed", watch=True)
    def _source_changed(self):
        src = self.data_source
        self._set_dofs()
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
        if self._pseudo_dataset() is not None:
            return
        if self.data_source.startswith("rig data") or self._uploaded_path is not None:
            self.load_observations()

    def _data_path(self):
        if self.data_source.startswith("rig data"):
            return dataset_path("bristol-cfg1")
        return self._uploaded_path

    def load_observations(self) -> bool:
        """Read the observations of the current source, mapping and filters (error shown on failure)."""
        from ..identify import read_observations

        ds = self._pseudo_dataset()
        if ds is not None:
            return self._load_pseudo(ds)
        path = self._data_path()
        if path is None:
            self.observations = None
            if self.data_source == "upload":
                self.status = "upload an observation file (CSV: V, amplitude, stability[, frequency_Hz])"
            return False
        try:
            obs = read_observations(path, dof=self.dof, columns=_mapping(self.columns, "columns"),
                                    where=_mapping(self.where, "where"))
            from .. import limits  # the app's own (strict) limits, per session

            limits.check("observations", len(obs), "observations", limits=limits.APP, how=limits.APP_HOW)
            limits.check("speed", float(np.max(np.abs(obs.V))), "largest observed speed V", limits=limits.APP,
                         how=limits.APP_HOW)
        except (ValueError, OSError, RecursionError, MemoryError) as exc:  # FlutterlabError is a ValueError
            self.error = f"{type(exc).__name__}: {exc}".replace(str(self._tmpdir) + os.sep, "")
            return False
        self._set_observations(obs)
        return True

    def _set_observations(self, obs):
        self.error = ""
        self.observations = obs
        self.iterations.observations = obs
        self.status = (f"{len(obs)} observations of {obs.dof} ({obs.n_stable} stable, {obs.n_unstable} unstable), "
                       f"V {obs.V.min():.4g}-{obs.V.max():.4g} m/s")
        truth = (obs.meta or {}).get("truth") or {}
        if truth:
            self.status += (f"; {obs.source}, truth " + ", ".join(f"{n} = {v:g}" for n, v in truth.items()))

    def _load_pseudo(self, dataset: int) -> bool:
        """TR9 pseudo data of ``dataset`` and ``data_seed``: from the cache at once, else generated in the
        data worker (inline without a server); the observations appear when they are ready."""
        seed = int(self.data_seed)
        key = (dataset, seed)
        if _tr9_cached(dataset, seed):
            self._set_observations(tr9_observations(dataset, seed))
            return True
        self.observations = None
        self.iterations.observations = None
        self.error = ""
        self.loading = True
        self.status = (f"generating TR9 pseudo data {dataset} (seed {seed}): {_TR9_QUANTITY[dataset]} on the whirl branch "
                       "from the second flutter onset, continued at H = 12 with Hill stability (tens of seconds) ...")
        disp = self.dispatcher

        def work(job):
            obs = tr9_observations(dataset, seed)
            disp.call(lambda: self._pseudo_ready(key, obs))

        def failed(msg):
            disp.call(lambda: setattr(self, "error", f"TR9 pseudo data {dataset} (seed {seed}) failed: {msg}"))

        def done():  # still loading if the source now wants other data that are not ready
            disp.call(lambda: setattr(self, "loading", self._pseudo_dataset() is not None and not _tr9_cached(
                self._pseudo_dataset(), int(self.data_seed))))

        self.data_worker.submit(Job(work, f"TR9 pseudo data {dataset}", on_error=failed, on_done=done))
        return self.observations is not None

    def _pseudo_ready(self, key, obs):
        if self._pseudo_dataset() == key[0] and int(self.data_seed) == key[1]:
            self._set_observations(obs)

    def load_bytes(self, data: bytes | None, filename: str | None = None) -> bool:
        """Take an uploaded observation file (size-limited; parsed as CSV text, nothing executed)."""
        label = Path(filename or "observations.csv").name
        if data is None:
            return False
        if len(data) > MAX_DATA_BYTES:
            self.error = _too_large(label, len(data), MAX_DATA_BYTES, "an observation file")
            return False
        path = Path(self._tmpdir) / (label if label.endswith(".csv") else label + ".csv")
        path.write_bytes(data)
        self._uploaded_path = path
        with param.parameterized.discard_events(self):
            self.data_source = "upload"
        self._set_dofs()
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
    @property
    def arclength(self) -> bool:
        """Whether the identification will use arclength features (before it runs: "auto" decides for
        tr9 at once, for other models on the first runs, which are then identified with the amplitude budget)."""
        return self.features == "arclength" or (self.features == "auto" and self.model in _ARCLENGTH_PRESETS)

    def _settings(self) -> dict:
        """Identification settings: the budget (of arclength identifications for those), the model's
        own settings (TR9: second flutter onset, 150-350 m/s), the features, then ``settings``."""
        st = dict((ARCLENGTH_BUDGETS if self.arclength else BUDGETS)[self.budget])
        st.update(MODEL_SETTINGS.get(self.model, {}))
        st["features"] = self.features
        st.update(self.settings)
        return st

    def run(self):
        """Start the identification in the background (cancels a running one)."""
        from ..identify import Identification

        pseudo = self._pseudo_dataset()
        if pseudo is None and self.observations is None and not self.load_observations():
            if not self.error:
                self.error = "no observations loaded"
            return None
        data_key = (pseudo, int(self.data_seed)) if pseudo is not None else None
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
            if store is not None:
                _seed_shipped_runs(store)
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
        # the plots' data sources change on the document's own tick (under its lock): a click can
        # arrive while the server is busy with another session's work
        self.dispatcher.call(lambda: (self.iterations.clear(), self._preview()))
        self.running = True
        self.progress = 0.0
        self.status = f"starting {self.method.upper()} with {self.sampler.upper()} on {self.model} ..."
        t0 = time.perf_counter()
        holder = {}

        def work(job):
            if kwargs["observations"] is None:
                # TR9 pseudo data still being generated (by the data worker, or here): wait for them
                disp.call(lambda: self._show_progress(run_id, 0.0, f"waiting for TR9 pseudo data {data_key[0]} "
                                                                   f"(seed {data_key[1]})"))
                obs = tr9_observations(*data_key)
                kwargs["observations"] = obs
                disp.call(lambda: self._pseudo_ready(data_key, obs))
                if job.cancelled:
                    return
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
        state = s["status"] if s["status"] != "running" else "stopped by an error"
        self.status = (f"{state}: {len(res.records)} iteration(s), {s['runs_made']} HBM runs made, "
                       f"{s['runs_reused']} reused, {wall:.1f} s. {params}")
        self.findings = findings_markdown(s)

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
        getattr(rec, "reported_posterior", rec.posterior).to_csv(p)
        return p.read_text()

    def records_json(self) -> str:
        """The shown iterations as ``records.json`` (the format of ``IdentificationResult.save(full=True)``)."""
        return records_json(self.iterations.records, self.iterations.observations)

    def load_records(self, data: bytes | str, filename: str | None = None) -> bool:
        """Open saved iterations: a ``records.json`` (written by ``IdentificationResult.save(dir, full=True)``
        or downloaded here).  Parsed as JSON (nothing executed), size-limited; a running identification is
        stopped.  The records hold no surrogates; every plot is drawn from their bands."""
        from ..identify import IterationRecord, Observations

        label = Path(filename or "records.json").name
        if data is None:
            return False
        if len(data) > MAX_RECORDS_BYTES:
            self.error = _too_large(label, len(data), MAX_RECORDS_BYTES, "saved iterations")
            return False
        try:
            doc = json.loads(data.decode("utf-8") if isinstance(data, bytes) else data)
            if not isinstance(doc, dict) or not isinstance(doc.get("records"), list):
                raise ValueError("expected an object with a list 'records'")
            records = [IterationRecord.from_dict(r) for r in doc["records"]]
            obs = Observations.from_dict(doc["observations"]) if doc.get("observations") else None
            if obs is not None and isinstance(doc["observations"].get("meta"), dict):
                obs.meta = dict(doc["observations"]["meta"])
        except RecursionError:
            self.error = f"{label}: nested too deeply to be saved iterations of an identification"
            return False
        except (ValueError, KeyError, TypeError, AttributeError, IndexError, FlutterlabError) as exc:
            self.error = f"{label}: not saved iterations of an identification ({type(exc).__name__}: {exc})"
            return False
        if not records:
            self.error = f"{label}: holds no iterations"
            return False
        self._run_id += 1  # updates of a running identification are dropped from now on
        self.worker.cancel()
        self.running = False
        self.identification = None
        self.result = None
        self.error = ""
        self.iterations.set_records(records, observations=obs, follow=True)
        last = records[-1]
        params = ", ".join(f"{n} = {last.mean[j]:.5g} (COV {100 * last.cov[j]:.1f} %)" for j, n in enumerate(last.names))
        kind = "arclength" if "s" in (last.bands or {}) else "amplitude"
        self.status = (f"opened {label}: {len(records)} iteration(s) ({kind} surrogates"
                       f"{f', {len(obs)} observations of {obs.dof}' if obs is not None else ''}). {params}")
        return True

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
        status = pn.pane.Markdown(_esc.bound_markdown(self.param.status), sizing_mode="stretch_width",
                                  styles={"font-size": "12px"}, css_classes=["ident-status"])
        findings = pn.pane.Alert(self.findings, alert_type="warning", visible=bool(self.findings),
                                 sizing_mode="stretch_width", css_classes=["ident-findings"])

        def on_findings(event):
            findings.object = event.new
            findings.visible = bool(event.new)

        self.param.watch(on_findings, "findings")
        it_dl = w.FileDownload(callback=lambda: io.StringIO(self.iterations_csv()), filename="iterations.csv",
                               label="Iterations CSV", color="light", width=105, margin=(5, 3))
        post_dl = w.FileDownload(callback=lambda: io.StringIO(self.posterior_csv()), filename="posterior.csv",
                                 label="Posterior CSV", color="light", width=100, margin=(5, 3))
        rec_dl = w.FileDownload(callback=lambda: io.StringIO(self.records_json()), filename="records.json",
                                label="Records JSON", color="light", width=105, margin=(5, 3),
                                css_classes=["ident-records-download"])
        rec_up = w.FileInput(accept=".json", sizing_mode="stretch_width", css_classes=["ident-records-upload"])
        rec_up.param.watch(lambda e: e.new is not None and self.load_records(e.new, rec_up.filename), "value")
        # (not "seed" in the label: the identification's Seed input is found by that word)
        seed_in = w.IntInput.from_param(self.param.data_seed, label="Pseudo data draw", width=130)
        col_in = w.TextInput.from_param(self.param.columns, label="Column mapping", sizing_mode="stretch_width")
        where_in = w.TextInput.from_param(self.param.where, label="Row filters", sizing_mode="stretch_width")

        def on_source(*_):
            pseudo = self._pseudo_dataset() is not None
            seed_in.visible = pseudo
            col_in.visible = where_in.visible = not pseudo

        self.param.watch(on_source, ["data_source", "model"])
        on_source()
        controls = pn.Column(
            # Run and the exports first: visible without scrolling at 1280 x 800
            pn.Row(run_btn, stop_btn), progress, status, findings, alert,
            pn.Row(it_dl, post_dl, rec_dl),
            pn.pane.Markdown("### Observations"),
            w.Select.from_param(self.param.data_source, label="Data", sizing_mode="stretch_width",
                                css_classes=["ident-source"]),
            seed_in,
            pn.pane.Markdown(f"or upload a CSV (V, amplitude, stability[, frequency_Hz]; up to "
                             f"{MAX_DATA_BYTES // 1024} kB):", styles={"font-size": "12px"}),
            upload,
            col_in,
            where_in,
            pn.pane.Markdown("### Model and prior"),
            w.Select.from_param(self.param.model, label="Model", sizing_mode="stretch_width", css_classes=["ident-model"]),
            pn.Row(w.Select.from_param(self.param.dof, label="DoF", width=100, css_classes=["ident-dof"]),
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
            w.Select.from_param(self.param.features, label="Surrogate features", width=150),
            w.Checkbox.from_param(self.param.use_store, label="reuse stored runs"),
            pn.pane.Markdown(f"open saved iterations (records.json; up to {MAX_RECORDS_BYTES // 1024 ** 2} MB):",
                             styles={"font-size": "12px"}),
            rec_up,
            width=330, sizing_mode=None,
        )
        self._layout = pn.Row(controls, self.iterations, sizing_mode="stretch_width")
        return self._layout

    def close(self):
        self.dispatcher.close()
        self.worker.close()
        self.data_worker.close()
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
        self.candidates = self._default_candidates(source.model if source is not None else "rig-cfg1")
        if source is not None and "sigma" not in params:
            self.sigma = source.sigma
        if source is not None:  # the candidates and sigma_p follow the Identify tab's model
            source.param.watch(self._source_model_changed, "model")

        from bokeh.models import ColumnDataSource, FactorRange
        from bokeh.plotting import figure

        self.src = ColumnDataSource(data={"candidate": [], "log_evidence": [], "quality": []}, name="sel_rank")
        self.fig_ev = figure(width=420, height=220, y_range=FactorRange(), title="Log evidence (higher is better)",
                             tools="save,reset", x_axis_label="log evidence", name="selection_evidence")
        self.fig_ev.hbar(y="candidate", right="log_evidence", left=0, height=0.6, source=self.src, color="#3182bd")
        self.fig_q = figure(width=420, height=220, y_range=self.fig_ev.y_range, title="Quality (lower is better)",
                            tools="save,reset", x_axis_label="sqrt(bias^2 + COV^2)", name="selection_quality")
        self.fig_q.hbar(y="candidate", right="quality", left=0, height=0.6, source=self.src, color="#e6550d")

    @staticmethod
    def _default_candidates(model) -> list:
        try:
            from ..identify.select import DEFAULT_CANDIDATES, _family

            fam = _family(model)
            return list(DEFAULT_CANDIDATES.get(fam, ("ka2ka3", "ka2neg", "ka3ka5")))
        except Exception:  # pragma: no cover - engine without model selection
            return []

    def _source_model_changed(self, event):
        self.candidates = [c for c in self._default_candidates(event.new) if c in self.param.candidates.objects]
        self.sigma = self.source.sigma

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
            self._table.visible = bool(rows)

    def _show_result(self, res, wall):
        self.result = res
        self.set_rows(res.rows())
        names = list(res.results)
        self.param.candidate.objects = names
        self.candidate = res.by_evidence[0] if res.by_evidence else None
        self._candidate_changed()
        what = html.escape(res.describe()) if hasattr(res, "describe") else ""
        notes = " ".join(f"NOTE: {html.escape(n)}" for n in getattr(res, "notes", []))
        self.status = (f"ranked {len(names)} candidates in {wall:.1f} s: by evidence {', '.join(res.by_evidence)}; "
                       f"by quality {', '.join(res.by_quality)}. {what}. {notes}".strip())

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
        try:  # a candidate that does not fit the model is an error now, not a run that never starts
            from ..identify.select import CANDIDATES, check_candidates

            check_candidates(opts["model"], opts["dof"], {c: CANDIDATES[c] for c in opts["candidates"]})
        except FlutterlabError as exc:
            self.error = f"model selection: {exc}"
            return None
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
        self.status = html.escape(f"running model selection over {', '.join(self.candidates)} on model {opts['model']}, "
                                  f"{len(obs)} observations of {opts['dof']} ({obs.source or 'uploaded data'}), "
                                  f"sigma_p {self.sigma:g} m/s, {self.method.upper()} ...")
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
        self._table = w.Tabulator(pd.DataFrame(self.rows), disabled=True, show_index=False, layout="fit_data_table",
                                  sizing_mode="stretch_width", height=160, css_classes=["sel-table"],
                                  visible=bool(self.rows))
        alert = pn.pane.Alert(html.escape(self.error), alert_type="danger", visible=bool(self.error),
                              css_classes=["sel-error"])
        self.param.watch(lambda e: (setattr(alert, "object", html.escape(e.new)), setattr(alert, "visible", bool(e.new))),
                         "error")
        from .plots import placeholder

        for f in (self.fig_ev, self.fig_q):
            f.toolbar.autohide = True
        run_btn = w.Button(label="Rank candidates", color="primary", width=150)
        stop_btn = w.Button(label="Stop", color="danger", width=80)
        run_btn.on_click(lambda e: self.run())
        stop_btn.on_click(lambda e: self.stop())
        labels = ", ".join(f"{k}: {v}" for k, v in self._labels.items())
        self._layout = pn.Column(
            pn.pane.Markdown("### Model selection\nCandidate nonlinearities (pitch forms for the rig and aerofoil "
                             "models, flap-spring forms for tr9) identified on the observations of "
                             "the Identify tab and ranked by TMCMC evidence and by quality (thesis Tables 4.4-4.6). "
                             f"Candidates: {labels}.", sizing_mode="stretch_width"),
            pn.Row(w.CheckBoxGroup.from_param(self.param.candidates, inline=True),
                   w.RadioButtonGroup.from_param(self.param.method),
                   w.FloatInput.from_param(self.param.sigma, label="sigma_p (m/s)", width=110)),
            pn.Row(run_btn, stop_btn),
            pn.pane.Markdown(_esc.bound_markdown(self.param.status), css_classes=["sel-status"],
                             sizing_mode="stretch_width"), alert,
            pn.Row(*(placeholder(f, [self.src], "the ranking appears when the candidates are ranked")
                     for f in (self.fig_ev, self.fig_q))),
            self._table,
            pn.Row(pn.pane.Markdown("#### Iterations of"), w.Select.from_param(self.param.candidate, label="", width=140)),
            self.iterations,
            sizing_mode="stretch_width")
        return self._layout

    def close(self):
        self.dispatcher.close()
        self.worker.close()


_SEEDED_STORES: set = set()
_SEED_LOCK = threading.Lock()


def _seed_shipped_runs(store: str) -> int:
    """Copy the runs shipped with the package (the default TR9 identification's) into the app's run
    store, once per store and process; the executor then reuses them under their own run keys."""
    from ..identify.shipped_runs import seed_store

    with _SEED_LOCK:
        if store in _SEEDED_STORES:
            return 0
        try:
            n = seed_store(store)
        except FlutterlabError:  # a missing or damaged shipped file: the runs are computed instead
            n = 0
        _SEEDED_STORES.add(store)
        return n


def _default_prior(name: str, value: float):
    # thesis Table 5.1 for the rig's stiffnesses; otherwise +-3 |value| around zero
    # TR9: a box around both truth sets of thesis Table 6.2 (-31.32, 590.6) and (-20.04, 379.0) in which
    # every run from the second flutter onset gives a branch
    table = {"Ka2": (-1000.0, 1000.0), "Ka3": (-10000.0, 10000.0), "Kb2": (-40.0, -15.0), "Kb3": (300.0, 800.0)}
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
