"""The continuation explorer: parameters in, live bifurcation / Floquet / time-history plots out.

:class:`Explorer` is a ``param.Parameterized`` viewer.  Its parameters are the inputs of a
continuation (nonlinear parameters of the chosen model, harmonic order, stability method,
speed range) and of the views (DoF, amplitude measure, selected point).  Changing an input
starts a new continuation in the session's worker thread (the running one is cancelled: the
latest change wins); its points stream into the plots in batches through the session's
document.  Changing a view parameter redraws from the stored branch: nothing is recomputed.

Without a server session (tests, notebooks run headless) the work runs inline, so that
``Explorer().run()`` returns with the diagram filled in.
"""

from __future__ import annotations

import csv
import html
import io
import math
import time
from pathlib import Path

import numpy as np
import param

from .. import FlutterlabError
from ..continuation import Continuation
from ..datasets import bristol_cbc, dataset_path
from ..linear import linear_analysis
from . import _escape as _esc
from ._worker import Dispatcher, Job, Worker, current_document
from .picker import DEFAULT_MODEL, ModelPicker
from .plots import (MEASURE_LABELS, PALETTE, ExplorerFigures, branch_columns, locus_columns, multiplier_columns,
                    reconstruct, segments, special_columns, standalone_html)

__all__ = ["Explorer", "rig_observations"]


def rig_data_path() -> Path:
    """The Bristol rig's LCO data file shipped with flutterlab (:mod:`flutterlab.datasets`)."""
    return dataset_path("bristol-cfg1")


def rig_observations(model_name: str, dof: str) -> dict | None:
    """Measured LCO amplitudes of the rig configuration of ``model_name`` (for the overlay): every
    stored point of that configuration (:func:`flutterlab.datasets.bristol_cbc` with ``subset=False``)."""
    if not model_name.startswith("rig-cfg") or model_name[len("rig-cfg"):][:1] not in ("1", "2"):
        return None
    try:
        obs = bristol_cbc(int(model_name[len("rig-cfg")]), dof=dof, subset=False)
    except FlutterlabError:  # no amplitudes of this DoF in the data
        return None
    return {"V": obs.V.tolist(), "y": obs.amplitude.tolist(),
            "stability": ["stable" if st else "unstable" for st in obs.stable]}


class Explorer(param.Parameterized):
    """Continuation explorer for one session (see the module docstring)."""

    harmonics = param.Integer(default=5, bounds=(1, 40), doc="harmonic order H")
    stability = param.Selector(default="hill", objects=["hill", "koopman", "time", "none"],
                               doc="Floquet stability method")
    v_min = param.Number(default=0.0, doc="lowest speed of the branch (m/s)")
    v_max = param.Number(default=22.0, doc="highest speed of the branch (m/s)")
    max_points = param.Integer(default=300, bounds=(2, 5000), doc="point budget of a continuation")
    dof = param.Selector(default="h", objects=["h"], doc="DoF shown on the diagram")
    measure = param.Selector(default="amp", objects=list(MEASURE_LABELS), doc="amplitude measure")
    nonlinear = param.Dict(default={}, doc="values of the model's nonlinear parameters")
    selected = param.Integer(default=-1, doc="index of the selected point of the current branch (-1: none)")
    auto_run = param.Boolean(default=True, doc="rerun when an input changes")
    hover_select = param.Boolean(default=True, doc="hovering a branch point selects it")
    show_data = param.Boolean(default=True, doc="overlay the rig's measured LCOs when available")
    integrate_periods = param.Number(default=10.0, bounds=(0.5, 500), doc="periods integrated on request")
    stream_interval = param.Number(default=0.25, bounds=(0.02, 5.0), doc="seconds between streamed plot updates")
    recheck_method = param.Selector(default="time", objects=["hill", "koopman", "time"],
                                    doc="method for recomputing the selected point's multipliers")

    # outputs (read only)
    status = param.String(default="", doc="what the last run did")
    error = param.String(default="", doc="message of the last failure ('' if none)")
    running = param.Boolean(default=False)
    n_points = param.Integer(default=0)
    generation = param.Integer(default=0, doc="increments when a run's final diagram is drawn")
    flutter_speed = param.Number(default=None, allow_None=True, doc="first flutter speed in range (m/s)")

    def __init__(self, model: str = DEFAULT_MODEL, threaded: bool | None = None, run: bool = True, **params):
        self.picker = ModelPicker(model=model)
        system = self.picker.system
        params.setdefault("nonlinear", dict(system.nonlinear_parameters))
        super().__init__(**params)
        doc = current_document()
        if threaded is None:
            threaded = doc is not None
        self.dispatcher = Dispatcher(doc)
        self.worker = Worker("flutterlab-continuation", threaded=threaded)
        self.aux = Worker("flutterlab-aux", threaded=threaded)
        self.figs = ExplorerFigures()
        self.figs.points.selected.on_change("indices", self._on_bokeh_selection)
        self.branch = None          # the Branch on the plot
        self.points: list = []      # its points as drawn
        self.branch_system = None   # the System it was computed for
        self.branch_label = ""
        self.kept: list[dict] = []
        self.linear = None
        self.integration = None
        self._run_id = 0
        self._t_run = 0.0
        self.last_run_s = float("nan")
        self._layout = None
        self._suspend = False
        self._linear_cache: dict = {}
        self._set_dofs(system)
        self.picker.param.watch(self._on_model, "system")
        self._draw_observations()
        if run:
            if doc is not None:
                # start as soon as the session's page has been sent: the branch is computed while the
                # browser loads the scripts, and is in the document (or streaming) when it connects
                doc.add_next_tick_callback(self.dispatcher._wrap(self.run))
            else:
                self.run()

    # ----------------------------------------------------------------- model
    def _set_dofs(self, system):
        dofs = list(system.dofs)
        self.param.dof.objects = dofs
        if self.dof not in dofs:
            self.dof = dofs[0]

    @property
    def system(self):
        """The chosen model with the current nonlinear parameter values."""
        return self.picker.system.with_parameters(**self.nonlinear)

    def _on_model(self, event):
        system = event.new
        self.error = ""
        self._suspend = True
        try:
            self._set_dofs(system)
            self.nonlinear = dict(system.nonlinear_parameters)
            v_range = _speed_range(system)
            if v_range is not None:
                self.v_min, self.v_max = v_range
        finally:
            self._suspend = False
        self._rebuild_nl_widgets()
        self._draw_observations()
        self.run()

    # ------------------------------------------------------------------- runs
    @param.depends("nonlinear", "harmonics", "stability", "v_min", "v_max", "max_points", watch=True)
    def _inputs_changed(self):
        if self.auto_run and not self._suspend:
            self.run()

    def run(self):
        """Start a continuation with the current inputs (cancels the running one)."""
        try:
            system = self.system
            if not (math.isfinite(self.v_min) and math.isfinite(self.v_max)) or self.v_min >= self.v_max:
                raise FlutterlabError(f"need v_min < v_max, got {self.v_min:g} >= {self.v_max:g} m/s")
            from .. import limits  # the app's strict limits, checked before any work

            A = dict(limits=limits.APP, how=limits.APP_HOW)
            limits.check_system(system, int(self.harmonics), **A)
            limits.check_speed_range(float(self.v_min), float(self.v_max), **A)
            limits.check("continuation_points", int(self.max_points), "max points", **A)
            cont = Continuation(system, int(self.harmonics), self.stability, v_min=float(self.v_min),
                                v_max=float(self.v_max), max_points=int(self.max_points))
        except FlutterlabError as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            self.status = "not run: bad input (the diagram shows the last good result)"
            return None
        self._run_id += 1
        run_id = self._run_id
        label = self._label(system)
        self.error = ""
        self.running = True
        self.status = f"running: {label}"
        self._t_run = time.perf_counter()
        v_lo, v_hi = float(self.v_min), float(self.v_max)
        disp = self.dispatcher
        H, method, n_max = int(self.harmonics), self.stability, int(self.max_points)
        key = (id(self.picker.system), max(v_lo, 0.0), v_hi)
        holder = {"cont": cont}

        disp.hold("branch")  # a run shorter than stream_interval goes to the page in one update

        def work(job):
            # the linear analysis does not depend on the nonlinear parameters: one per model and range
            la = self._linear_cache.get(key)
            if la is None:
                la = linear_analysis(system, max(v_lo, 0.0), v_hi, dv=0.1)
                self._linear_cache = {key: la}
            disp.call(lambda: self._show_linear(run_id, la))
            ons = [c for c in la.flutter if c.direction > 0 and v_lo <= c.V <= v_hi]
            c = Continuation(system, H, method, hopf=min(ons, key=lambda c: c.V) if ons else None,
                             v_min=v_lo, v_max=v_hi, max_points=n_max)
            holder["cont"] = c
            job.on_cancel = c.cancel
            if job.cancelled:
                c.cancel()
            for _ in c:
                disp.throttled("branch", lambda: self._show_branch(run_id, c.branch, system, label, False),
                               self.stream_interval)

        def done():
            c = holder["cont"]
            disp.flush_now("branch", lambda: self._show_branch(run_id, c.branch, system, label, True))

        def failed(msg):
            disp.call(lambda: self._show_error(run_id, msg))

        job = Job(work, "continuation", on_error=failed, on_done=done)
        self.worker.submit(job)
        return job

    def stop(self):
        """Stop the running continuation (its points so far stay on the plot)."""
        self.worker.cancel()

    def wait(self, timeout: float = 120.0) -> bool:
        """Block until background work is done (tests, scripts)."""
        return self.worker.wait(timeout) and self.aux.wait(timeout)

    def _label(self, system) -> str:
        nl = ", ".join(f"{k}={v:.6g}" for k, v in self.nonlinear.items())
        return f"{system.name} ({nl}) H={self.harmonics} {self.stability}"

    # -------------------------------------------------------- page updates
    def _show_linear(self, run_id, la):
        if run_id != self._run_id:
            return
        self.linear = la
        self.figs.locus.data = locus_columns(la.locus)
        ons = la.onsets
        if ons:
            c = min(ons, key=lambda c: c.V)
            self.flutter_speed = float(c.V)
            self.figs.set_flutter(c.V, c.frequency_hz)
        else:
            self.flutter_speed = None
            self.figs.set_flutter(None)

    def _show_branch(self, run_id, branch, system, label, final):
        if run_id != self._run_id:
            return
        pts = list(branch.points)
        if not pts and not final:
            return
        if pts:
            self.branch, self.points, self.branch_system, self.branch_label = branch, pts, system, label
            self._draw_branch()
        self.n_points = len(pts)
        if final:
            self.running = False
            self.last_run_s = time.perf_counter() - self._t_run
            if pts:
                st = branch.status if branch.status != "running" else "stopped by an error"
                self.status = f"{st}: {branch.message} - {len(pts)} points in {branch.wall_time_s:.2f} s ({label})"
                if branch.status == "failed":
                    self.error = f"continuation failed: {branch.message} (the points found so far are shown)"
                # the diagram goes first; the selected point's plots follow in the next update
                def select():
                    if run_id != self._run_id:
                        return
                    if not (0 <= self.selected < len(self.points)):
                        self.selected = len(self.points) - 1
                    else:
                        self._draw_selected()
                self.dispatcher.call(select)
            elif not self.error:
                self.status = f"{branch.status}: {branch.message}"
            self.generation += 1
        else:
            self.status = f"running: {len(pts)} points, V = {pts[-1].V:.4f} m/s ({label})"
        self.figs.run.data = {"generation": [self.generation], "label": [label], "final": [bool(final)],
                              "n": [len(pts)]}

    def _show_error(self, run_id, msg):
        if run_id != self._run_id:
            return
        self.error = msg
        self.running = False
        self.status = "failed (the diagram shows the last good result)"

    # ---------------------------------------------------------------- drawing
    def _unit(self, system=None):
        system = system or self.picker.system
        return system.units.get(self.dof, "") if getattr(system, "units", None) else ""

    def _draw_branch(self):
        if not self.points or self.branch is None or self.dof not in self.branch.dofs:
            return  # (a branch of another model stays as drawn until the new model's arrives)
        cols = branch_columns(self.points, self.branch.dofs, self.dof, self.measure)
        segs = segments(cols["V"], cols["y"], cols["stability"])
        spec = special_columns(self.branch, self.branch.dofs, self.dof, self.measure, self.points)
        self.figs.set_branch(cols, segs, spec)
        self.figs.set_axis_labels(self.dof, self.measure, self._unit(self.branch_system))
        self.figs.bifurcation.title.text = f"Bifurcation diagram: {self.branch_label}"

    def _draw_kept(self):
        ks = {"xs": [], "ys": [], "color": [], "label": []}
        ku = {"xs": [], "ys": [], "color": [], "label": []}
        for k in self.kept:
            if self.dof not in k["branch"].dofs:
                continue
            cols = branch_columns(k["points"], k["branch"].dofs, self.dof, self.measure)
            segs = segments(cols["V"], cols["y"], cols["stability"])
            for name, tgt in (("stable", ks), ("unknown", ks), ("unstable", ku)):
                for xs, ys in zip(segs[name]["xs"], segs[name]["ys"]):
                    tgt["xs"].append(xs)
                    tgt["ys"].append(ys)
                    tgt["color"].append(k["color"])
                    tgt["label"].append(k["label"])
        self.figs.set_kept(ks, ku)

    def _draw_observations(self):
        obs = rig_observations(self.picker.model, self.dof) if self.show_data else None
        if obs is None or self.measure not in ("amp", "a1", "max"):
            self.figs.observations.data = {"V": [], "y": [], "stability": []}
            self.figs.r_obs.visible = False
        else:
            self.figs.observations.data = obs
            self.figs.r_obs.visible = True

    @param.depends("dof", "measure", "show_data", watch=True)
    def _view_changed(self):
        self._draw_branch()
        self._draw_kept()
        self._draw_observations()
        self._draw_selected()
        self.figs.th_int.data = {"t": [], "x": []}
        self.integration = None

    @param.depends("hover_select", watch=True)
    def _hover_changed(self):
        self.figs.set_hover_select(self.hover_select)

    # -------------------------------------------------------------- selection
    def _on_bokeh_selection(self, attr, old, new):
        if new:
            i = int(new[0])
            if i != self.selected:
                self.selected = i

    @property
    def selected_point(self):
        if 0 <= self.selected < len(self.points):
            return self.points[self.selected]
        return None

    @param.depends("selected", watch=True)
    def _selection_changed(self):
        self._draw_selected()

    def _draw_selected(self):
        pt = self.selected_point
        figs = self.figs
        figs.mult_other.data = {"re": [], "im": [], "mod": [], "which": []}
        figs.th_int.data = {"t": [], "x": []}
        if pt is None or self.dof not in self.branch.dofs:
            figs.mult.data = {"re": [], "im": [], "mod": [], "which": []}
            figs.th_rec.data = {"t": [], "x": []}
            return
        if list(figs.points.selected.indices) != [self.selected]:
            figs.points.selected.indices = [self.selected]
        figs.mult.data = multiplier_columns(pt.floquet)
        figs.th_rec.data = reconstruct(pt, self.branch.dofs, self.dof, n=128)
        st = "n/a" if pt.stable is None else ("stable" if pt.stable else "unstable")
        figs.floquet.title.text = f"Floquet multipliers at V = {pt.V:.4f} m/s ({st})"
        figs.time_history.title.text = (f"LCO at V = {pt.V:.4f} m/s, f = {pt.frequency_hz:.4f} Hz "
                                        f"(point {self.selected}, {pt.kind})")

    # ---------------------------------------------------- on-request checks
    def integrate_selected(self):
        """Time-integrate the selected LCO from its reconstructed initial state (background)."""
        pt, system = self.selected_point, self.branch_system
        if pt is None or self.dof not in self.branch.dofs:
            self.error = "select a branch point first"
            return None
        from ..timedomain import simulate

        periods = float(self.integrate_periods)
        dof, dofs, sel = self.dof, self.branch.dofs, self.selected
        disp = self.dispatcher

        def work(job):
            th = simulate(system, pt.V, pt.initial_state(), periods * pt.period, dt_out=pt.period / 100)
            j = list(dofs).index(dof)
            data = {"t": th.t.tolist(), "x": th.X[:, len(dofs) + j].tolist()}

            def show():
                if self.selected != sel or self.dof != dof:
                    return
                self.integration = th
                self.figs.th_int.data = data
                amp = th.amplitude(dof)
                self.status = (f"time integration over {periods:g} periods at V = {pt.V:.4f} m/s: half peak-to-peak "
                               f"of {dof} over the last 15 % = {amp:.6g} (HBM: {pt.measures['amp'][j]:.6g})"
                               + (" - diverged" if th.diverged else ""))
            disp.call(show)

        def failed(msg):
            disp.call(lambda: setattr(self, "error", f"time integration failed: {msg}"))

        self.status = f"integrating {periods:g} periods at V = {pt.V:.4f} m/s ..."
        return self.aux.submit(Job(work, "integration", on_error=failed))

    def recheck_selected(self):
        """Recompute the selected point's multipliers with ``recheck_method`` (background)."""
        pt, system = self.selected_point, self.branch_system
        if pt is None:
            self.error = "select a branch point first"
            return None
        from ..stability import point_stability

        method, H, sel = self.recheck_method, self.branch.harmonics, self.selected
        disp = self.dispatcher

        def work(job):
            fl = point_stability(system, pt, H, method)
            data = multiplier_columns(fl)

            def show():
                if self.selected != sel:
                    return
                self.figs.mult_other.data = data
                self.status = (f"{method} multipliers at V = {pt.V:.4f} m/s: mu_max = {fl.mu_max:.6f} "
                               f"(branch: {pt.mu_max:.6f} by {self.branch.stability})")
            disp.call(show)

        def failed(msg):
            disp.call(lambda: setattr(self, "error", f"stability recomputation failed: {msg}"))

        return self.aux.submit(Job(work, "recheck", on_error=failed))

    # --------------------------------------------------------------- compare
    def keep(self):
        """Keep the current branch on the axes for comparison."""
        if self.branch is None or not self.points:
            return
        color = PALETTE[len(self.kept) % len(PALETTE)]
        self.kept.append({"branch": self.branch, "points": list(self.points), "label": self.branch_label,
                          "color": color})
        self._draw_kept()
        self.status = f"kept {len(self.kept)} branch(es) for comparison"

    def clear_kept(self):
        self.kept = []
        self._draw_kept()

    # ---------------------------------------------------------------- export
    def branches_csv(self) -> str:
        """CSV of the current and the kept branches (the columns of ``branch.csv`` plus ``branch``)."""
        entries = ([{"branch": self.branch, "points": self.points, "label": self.branch_label}] if self.points else [])
        entries += self.kept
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
                w.writerow([e["label"]] + [_fmt(table[k][i]) for k in keys])
        return out.getvalue()

    def html(self) -> str:
        """The plots with their current data as a standalone HTML page (resources inlined)."""
        return standalone_html(self.figs, title=f"flutterlab: {self.branch_label}")

    # --------------------------------------------------------------- widgets
    def _rebuild_nl_widgets(self):
        if self._layout is None:
            return
        self._nl_box.objects = self._nl_widgets()

    def _nl_widgets(self):
        import panel as pn

        system = self.picker.system
        out = []
        for k, v in system.nonlinear_parameters.items():
            unit = system.units.get(k, "") if getattr(system, "units", None) else ""
            span = 2 * abs(v) if v != 0 else 1.0
            name = _esc.text(f"{k} ({unit})" if unit else k)  # a user string: escaped, never a raw CSS class
            w = pn.widgets.EditableFloatSlider(label=name, value=float(self.nonlinear.get(k, v)),
                                               start=float(v - span), end=float(v + span), step=float(span / 1000),
                                               format="0[.]00000", sizing_mode="stretch_width",
                                               css_classes=[_esc.css_class("nl", k)])

            def on_change(event, k=k):
                if event.new is None:
                    return
                d = dict(self.nonlinear)
                d[k] = float(event.new)
                self.nonlinear = d

            w.param.watch(on_change, "value")
            out.append(w)
        if not out:
            out.append(pn.pane.Markdown("_this model has no nonlinear parameters_"))
        return out

    def controls(self):
        import panel as pn

        self.__panel__()
        return self._controls

    def __panel__(self):
        import panel as pn

        if self._layout is not None:
            return self._layout
        self._nl_box = pn.Column(*self._nl_widgets(), sizing_mode="stretch_width")
        run_btn = pn.widgets.Button(label="Run", color="primary", width=80)
        stop_btn = pn.widgets.Button(label="Stop", color="danger", width=80)
        keep_btn = pn.widgets.Button(label="Keep branch", width=110)
        clear_btn = pn.widgets.Button(label="Clear kept", width=100)
        run_btn.on_click(lambda e: self.run())
        stop_btn.on_click(lambda e: self.stop())
        keep_btn.on_click(lambda e: self.keep())
        clear_btn.on_click(lambda e: self.clear_kept())
        integ_btn = pn.widgets.Button(label="Check by time integration", width=200)
        integ_btn.on_click(lambda e: self.integrate_selected())
        recheck_btn = pn.widgets.Button(label="Recompute multipliers", width=170)
        recheck_btn.on_click(lambda e: self.recheck_selected())

        progress = pn.indicators.Progress(active=False, value=0, width=290, height=10, bar_color="primary",
                                          margin=(0, 10))

        def on_running(event):  # no visibility toggling: it would re-lay out the page on every run
            progress.value = -1 if event.new else 0
            progress.active = event.new

        self.param.watch(on_running, "running")
        status = pn.pane.Markdown(_esc.bound_markdown(self.param.status), sizing_mode="stretch_width",
                                  styles={"font-size": "12px"}, css_classes=["run-status"])
        alert = pn.pane.Alert(html.escape(self.error), alert_type="danger", visible=bool(self.error), sizing_mode="stretch_width",
                              css_classes=["run-error"])

        def on_error(event):
            alert.object = html.escape(event.new)
            alert.visible = bool(event.new)

        self.param.watch(on_error, "error")

        csv_dl = pn.widgets.FileDownload(callback=lambda: io.StringIO(self.branches_csv()), filename="branches.csv",
                                         label="Branches CSV", color="light", width=130)
        html_dl = pn.widgets.FileDownload(callback=lambda: io.StringIO(self.html()), filename="flutterlab_plots.html",
                                          label="Plots HTML", color="light", width=120)
        png_btn = pn.widgets.Button(label="Diagram PNG", color="light", width=120)
        png_btn.js_on_click(args={"tool": self.figs.save_tool("bifurcation")}, code="tool.do.emit(undefined)")

        w = pn.widgets
        inputs = pn.Column(
            w.IntInput.from_param(self.param.harmonics, label="Harmonics H", width=120),
            w.RadioButtonGroup.from_param(self.param.stability, label="Stability", color="default"),
            pn.Row(w.FloatInput.from_param(self.param.v_min, label="V min (m/s)", width=110),
                   w.FloatInput.from_param(self.param.v_max, label="V max (m/s)", width=110)),
            w.IntInput.from_param(self.param.max_points, label="Max points", width=120),
            sizing_mode="stretch_width",
        )
        view = pn.Column(
            pn.Row(w.Select.from_param(self.param.dof, label="DoF", width=110),
                   w.Select.from_param(self.param.measure, label="Measure", width=140)),
            w.Checkbox.from_param(self.param.hover_select, label="hover selects a point"),
            w.Checkbox.from_param(self.param.show_data, label="show measured LCOs (rig)"),
            w.Checkbox.from_param(self.param.auto_run, label="rerun on every change"),
        )
        self._controls = pn.Column(
            pn.pane.Markdown("### Model"), self.picker.widgets(),
            pn.pane.Markdown("### Nonlinear parameters"), self._nl_box,
            pn.pane.Markdown("### Continuation"), inputs,
            pn.Row(run_btn, stop_btn), progress, status, alert,
            pn.pane.Markdown("### View"), view,
            pn.Row(keep_btn, clear_btn),
            pn.pane.Markdown("### Export"), pn.Row(csv_dl, html_dl), png_btn,
            width=330, sizing_mode=None,
        )
        sel_slider = w.IntInput.from_param(self.param.selected, label="Selected point", width=120)
        B = pn.pane.Bokeh
        plots = pn.Column(
            pn.Row(B(self.figs.bifurcation), pn.Column(B(self.figs.floquet), B(self.figs.mu_max))),
            pn.Row(sel_slider, w.Select.from_param(self.param.recheck_method, label="method", width=100),
                   pn.Column(pn.Spacer(height=18), recheck_btn),
                   w.FloatInput.from_param(self.param.integrate_periods, label="periods", width=90),
                   pn.Column(pn.Spacer(height=18), integ_btn)),
            pn.Tabs(("Time history", B(self.figs.time_history)),
                    ("Root locus", pn.param.ParamFunction(lambda: pn.Row(B(self.figs.locus_damping),
                                                                          B(self.figs.locus_frequency)), lazy=True)),
                    dynamic=True),
        )
        self._layout = pn.Row(self._controls, plots, sizing_mode="stretch_width")
        return self._layout

    def close(self):
        """End the session's work (called when the browser tab closes)."""
        self.dispatcher.close()
        self.worker.close()
        self.aux.close()


def _speed_range(system, v_top: float = 400.0):
    """A speed range holding the model's first flutter onset: (0, 1.25 V_f), or None if none below v_top."""
    try:
        la = linear_analysis(system, 0.0, v_top, dv=0.5)
    except FlutterlabError:
        return None
    ons = [c.V for c in la.flutter if c.direction > 0]
    if not ons:
        return None
    vf = min(ons)
    top = 1.25 * vf
    mag = 10 ** math.floor(math.log10(top))
    return 0.0, float(math.ceil(top / (mag / 2)) * (mag / 2))


def _fmt(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v
