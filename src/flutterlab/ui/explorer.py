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

import io
import math
import time
from pathlib import Path

import param

from .. import FlutterlabError, datasets
from ..continuation import Continuation
from ..defaults import HARMONICS, HARMONICS_BOUNDS
from ..linear import linear_analysis
from . import _escape as _esc
from ._worker import Dispatcher, Job, Worker, current_document, page_update
from .controls import checked_input, dof_tooltip, nonlinear_sliders, onsets_html
from .export import branches_csv, render_branch
from .picker import DEFAULT_MODEL, ModelPicker, default_speed_range, describe_system
from .plots import (MEASURE_LABELS, PALETTE, ExplorerFigures, SpeedUnits,
                    branches_columns, kept_columns, locus_columns, multiplier_columns, reconstruct)

__all__ = ["Explorer", "rig_observations"]


def rig_data_path() -> Path:
    """The Bristol rig's LCO data file shipped with flutterlab (:mod:`flutterlab.datasets`)."""
    return datasets.dataset_path("bristol-cfg1")


def rig_observations(model_name: str, dof: str) -> dict | None:
    """Measured LCO amplitudes of ``model_name`` for the overlay: every stored point of its dataset
    (:func:`flutterlab.datasets.for_model`, all rows); None without measurements of ``dof``."""
    names = datasets.for_model(model_name, subset=False)
    try:
        obs = datasets.load(names[0], dof=dof) if names else None
    except FlutterlabError:  # no amplitudes of this DoF in the data
        return None
    if obs is None:
        return None
    return {"V": obs.V.tolist(), "y": obs.amplitude.tolist(),
            "stability": ["stable" if st else "unstable" for st in obs.stable]}


class Explorer(param.Parameterized):
    """Continuation explorer for one session (see the module docstring)."""

    harmonics = param.Integer(default=HARMONICS, bounds=HARMONICS_BOUNDS, doc="harmonic order H")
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
    restart_direction = param.Selector(default="growing amplitude", objects=["growing amplitude", "shrinking amplitude"],
                                       doc="direction of a branch continued from the selected point")
    follow = param.Selector(default="every onset", objects=["every onset", "lowest onset"],
                            doc="continue from every flutter onset in the speed range, or from the lowest only")
    integrate_periods = param.Number(default=10.0, bounds=(0.5, 500), doc="periods integrated on request")
    stream_interval = param.Number(default=0.25, bounds=(0.02, 5.0), doc="seconds between streamed plot updates")
    selection_info = param.String(default="Selected: none (hover or tap a point of the diagram)",
                                  doc="which point is selected, in words (read only)")
    recheck_method = param.Selector(default="time", objects=["hill", "koopman", "time"],
                                    doc="method for recomputing the selected point's multipliers")

    # outputs (read only)
    status = param.String(default="", doc="what the last run did")
    error = param.String(default="", doc="message of the last failure ('' if none)")
    running = param.Boolean(default=False)
    n_points = param.Integer(default=0)
    generation = param.Integer(default=0, doc="increments when a run's final diagram is drawn")
    flutter_speed = param.Number(default=None, allow_None=True, doc="first flutter speed in range (m/s)")
    onsets = param.List(default=[], doc="flutter onsets in the speed range: [(V m/s, f Hz), ...] (read only)")

    def __init__(self, model: str = DEFAULT_MODEL, threaded: bool | None = None, run: bool = True, **params):
        self.picker = ModelPicker(model=model)
        system = self.picker.system
        params.setdefault("nonlinear", dict(system.nonlinear_parameters))
        if model != DEFAULT_MODEL and "v_min" not in params and "v_max" not in params:
            v_range = default_speed_range(system)  # a range holding the model's flutter onset
            if v_range is not None:
                params["v_min"], params["v_max"] = v_range
        dof = params.pop("dof", None)
        super().__init__(**params)
        doc = current_document()
        if threaded is None:
            threaded = doc is not None
        self.dispatcher = Dispatcher(doc)
        self.worker = Worker("flutterlab-continuation", threaded=threaded)
        self.aux = Worker("flutterlab-aux", threaded=threaded)
        self._integration_id = 0  # the latest time integration of the selected point (integrate_selected)
        self.figs = ExplorerFigures()
        self.figs.set_units(SpeedUnits.of(system))  # speed/frequency labels from the model's unit table
        # a click in the diagram (Bokeh calls back outside Panel): handled as a page update, so that what
        # it changes reaches the browser through the one channel (see Dispatcher.wrap)
        self.figs.points.selected.on_change(
            "indices", lambda attr, old, new: self.dispatcher.wrap(lambda: self._on_bokeh_selection(attr, old, new))())
        self.branch = None          # the Branch from the lowest onset (the first of ``branches``)
        self.branches: list = []    # every Branch of the run, one per flutter onset followed
        self.points: list = []      # the points of every branch as drawn (``selected`` indexes them)
        self._point_branch: list = []  # branch index of each point
        self._branch_points: list = []  # the points of each branch as drawn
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
        if dof in self.param.dof.objects:
            self.dof = dof
        self.picker.param.watch(self._on_model, "system")
        self._describe_model()  # (values given to the constructor, e.g. from a link)
        self._draw_observations()
        if run:
            if doc is not None:
                # start when the browser has loaded the page (Panel's onload): changes made to the
                # document before the browser is connected can be lost on the way (seen: the TR9 page
                # got the swap of the placeholder for the diagram, but not the diagram's renderers,
                # "reference pNNNN isn't known", and the diagram never appeared); a client that never
                # says it has loaded (a plain Bokeh client) still gets its branch after 60 s (10 s was too
                # short on a loaded machine: the fallback fired while Chromium was still loading the page,
                # with the same lost references, once in a full test run at 66 % of a core)
                import panel as pn

                started = []

                def start():
                    if not started:
                        started.append(True)
                        self.run()

                pn.state.onload(self.dispatcher.wrap(start))
                doc.add_timeout_callback(self.dispatcher.wrap(start), 60000)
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

    @property
    def speed_units(self) -> SpeedUnits:
        """Speed and frequency labels of the chosen model (its ``unit_table``: SI or nondimensional)."""
        return SpeedUnits.of(self.picker.system)

    def _on_model(self, event):
        system = event.new
        self.error = ""
        self.figs.set_units(SpeedUnits.of(system))
        self._relabel_speed_inputs()
        self._suspend = True
        try:
            self._set_dofs(system)
            self.nonlinear = dict(system.nonlinear_parameters)
            v_range = default_speed_range(system)
            if v_range is not None:
                self.v_min, self.v_max = v_range
        finally:
            self._suspend = False
        self._rebuild_nl_widgets()
        self._draw_observations()
        self.run()

    @param.depends("nonlinear", watch=True)
    def _describe_model(self):
        # the model line shows the values in use, not the preset's
        try:
            self.picker.info = describe_system(self.system)
        except FlutterlabError:
            pass

    # ------------------------------------------------------------------- runs
    @param.depends("nonlinear", "harmonics", "stability", "v_min", "v_max", "max_points", "follow", watch=True)
    def _inputs_changed(self):
        if self.auto_run and not self._suspend:
            self.run()

    def run(self):
        """Start a continuation with the current inputs (cancels the running one)."""
        try:
            system = self.system
            if not (math.isfinite(self.v_min) and math.isfinite(self.v_max)) or self.v_min >= self.v_max:
                raise FlutterlabError(f"need v_min < v_max, got {self.v_min:g} >= {self.speed_units.speed(self.v_max, 'g')}")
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
        holder = {"cont": None, "branches": []}
        follow = self.follow
        del cont

        disp.hold("branch")  # a run shorter than stream_interval goes to the page in one update

        def work(job):
            # the linear analysis does not depend on the nonlinear parameters: one per model and range
            la = self._linear_cache.get(key)
            if la is None:
                la = linear_analysis(system, max(v_lo, 0.0), v_hi, dv=0.1)
                self._linear_cache = {key: la}
            disp.call(lambda: self._show_linear(run_id, la))
            ons = sorted((c for c in la.onsets if v_lo <= c.V <= v_hi), key=lambda c: c.V)
            if follow == "lowest onset":
                ons = ons[:1]
            done_branches = holder["branches"]
            # one branch per onset, lowest first (the first one is on the page soonest); each with its own
            # point budget.  A failure of a later branch keeps the earlier ones.
            for k, onset in enumerate(ons or [None]):
                c = Continuation(system, H, method, hopf=onset, v_min=v_lo, v_max=v_hi, max_points=n_max)
                holder["cont"] = c
                job.on_cancel = c.cancel
                if job.cancelled:
                    c.cancel()
                try:
                    for _ in c:
                        bs = done_branches + [c.branch]
                        disp.throttled("branch", lambda bs=bs: self._show_branch(run_id, bs, system, label, False),
                                       self.stream_interval)
                except FlutterlabError:
                    if not done_branches:
                        raise
                    c.branch.status, c.branch.message = "failed", f"branch {k + 1} failed to start"
                done_branches.append(c.branch)
                if c.branch.status == "cancelled" or job.cancelled:
                    break

        def done():
            bs = holder["branches"] or ([holder["cont"].branch] if holder.get("cont") is not None else [])
            disp.flush_now("branch", lambda: self._show_branch(run_id, bs, system, label, True))

        def failed(msg):
            disp.call(lambda: self._show_error(run_id, msg))

        job = Job(work, "continuation", on_error=failed, on_done=done)
        self.worker.submit(job)
        return job

    def continue_selected(self, direction: int | None = None):
        """Continue a new branch from the selected point of the diagram (as AUTO's restart from a point).

        The picked LCO is converged again for the current model and inputs (parameters, H, method;
        :class:`flutterlab.continuation.RestartedContinuation`) with its first-harmonic amplitude
        fixed, then followed in V towards growing (``direction=+1``) or shrinking (``-1``) amplitude
        (default: :attr:`restart_direction`).  The new branch is drawn beside the others in its own colour.
        """
        from ..continuation.restart import RestartedContinuation

        pt = self.selected_point
        if pt is None:
            self.error = "pick a point of the diagram first (hover or tap it, or type its number)"
            return None
        if direction is None:
            direction = 1 if self.restart_direction == "growing amplitude" else -1
        k = self._point_branch[self.selected] if self.selected < len(self._point_branch) else 0
        src_branch = self.branches[k]
        index = self.selected - sum(len(ps) for ps in self._branch_points[:k])
        try:
            system = self.system
            from .. import limits

            A = dict(limits=limits.APP, how=limits.APP_HOW)
            limits.check_system(system, int(self.harmonics), **A)
            limits.check("continuation_points", int(self.max_points), "max points", **A)
            cont = RestartedContinuation(system, src_branch, int(index), int(self.harmonics), self.stability,
                                         direction=int(direction), v_min=float(self.v_min), v_max=float(self.v_max),
                                         max_points=int(self.max_points))
        except FlutterlabError as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            return None
        self._run_id += 1
        run_id = self._run_id
        kept = list(zip(self.branches, self._branch_points))
        su = self.speed_units
        label = (f"{self._label(system)} from point {self.selected + 1} ({su.eq(pt.V, '.4g')}, "
                 f"{'growing' if direction > 0 else 'shrinking'} amplitude)")
        self.error = ""
        self.running = True
        self.status = f"running: {label}"
        self._t_run = time.perf_counter()
        disp = self.dispatcher
        disp.hold("branch")

        def work(job):
            job.on_cancel = cont.cancel
            for _ in cont:
                bs = [b for b, _ in kept] + [cont.branch]
                disp.throttled("branch", lambda bs=bs: self._show_branch(run_id, bs, system, label, False),
                               self.stream_interval)

        def done():
            bs = [b for b, _ in kept] + [cont.branch]
            disp.flush_now("branch", lambda: self._show_branch(run_id, bs, system, label, True))

        def failed(msg):
            disp.call(lambda: self._show_error(run_id, msg))

        job = Job(work, "restart", on_error=failed, on_done=done)
        self.worker.submit(job)
        return job

    def stop(self):
        """Stop the running continuation (its points so far stay on the plot) and a time integration or stability
        recomputation of the selected point."""
        self.worker.cancel()
        self.aux.cancel()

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
        self.figs.locus.data = locus_columns(la.locus, hz=self.speed_units.hz)
        ons = sorted(la.onsets, key=lambda c: c.V)
        self.onsets = [(float(c.V), float(c.frequency_hz)) for c in ons]
        self.flutter_speed = self.onsets[0][0] if ons else None
        self.figs.set_onsets(self.onsets)

    def _show_branch(self, run_id, branches, system, label, final):
        if run_id != self._run_id:
            return
        if not isinstance(branches, (list, tuple)):
            branches = [branches]
        branches = [b for b in branches if b is not None]
        snap = [(b, list(b.points)) for b in branches]
        pts = [p for _, ps in snap for p in ps]
        if not pts and not final:
            return
        if pts:
            self.branches = [b for b, _ in snap]
            self._branch_points = [ps for _, ps in snap]
            self.branch = self.branches[0]
            self.points = pts
            self._point_branch = [k for k, (_, ps) in enumerate(snap) for _ in ps]
            self.branch_system, self.branch_label = system, label
            self._draw_branch()
        self.n_points = len(pts)
        branch = snap[-1][0] if snap else None
        if final:
            self.running = False
            self.last_run_s = time.perf_counter() - self._t_run
            if pts:
                st = branch.status if branch.status != "running" else "stopped by an error"
                wall = sum(b.wall_time_s for b, _ in snap)
                nb = len(snap)
                what = (f"{len(pts)} points in {wall:.2f} s" if nb == 1 else
                        f"{nb} branches, {len(pts)} points in {wall:.2f} s")
                self.status = f"{st}: {branch.message} - {what} ({label})"
                failed = [k + 1 for k, (b, _) in enumerate(snap) if b.status == "failed"]
                if failed:
                    msgs = "; ".join(f"branch {k}: {snap[k - 1][0].message}" for k in failed)
                    self.error = f"continuation failed: {msgs} (the points found so far are shown)"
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
            self.status = f"running: {len(pts)} points, {self.speed_units.eq(pts[-1].V)} ({label})"
        self.figs.run.data = {"generation": [self.generation], "label": [label], "final": [bool(final)],
                              "n": [len(pts)], "branches": [len(snap)]}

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
        cols = branches_columns(list(zip(self.branches, self._branch_points)), self.dof, self.measure)
        self.figs.set_branches(cols)
        self.figs.set_axis_labels(self.dof, self.measure, self._unit(self.branch_system))
        nb = len(self.branches)
        self.figs.bifurcation.title.text = (f"Bifurcation diagram, {self.branch.model}" +
                                            (f": {nb} branches" if nb > 1 else ""))

    def _draw_kept(self):
        self.figs.set_kept(*kept_columns(self.kept, self.dof, self.measure))

    def _draw_observations(self):
        obs = rig_observations(self.picker.model, self.dof) if self.show_data else None
        if obs is None or self.measure not in ("amp", "a1", "max"):
            self.figs.observations.data = {"V": [], "y": [], "stability": []}
            self.figs.r_obs.visible = False
        else:
            self.figs.observations.data = obs
            self.figs.r_obs.visible = True
        self.figs.refresh_legends()

    @property
    def has_observations(self) -> bool:
        """Whether measured LCOs exist for the chosen model (the overlay is offered only then)."""
        return rig_observations(self.picker.model, self.dof) is not None

    @param.depends("dof", "measure", "show_data", watch=True)
    @page_update
    def _view_changed(self):
        self._draw_branch()
        self._draw_kept()
        self._draw_observations()
        self._draw_selected()
        self.figs.th_int.data = {"t": [], "x": []}
        self.integration = None

    @param.depends("hover_select", watch=True)
    @page_update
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
    @page_update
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
            self.selection_info = "Selected: none (hover or tap a point of the diagram)"
            figs.refresh_legends()
            return
        if list(figs.points.selected.indices) != [self.selected]:
            figs.points.selected.indices = [self.selected]
        figs.mult.data = multiplier_columns(pt.floquet)
        figs.th_rec.data = reconstruct(pt, self.branch.dofs, self.dof, n=128)
        st = "stability not computed" if pt.stable is None else ("stable" if pt.stable else "unstable")
        su = self.speed_units
        figs.floquet.title.text = f"Floquet, {su.eq(pt.V, '.2f')}: {st}"
        k = self._point_branch[self.selected] if self.selected < len(self._point_branch) else 0
        figs.time_history.title.text = (f"LCO at {su.eq(pt.V)}, {su.freq(pt.omega)}, {st} "
                                        f"(branch {k + 1})")
        kinds = {"regular": "a continuation point", "fold": "a fold (turning point)",
                 "stability-change": "a change of stability", "hopf-start": "the first point next to the Hopf point",
                 "restart": "the point a branch was continued from"}
        self.selection_info = (f"Selected: point {self.selected + 1} of {len(self.points)} (branch {k + 1}, "
                               f"{kinds.get(pt.kind, pt.kind)}); {su.eq(pt.V)}, {su.freq(pt.omega)}, "
                               f"mu_max = {pt.mu_max:.4f}, {st}")
        figs.refresh_legends()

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
        self._integration_id += 1  # the newest integration speaks
        token = self._integration_id

        def work(job):
            try:
                th = simulate(system, pt.V, pt.initial_state(), periods * pt.period, dt_out=pt.period / 100,
                              cancel=lambda: job.cancelled)
            except FlutterlabError:
                if job.cancelled:  # Stop, or a newer integration: not an error
                    if token == self._integration_id:
                        disp.call(lambda: setattr(self, "status", "time integration stopped"))
                    return
                raise
            j = list(dofs).index(dof)
            data = {"t": th.t.tolist(), "x": th.X[:, len(dofs) + j].tolist()}

            def show():
                if self.selected != sel or self.dof != dof:
                    return
                self.integration = th
                self.figs.th_int.data = data
                self.figs.refresh_legends()
                amp = th.amplitude(dof)
                self.status = (f"time integration over {periods:g} periods at {self.speed_units.eq(pt.V)}: half peak-to-peak "
                               f"of {dof} over the last 15 % = {amp:.6g} (HBM: {pt.measures['amp'][j]:.6g})"
                               + (" - diverged" if th.diverged else ""))
            disp.call(show)

        def failed(msg):
            if token == self._integration_id:  # a newer integration's messages are the page's
                disp.call(lambda: setattr(self, "error", f"time integration failed: {msg}"))

        self.status = f"integrating {periods:g} periods at {self.speed_units.eq(pt.V)} ..."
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
                self.figs.refresh_legends()
                self.status = (f"{method} multipliers at {self.speed_units.eq(pt.V)}: mu_max = {fl.mu_max:.6f} "
                               f"(branch: {pt.mu_max:.6f} by {self.branch.stability})")
            disp.call(show)

        def failed(msg):
            disp.call(lambda: setattr(self, "error", f"stability recomputation failed: {msg}"))

        return self.aux.submit(Job(work, "recheck", on_error=failed))

    # --------------------------------------------------------------- compare
    def keep(self):
        """Keep the current branches on the axes for comparison (legend: their parameters)."""
        if self.branch is None or not self.points:
            return
        nl = ", ".join(f"{k}={v:.4g}" for k, v in (self.branch_system.nonlinear_parameters or {}).items())
        nb = len(self.branches)
        for k, (b, ps) in enumerate(zip(self.branches, self._branch_points)):
            color = PALETTE[len(self.kept) % len(PALETTE)]
            tag = f" b{k + 1}" if nb > 1 else ""
            self.kept.append({"branch": b, "points": list(ps), "color": color,
                              "label": f"kept: {nl + ', ' if nl else ''}H={b.harmonics}{tag}",
                              "full_label": self.branch_label + (f" branch {k + 1}" if nb > 1 else "")})
        self._draw_kept()
        self.status = f"kept {len(self.kept)} branch(es) for comparison"

    def clear_kept(self):
        self.kept = []
        self._draw_kept()

    # ---------------------------------------------------------------- export
    def branches_csv(self) -> str:
        """CSV of the current and the kept branches (the columns of ``branch.csv`` plus ``branch``)."""
        nb = len(self.branches)
        entries = [{"branch": b, "points": ps, "label": self.branch_label + (f" branch {k + 1}" if nb > 1 else "")}
                   for k, (b, ps) in enumerate(zip(self.branches, self._branch_points))] if self.points else []
        entries += [{**k, "label": k.get("full_label", k["label"])} for k in self.kept]
        return branches_csv(entries)

    def export_branch(self):
        """The branch the export draws: the selected point's branch (the first when nothing is selected)."""
        if not self.branches or not self.points:
            raise FlutterlabError("nothing to export yet: run a continuation first")
        k = self._point_branch[self.selected] if 0 <= self.selected < len(self._point_branch) else 0
        return k, self.branches[k]

    def _render(self, kind: str, **kw):
        """The CLI's figure of the exported branch (:mod:`flutterlab.figures`), as bytes of ``kind`` (png/html)."""
        k, br = self.export_branch()
        return render_branch(br, k, kind, **kw)

    def _export_or_note(self, kind):
        try:
            return self.png() if kind == "png" else self.html()
        except FlutterlabError as exc:
            self.error = f"export: {exc}"
            return b"" if kind == "png" else ""

    def png(self, width_px: int = 1800) -> bytes:
        """PNG (``width_px`` wide, the CLI's ``flutterlab plot`` figure) of the exported branch's diagram."""
        return self._render("png", width_px=int(width_px))

    def html(self) -> str:
        """The CLI's standalone HTML figure (resources inlined, works offline) of the exported branch."""
        return self._render("html").decode("utf-8")

    # --------------------------------------------------------------- widgets
    def _rebuild_nl_widgets(self):
        if self._layout is None:
            return
        self._nl_box.objects = self._nl_widgets()

    def _nl_widgets(self):
        return nonlinear_sliders(self.picker.system, self.nonlinear, self._set_nonlinear,
                                 on_error=lambda msg: setattr(self, "error", msg))

    def _set_nonlinear(self, name: str, value: float):
        self.nonlinear = {**self.nonlinear, name: value}

    def _dof_tip(self):
        return dof_tooltip(self.picker.system, self.dof, self.measure)

    def _relabel_speed_inputs(self):
        su = self.speed_units
        for w, lo in zip(getattr(self, "_speed_inputs", ()), ("min", "max")):
            w.label = f"{su.symbol} {lo}" + (f" [{su.unit}]" if su.unit else "")

    def _onsets_html(self):
        return onsets_html(self.onsets, self.speed_units)

    def controls(self):
        self.__panel__()
        return self._controls

    def __panel__(self):
        import panel as pn

        if self._layout is not None:
            return self._layout
        self._nl_box = pn.Column(*self._nl_widgets(), sizing_mode="stretch_width")
        run_btn = pn.widgets.Button(label="Run", color="primary", width=70)
        stop_btn = pn.widgets.Button(label="Stop", color="danger", width=70)
        keep_btn = pn.widgets.Button(label="Keep branches", width=120)
        clear_btn = pn.widgets.Button(label="Clear kept", width=100)
        run_btn.on_click(lambda e: self.run())
        stop_btn.on_click(lambda e: self.stop())
        keep_btn.on_click(lambda e: self.keep())
        clear_btn.on_click(lambda e: self.clear_kept())
        integ_btn = pn.widgets.Button(label="Check by time integration", width=190)
        integ_btn.on_click(lambda e: self.integrate_selected())
        recheck_btn = pn.widgets.Button(label="Recompute multipliers", width=170)
        recheck_btn.on_click(lambda e: self.recheck_selected())
        restart_btn = pn.widgets.Button(label="Continue from this point", width=180, css_classes=["restart-btn"],
                                        description="a new branch from the selected LCO, with the current inputs")
        restart_btn.on_click(lambda e: self.continue_selected())

        progress = pn.indicators.Progress(active=False, value=0, width=290, height=8, bar_color="primary",
                                          margin=(0, 10))

        def on_running(event):  # no visibility toggling: it would re-lay out the page on every run
            progress.value = -1 if event.new else 0
            progress.active = event.new

        self.param.watch(on_running, "running")
        status = pn.pane.Markdown(_esc.bound_markdown(self.param.status), sizing_mode="stretch_width",
                                  styles={"font-size": "12px"}, css_classes=["run-status"], margin=(0, 10))
        alert = _esc.error_alert(self, sizing_mode="stretch_width", css_classes=["run-error"])

        csv_dl = pn.widgets.FileDownload(callback=lambda: io.StringIO(self.branches_csv()), filename="branches.csv",
                                         label="Branches CSV", color="light", width=100, margin=(5, 3))
        # the same figures as `flutterlab plot` (flutterlab.figures), of the selected point's branch
        html_dl = pn.widgets.FileDownload(callback=lambda: io.StringIO(self._export_or_note("html")),
                                          filename="flutterlab_plots.html", label="Plots HTML", color="light",
                                          width=88, margin=(5, 3))
        png_btn = pn.widgets.FileDownload(callback=lambda: io.BytesIO(self._export_or_note("png")),
                                          filename="bifurcation.png", label="Diagram PNG", color="light", width=100,
                                          margin=(5, 3))

        w = pn.widgets
        report = lambda msg: setattr(self, "error", msg)  # noqa: E731 - a refused typed number is said, not ignored
        vmin_in = checked_input(self, "v_min", "V min [m/s]", 90, report)
        vmax_in = checked_input(self, "v_max", "V max [m/s]", 90, report)
        self._speed_inputs = (vmin_in, vmax_in)
        self._relabel_speed_inputs()
        inputs = pn.Column(
            pn.Row(checked_input(self, "harmonics", "Harmonics H", 95, report, integer=True),
                   vmin_in, vmax_in),
            pn.Row(w.RadioButtonGroup.from_param(self.param.stability, label="Stability", color="default",
                                                 width=200),
                   checked_input(self, "max_points", "Max points", 85, report, integer=True)),
            w.RadioButtonGroup.from_param(self.param.follow, label="Branches", color="default", width=290,
                                          css_classes=["follow"]),
            sizing_mode="stretch_width",
        )
        dof_tip = pn.widgets.TooltipIcon(value=self._dof_tip(), margin=(22, 0, 0, 0))
        self.param.watch(lambda e: setattr(dof_tip, "value", self._dof_tip()), ["dof", "measure"])
        show_data = w.Checkbox.from_param(self.param.show_data, label="show measured LCOs (rig)",
                                          visible=self.has_observations)
        self.picker.param.watch(lambda e: setattr(show_data, "visible", self.has_observations), "system")
        view = pn.Column(
            pn.Row(w.Select.from_param(self.param.dof, label="DoF", width=110),
                   w.Select.from_param(self.param.measure, label="Measure", width=140), dof_tip),
            w.Checkbox.from_param(self.param.hover_select, label="hover selects a point"),
            show_data,
            w.Checkbox.from_param(self.param.auto_run, label="rerun on every change"),
        )
        onsets = pn.pane.HTML(self._onsets_html(), sizing_mode="stretch_width", css_classes=["onsets"],
                              styles={"font-size": "12px"}, margin=(0, 10))
        self.param.watch(lambda e: setattr(onsets, "object", self._onsets_html()), "onsets")
        H = lambda t: pn.pane.HTML(f"<b>{t}</b>", margin=(6, 10, 0, 10))  # noqa: E731
        # Run, Stop and the exports first: visible without scrolling at 1280 x 800
        self._controls = pn.Column(
            pn.Row(run_btn, stop_btn, pn.Spacer(width=6), keep_btn, css_classes=["run-row"]),
            pn.Row(pn.Spacer(width=7), csv_dl, html_dl, png_btn, css_classes=["export-row"]),
            progress, status, alert,
            H("Model"), self.picker.widgets(),
            H("Nonlinear parameters"), self._nl_box,
            H("Continuation"), inputs, onsets,
            H("View"), view, clear_btn,
            width=330, sizing_mode=None, css_classes=["fl-controls"],
        )
        sel_input = w.IntInput.from_param(self.param.selected, label="Selected point", width=110)
        sel_info = pn.pane.Markdown(_esc.bound_markdown(self.param.selection_info), styles={"font-size": "12px"}, sizing_mode="stretch_width",
                                    css_classes=["sel-info"], margin=(0, 10))
        from .plots import placeholder

        f = self.figs
        # a figure goes to the page with its first data (no empty frame, no "could not set initial ranges")
        P = lambda fig, srcs, text, **kw: placeholder(fig, srcs, text, **kw)  # noqa: E731
        plots = pn.Column(
            pn.Row(P(f.bifurcation, [f.points], "the branches appear as they are computed", sizing_mode="stretch_width"),
                   pn.Column(P(f.floquet, [f.mult], "multipliers of the selected point"),
                             P(f.mu_max, [f.points], "largest multiplier along the branches"), width=310),
                   sizing_mode="stretch_width"),
            pn.Row(sel_input, w.Select.from_param(self.param.recheck_method, label="method", width=90),
                   pn.Column(pn.Spacer(height=18), recheck_btn),
                   checked_input(self, "integrate_periods", "periods", 80, report),
                   pn.Column(pn.Spacer(height=18), integ_btn)),
            pn.Row(w.Select.from_param(self.param.restart_direction, label="new branch towards", width=160),
                   pn.Column(pn.Spacer(height=18), restart_btn)),
            sel_info,
            pn.Tabs(("Time history", P(f.time_history, [f.th_rec], "the selected LCO over two periods",
                                       sizing_mode="stretch_width")),
                    ("Root locus", pn.param.ParamFunction(lambda: pn.Row(
                        P(f.locus_damping, [f.locus], "eigenvalues of the linear system", sizing_mode="stretch_width"),
                        P(f.locus_frequency, [f.locus], "eigenvalues of the linear system", sizing_mode="stretch_width"),
                        sizing_mode="stretch_width"), lazy=True)),
                    dynamic=True, sizing_mode="stretch_width"),
            sizing_mode="stretch_width",
        )
        self._layout = pn.Row(self._controls, plots, sizing_mode="stretch_width")
        return self._layout

    def close(self):
        """End the session's work (called when the browser tab closes)."""
        self.dispatcher.close()
        self.worker.close()
        self.aux.close()
