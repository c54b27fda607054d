"""The Boundaries pane: fold and Hopf curves in (p, V), Bautin and cusp points, the current parameter.

:class:`BoundariesViewer` computes, in the session's worker thread, the Hopf curve (flutter
boundary V_F(p), coloured by the criticality of the Hopf point from l1) and the fold curve
(LCO onset on a subcritical branch) of the Explore pane's model in the chosen parameter p, with
:func:`flutterlab.boundaries.hopf_curve` and :class:`flutterlab.boundaries.FoldCurveContinuation`.
Bautin and cusp points are marked and labelled; a vertical line marks the model's current value
of p.  Clicking (or :meth:`show_point`) a point of a curve sets p in the Explore pane to that value
(for a nonlinear coefficient through its nonlinear parameters; for a physical parameter through
the rebuilt model) so that it recomputes and shows the branch there.

Without a server session the work runs inline (tests, notebooks).
"""

from __future__ import annotations

import math

import numpy as np
import param

from .. import FlutterlabError
from ..boundaries import FoldCurveContinuation, HopfCurveContinuation
from ..defaults import HARMONICS, HARMONICS_BOUNDS
from . import _escape as _esc
from ._worker import Dispatcher, Job, Worker, current_document
from .controls import checked_input

__all__ = ["BoundariesViewer", "curve_columns"]

FOLD_COLOR = "#d62728"
HOPF_SUB = "#ff7f0e"
HOPF_SUPER = "#1f77b4"
SPECIAL_COLOR = "#2ca02c"
MAX_POINTS = 2000
#: speed step (m/s) of the linear scan that finds the Hopf point: the speed_steps limit counts v_max / this
HOPF_SCAN_STEP = 0.05


def curve_columns(curve) -> dict:
    """Plot columns of a :class:`flutterlab.boundaries.BoundaryCurve`: i, p, V, omega, kind, crit."""
    n = len(curve.points)
    return {"i": np.arange(n), "p": curve.p, "V": curve.V, "omega": curve.omega,
            "kind": [q.kind for q in curve.points], "crit": [q.criticality or "" for q in curve.points]}


def _special_columns(specials, param_name) -> dict:
    sp = [s for s in specials if param_name in s and "V" in s]
    return {"p": [float(s[param_name]) for s in sp], "V": [float(s["V"]) for s in sp],
            "label": [f"{s['kind']} ({float(s[param_name]):.5g}, {float(s['V']):.4f} m/s)" for s in sp]}  # Bokeh: plain text


class BoundariesViewer(param.Parameterized):
    """Two-parameter boundaries of the Explore pane's model (see the module docstring)."""

    parameter = param.Selector(default=None, objects=[], doc="model parameter p continued with V")
    p_from = param.Number(default=0.0, doc="start value of p")
    p_to = param.Number(default=1.0, doc="end value of p")
    harmonics = param.Integer(default=HARMONICS, bounds=HARMONICS_BOUNDS, doc="harmonics of the fold curve")
    fold_index = param.Integer(default=0, bounds=(0, 20), doc="fold of the start branch (0-based)")
    max_points = param.Integer(default=300, bounds=(2, MAX_POINTS), doc="point budget of each curve")
    v_max = param.Number(default=60.0, doc="highest speed (m/s)")
    compute_fold = param.Boolean(default=True, doc="also continue the fold curve")

    status = param.String(default="")
    error = param.String(default="")
    running = param.Boolean(default=False)
    generation = param.Integer(default=0, doc="increments when curves are drawn")

    onset_status = param.String(default="", doc="summary of the last onset distribution")

    def __init__(self, explorer, threaded: bool | None = None, on_show=None, identification=None, **params):
        self.explorer = explorer
        self.on_show = on_show
        self.identification = identification  # callable -> an IdentificationResult (or a viewer with .result)
        self.onset = None
        self._onset_fig = None
        super().__init__(**params)
        doc = current_document()
        if threaded is None:
            threaded = doc is not None
        self.dispatcher = Dispatcher(doc)
        self.worker = Worker("flutterlab-boundaries", threaded=threaded)
        self.fold = None
        self.hopf = None
        self._layout = None
        self._fig = None
        self._sources = None
        self._marker = None
        self._model_name = None
        self._job_kind = None  # "boundaries" or "onset": what a Stop stops
        self._set_model(explorer.system)
        self.param.watch(self._on_range, ["parameter", "p_from", "p_to"])
        explorer.picker.param.watch(lambda e: self._set_model(self.explorer.system), "system")

    # -------------------------------------------------------------- model
    def _set_model(self, system):
        if system.name == self._model_name and self.parameter in system.parameters:
            return  # the same model rebuilt at another parameter value (a clicked curve point): keep the range
        self._model_name = system.name
        names = sorted(system.parameters)
        self.param.parameter.objects = names
        nl = list(system.nonlinear_parameters)
        pick = self.parameter if self.parameter in names else (nl[-1] if nl else names[0])
        p0 = float(system.parameters[pick])
        self.param.update(parameter=pick, p_from=p0, p_to=2.0 * p0 if p0 != 0 else 1.0)
        self.v_max = max(float(self.explorer.v_max) * 2.0, 1.0)

    def _on_range(self, *events):
        """A new parameter resets the range to (current, 2 x current) unless the range came with it."""
        names = {e.name for e in events}
        if "parameter" not in names or names & {"p_from", "p_to"} or self.parameter is None:
            return
        p0 = float(self.explorer.system.parameters[self.parameter])
        self.param.update(p_from=p0, p_to=2.0 * p0 if p0 != 0 else 1.0)

    @property
    def current_value(self) -> float:
        return float(self.explorer.system.parameters[self.parameter])

    # --------------------------------------------------------------- runs
    def run(self):
        """Compute the Hopf curve and (when asked) the fold curve in the worker; errors go to ``error``."""
        try:
            for nm in ("p_from", "p_to", "v_max"):
                v = getattr(self, nm)
                if v is None or not math.isfinite(v):
                    raise FlutterlabError(f"{nm} must be a finite number, got {v!r}")
            if self.p_from == self.p_to:
                raise FlutterlabError("p from and p to must differ")
            system = self.explorer.system
            name = self.parameter
            if name not in system.parameters:
                raise FlutterlabError(f"unknown parameter {name!r}")
            start_sys = system.with_parameters(**{name: self.p_from})
            from .. import limits  # the app's strict limits, checked before any work (as the Explore pane's)

            A = dict(limits=limits.APP, how=limits.APP_HOW)
            limits.check_system(start_sys, int(self.harmonics) if self.compute_fold else None, **A)
            limits.check_speed_range(0.0, float(self.v_max), step=HOPF_SCAN_STEP, **A)
            if not self.v_max > 0:
                raise FlutterlabError(f"V max must be > 0 m/s, got {self.v_max:g}")
        except FlutterlabError as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            return None
        self.error = ""
        self.running = True
        self.status = f"computing the boundaries in {name} ..."
        p_from, p_to, H, K, n_max, v_max = (float(self.p_from), float(self.p_to), int(self.harmonics),
                                            int(self.fold_index), int(self.max_points), float(self.v_max))
        want_fold = bool(self.compute_fold)
        holder = {}

        def work(job):
            hc = HopfCurveContinuation(start_sys, name, p_from, p_to, v_max=v_max, max_points=n_max,
                                       cancel=lambda: job.cancelled).run()
            fc = None
            fold_msg = ""
            if want_fold and not job.cancelled:
                try:
                    cont = FoldCurveContinuation(start_sys, name, p_from, p_to, H, fold_index=K, max_points=n_max,
                                                 v_max=v_max)
                    holder["cont"] = cont
                    job.on_cancel = cont.cancel
                    fc = cont.run()
                except FlutterlabError as exc:
                    fold_msg = f"no fold curve: {exc}"
            if job.cancelled:  # Stop: the curves drawn before stay (a cut-off curve does not replace them)
                return
            self.dispatcher.call(lambda: self._show(hc, fc, fold_msg))

        def failed(msg):
            self.dispatcher.call(lambda: self._fail(msg))

        self._job_kind = "boundaries"
        self.worker.submit(Job(work, name="boundaries", on_error=failed))
        return True

    def wait(self, timeout: float = 120.0) -> bool:
        return self.worker.wait(timeout)

    def stop(self):
        """Stop the curves (or the onset distribution) being computed; what was drawn before stays."""
        self.worker.cancel()
        if self.running:
            self.running = False
            if self._job_kind == "onset":
                self.onset_status = "onset distribution stopped (the plot shows the last result)"
            else:
                self.status = "stopped (the plot shows the last result)"

    def _fail(self, msg):
        self.running = False
        self.error = str(msg)
        self.status = "failed (the plot shows the last good result)"

    def _show(self, hc, fc, fold_msg):
        self.hopf, self.fold = hc, fc
        self.running = False
        parts = [f"Hopf curve: {len(hc)} points, {hc.status}"]
        if fc is not None:
            parts.append(f"fold curve: {len(fc)} points, {fc.status} ({fc.message})")
        elif fold_msg:
            parts.append(fold_msg)
        self.status = "; ".join(parts)
        self._draw()
        self.generation += 1

    # ------------------------------------------------------------- figure
    def special_points(self) -> list:
        out = []
        for cv in (self.hopf, self.fold):
            if cv is not None:
                out.extend(cv.special_points)
        return out

    def _ensure_figure(self):
        if self._fig is not None:
            return
        from bokeh.models import ColumnDataSource, LabelSet, Span, HoverTool
        from bokeh.plotting import figure

        fig = figure(height=420, width=640, tools="pan,wheel_zoom,box_zoom,reset,save,tap",
                     x_axis_label="parameter", y_axis_label="wind speed V (m/s)",
                     title="stability boundaries")
        src = {k: ColumnDataSource({"i": [], "p": [], "V": [], "omega": [], "kind": [], "crit": []})
               for k in ("fold", "hopf_sub", "hopf_super")}
        spec = ColumnDataSource({"p": [], "V": [], "label": []})
        fig.line("p", "V", source=src["fold"], color=FOLD_COLOR, line_width=2, legend_label="fold curve (LCO onset)")
        pts = fig.scatter("p", "V", source=src["fold"], color=FOLD_COLOR, size=5)
        fig.scatter("p", "V", source=src["hopf_sub"], color=HOPF_SUB, size=5, legend_label="Hopf, subcritical")
        fig.scatter("p", "V", source=src["hopf_super"], color=HOPF_SUPER, size=5, legend_label="Hopf, supercritical")
        fig.scatter("p", "V", source=spec, marker="diamond", color=SPECIAL_COLOR, size=12,
                    legend_label="Bautin / cusp")
        fig.add_layout(LabelSet(x="p", y="V", text="label", source=spec, x_offset=6, y_offset=6,
                                text_font_size="10px"))
        marker = Span(location=0.0, dimension="height", line_color="#555555", line_dash="dashed", line_width=1)
        fig.add_layout(marker)
        fig.add_tools(HoverTool(tooltips=[("p", "@p"), ("V", "@V m/s"), ("kind", "@kind"), ("", "@crit")]))
        fig.legend.location = "top_left"
        fig.legend.label_text_font_size = "9px"
        for key, s in src.items():
            # a click (Bokeh calls back outside Panel) is handled as a page update (see Dispatcher.wrap)
            s.selected.on_change("indices", lambda attr, old, new, key=key: self.dispatcher.wrap(
                lambda: self._on_tap(key, new))())
        self._fig, self._sources, self._spec, self._marker = fig, src, spec, marker
        self._fold_glyph = pts

    def _draw(self):
        self._ensure_figure()
        name = self.parameter
        self._fig.xaxis.axis_label = name
        empty = {"i": [], "p": [], "V": [], "omega": [], "kind": [], "crit": []}
        self._sources["fold"].data = curve_columns(self.fold) if self.fold is not None else dict(empty)
        if self.hopf is not None:
            cols = curve_columns(self.hopf)
            for key, word in (("hopf_sub", "subcritical"), ("hopf_super", "supercritical")):
                mask = [c == word for c in cols["crit"]]
                self._sources[key].data = {k: (np.asarray(v)[mask] if isinstance(v, np.ndarray) else
                                               [x for x, m in zip(v, mask) if m]) for k, v in cols.items()}
        self._spec.data = _special_columns(self.special_points(), name)
        try:
            self._marker.location = self.current_value
        except (KeyError, TypeError):
            pass

    # ------------------------------------------------------------- clicks
    def _on_tap(self, key, indices):
        if not indices:
            return
        data = self._sources[key].data
        i = int(indices[0])
        if i < len(data["p"]):
            self.show_value(float(data["p"][i]), float(data["V"][i]))

    def show_point(self, curve: str, index: int):
        """Show in the Explore pane the branch at the parameter value of point ``index`` of ``curve``
        (``"fold"`` or ``"hopf"``)."""
        cv = self.fold if curve == "fold" else self.hopf
        if cv is None or not 0 <= int(index) < len(cv.points):
            self.error = f"no point {int(index)} on the {curve} curve"
            return
        q = cv.points[int(index)]
        self.show_value(q.p, q.V)

    def show_value(self, p: float, V: float | None = None):
        ex = self.explorer
        name = self.parameter
        try:
            upd = {}
            if V is not None and math.isfinite(V) and V > ex.v_max:
                upd["v_max"] = float(math.ceil(1.25 * V))
            if name in ex.system.nonlinear_parameters:
                nl = dict(ex.nonlinear)
                nl[name] = float(p)
                upd["nonlinear"] = nl
                ex.param.update(**upd)
            else:  # a physical parameter: the Explore pane takes the rebuilt model
                if upd:
                    ex.v_max = upd["v_max"]
                ex.picker.system = ex.picker.system.with_parameters(**{name: float(p)})
        except FlutterlabError as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            return
        if self._marker is not None:
            self._marker.location = float(p)
        if self.on_show is not None:
            self.on_show()

    # ------------------------------------------------------------- onset
    def _identification_result(self):
        src = self.identification() if callable(self.identification) else self.identification
        return getattr(src, "result", src)

    def run_onset(self, n_draws: int = 1000, max_design: int = 30, seed: int = 1):
        """Distribution of the LCO onset speed over the last identification's posterior (worker thread)."""
        from ..identify.onset import onset_distribution
        from ..models import get_model

        res = self._identification_result()
        post = getattr(res, "posterior", None)
        if post is None or post.samples.shape[0] == 0:
            self.error = "no identification result yet: run one in the Identify tab first"
            return None
        try:
            system = get_model(res.model) if isinstance(res.model, str) and res.model else self.explorer.system
        except FlutterlabError:
            system = self.explorer.system
        st = getattr(res, "settings", {}) or {}
        H = int(st.get("harmonics") or self.harmonics)
        v_max = float(st.get("v_max") or self.v_max)
        names, samples, weights = tuple(post.names or res.names), post.samples, post.weights
        self.error = ""
        self.running = True
        self.onset_status = "computing the onset distribution ..."

        def work(job):
            try:
                od = onset_distribution(system, names, samples, weights, harmonics=H, n_draws=n_draws,
                                        max_design=max_design, v_max=v_max, rng=seed, cancel=lambda: job.cancelled)
            except FlutterlabError:
                if job.cancelled:  # Stop (which says so itself): not an error, the last plot stays
                    return
                raise
            self.dispatcher.call(lambda: self._show_onset(od))

        def failed(msg):
            self.dispatcher.call(lambda: self._fail(msg))

        self._job_kind = "onset"
        self.worker.submit(Job(work, name="onset", on_error=failed))
        return True

    def _ensure_onset_figure(self):
        if self._onset_fig is not None:
            return
        from bokeh.models import ColumnDataSource
        from bokeh.plotting import figure

        fig = figure(height=300, width=640, tools="pan,wheel_zoom,box_zoom,reset,save",
                     x_axis_label="wind speed V (m/s)", y_axis_label="probability", title="LCO onset after identification")
        self._onset_src = ColumnDataSource({"V": [], "cdf": [], "lo": [], "hi": [], "fl": []})
        fig.varea("V", "lo", "hi", source=self._onset_src, fill_color=FOLD_COLOR, fill_alpha=0.2,
                  legend_label="surrogate band (+-2 sigma)")
        fig.line("V", "cdf", source=self._onset_src, color=FOLD_COLOR, line_width=2, legend_label="P(onset < V)")
        fig.line("V", "fl", source=self._onset_src, color=HOPF_SUPER, line_width=2, line_dash="dashed",
                 legend_label="P(flutter speed < V)")
        fig.legend.location = "top_left"
        fig.legend.label_text_font_size = "9px"
        self._onset_fig = fig

    def _show_onset(self, od):
        self.onset = od
        self.running = False
        self._ensure_onset_figure()
        self._onset_src.data = {"V": od.V, "cdf": od.cdf_onset, "lo": od.cdf_onset_lower, "hi": od.cdf_onset_upper,
                                "fl": od.cdf_flutter}
        s = od.summary()
        on = s["onset_speed"]
        txt = (f"onset speed {on['mean']:.4g} m/s (95 % {on['ci95'][0]:.4g} to {on['ci95'][1]:.4g}); "
               f"P(subcritical) = {s['p_subcritical']:.3g}; {od.message}") if on["mean"] is not None else od.message
        if od.notes:
            txt += " | " + " | ".join(od.notes)
        self.onset_status = txt
        self.generation += 1

    # -------------------------------------------------------------- page
    def __panel__(self):
        import panel as pn

        if self._layout is not None:
            return self._layout
        self._ensure_figure()
        w = pn.widgets
        run_btn = w.Button(label="Compute boundaries", color="primary", width=170)
        run_btn.on_click(lambda e: self.run())
        stop_btn = w.Button(label="Stop", color="danger", width=70)
        stop_btn.on_click(lambda e: self.stop())
        alert = _esc.error_alert(self, sizing_mode="stretch_width")
        report = lambda msg: setattr(self, "error", msg)  # noqa: E731 - a refused typed number is said, not ignored
        status = pn.pane.Markdown(_esc.bound_markdown(self.param.status), styles={"font-size": "12px"})
        controls = pn.Column(
            pn.pane.Markdown("### Boundaries in (p, V)"),
            w.Select.from_param(self.param.parameter, label="parameter p", width=160),
            pn.Row(checked_input(self, "p_from", "p from", 110, report),
                   checked_input(self, "p_to", "p to", 110, report)),
            pn.Row(checked_input(self, "harmonics", "Harmonics H", 110, report, integer=True),
                   checked_input(self, "fold_index", "fold index", 90, report, integer=True)),
            pn.Row(checked_input(self, "max_points", "Max points", 110, report, integer=True),
                   checked_input(self, "v_max", "V max (m/s)", 110, report)),
            w.Checkbox.from_param(self.param.compute_fold, label="fold curve too"),
            pn.Row(run_btn, stop_btn), status, alert,
            pn.pane.Markdown("Click a point of a curve to see the branch there in the Explore tab."),
            width=330,
        )
        self._ensure_onset_figure()
        onset_btn = w.Button(label="Onset distribution (last identification)", width=300)
        onset_btn.on_click(lambda e: self.run_onset())
        onset_status = pn.pane.Markdown(_esc.bound_markdown(self.param.onset_status), styles={"font-size": "12px"})
        controls.extend([pn.pane.Markdown("### Probabilistic onset"), onset_btn, onset_status])
        self._layout = pn.Row(controls, pn.Column(pn.pane.Bokeh(self._fig), pn.pane.Bokeh(self._onset_fig)),
                              sizing_mode="stretch_width")
        return self._layout

    def close(self):
        self.worker.close()
        if hasattr(self.dispatcher, "close"):
            self.dispatcher.close()
