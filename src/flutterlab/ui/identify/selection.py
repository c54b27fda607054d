"""The model-selection viewer: candidate nonlinearities ranked by evidence and quality."""

from __future__ import annotations

import time

import numpy as np
import param

from ... import FlutterlabError
from ...defaults import HARMONICS
from ...identify.presets import identification_defaults
from .. import _escape as _esc
from .._worker import Dispatcher, Job, Worker, current_document
from .iterations import IterationViewer
from .setup import BUDGETS

__all__ = ["SelectionViewer"]


class _Stopped(Exception):
    """Raised by the progress callback when the user stops the model selection."""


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
        # not held (see Dispatcher): held, the TR9 arclength iterations made BokehJS fail painting a
        # legend ("Offset is outside the bounds of the DataView"); the placeholders' Bokeh callbacks do
        self.dispatcher = Dispatcher(doc, hold=False)
        self.worker = Worker("flutterlab-selection", threaded=threaded)
        self.rows: list[dict] = []
        self.result = None
        self.iterations = IterationViewer()
        self._layout = None
        self._stop = False
        try:
            from ...identify import CANDIDATES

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
        return list(identification_defaults(model).candidates)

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
        what = res.describe() if hasattr(res, "describe") else ""  # the status pane escapes (bound_markdown)
        notes = " ".join(f"NOTE: {n}" for n in getattr(res, "notes", []))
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
        from ...identify import select_models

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
                    harmonics=int(src.harmonics) if src is not None else HARMONICS, seed=int(src.seed) if src is not None else 1,
                    store=str(src.store_path) if (src is not None and src.use_store) else None)
        try:  # a candidate that does not fit the model is an error now, not a run that never starts
            from ...identify.select import CANDIDATES, check_candidates

            check_candidates(opts["model"], opts["dof"], {c: CANDIDATES[c] for c in opts["candidates"]})
        except FlutterlabError as exc:
            self.error = f"model selection: {exc}"
            return None
        if not self.threaded or (src is not None and src.executor == "thread"):
            from ...execution import SerialExecutor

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
        self.status = (f"running model selection over {', '.join(self.candidates)} on model {opts['model']}, "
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
        alert = _esc.error_alert(self, css_classes=["sel-error"])
        from ..plots import placeholder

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
