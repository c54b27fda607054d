"""The set-up viewer: observations, model, prior and scheme in; an identification run in the worker thread out."""

from __future__ import annotations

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

from ... import FlutterlabError, datasets, get_model, list_presets
from ...defaults import HARMONICS, HARMONICS_BOUNDS
from ...identify.presets import DEFAULT_SIGMA, default_values, identification_defaults, uses_arclength
from ...namevalue import parse_pairs
from .. import _escape as _esc
from .._worker import Dispatcher, Job, Worker, current_document
from .iterations import IterationViewer
from .records import findings_markdown, records_json, records_table
from .tr9data import tr9_cached, tr9_observations

__all__ = ["IdentifyViewer", "MAX_DATA_BYTES", "MAX_RECORDS_BYTES", "BUDGETS", "ARCLENGTH_BUDGETS", "MODEL_SETTINGS",
           "TR9_SOURCES"]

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

# the model knowledge (per-model settings, sigma_p, harmonics, data sources, priors) is the engine's:
# flutterlab.identify.presets; the shipped files' columns are flutterlab.datasets'
#: settings every identification of a model needs (user ``settings`` override them; IdentificationDefaults.settings)
MODEL_SETTINGS = {m: identification_defaults(m).settings() for m in list_presets()
                  if identification_defaults(m).settings()}
_QUANTITY_LABELS = {"tip_deflection": "tip deflection"}


def _pseudo_sources(model: str) -> dict:
    """Data-source label -> pseudo dataset of ``model`` (flutterlab.identify.pseudo.tr9_pseudo_data for tr9)."""
    return {f"{str(model).upper()} pseudo data {d} ({_QUANTITY_LABELS.get(q, q)})": d
            for d, q in identification_defaults(model).pseudo_data.items()}


def _dataset_sources(model: str) -> dict:
    """Data-source label -> shipped dataset (flutterlab.datasets) of ``model``'s observations."""
    return {f"rig data, configuration {datasets.get_dataset(n).where['config']}": n
            for n in identification_defaults(model).datasets}


def _mapping_text(mapping: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in mapping.items())


def _file_columns(dof: str, name: str) -> str:
    """The column mapping of the shipped file of dataset ``name`` for ``dof`` (as text; a DoF the file
    holds no amplitude of reads the pitch column, as the app always did)."""
    return _mapping_text(datasets.columns(dof if dof == "h" else "alpha", name))


def _dataset_sigmas() -> set:
    """sigma_p (m/s) of the shipped datasets (the rig: 0.6 cfg 1, 0.85 cfg 2)."""
    return {ds.sigma for ds in datasets.DATASETS.values()}


#: data sources of the tr9 model: label -> dataset of flutterlab.identify.pseudo.tr9_pseudo_data
TR9_SOURCES = _pseudo_sources("tr9")


def _too_large(label: str, size: int, limit: int, what: str) -> str:
    """The message for an upload over its size limit (kB below 1 MB, else MB)."""
    if limit < 1024 ** 2:
        return f"{label}: file is {size / 1024:.0f} kB, larger than the limit of {limit // 1024} kB for {what}"
    return f"{label}: file is {size / 1024 ** 2:.1f} MB, larger than the limit of {limit // 1024 ** 2} MB for {what}"


def _record_mismatch(records) -> str:
    """What is inconsistent in opened records (names against the shapes of their arrays), or ""."""
    if any(tuple(q.names) != tuple(records[0].names) for q in records):
        return "the iterations name different parameters"
    for i, r in enumerate(records, 1):
        d = len(r.names)
        if d == 0:
            return f"iteration {i} names no parameters"
        shapes = {"mean": np.shape(r.mean), "std": np.shape(r.std), "prior_lower": np.shape(r.prior_lower),
                  "prior_upper": np.shape(r.prior_upper), "ci95_low": np.shape(r.ci95_low),
                  "ci95_high": np.shape(r.ci95_high)}
        for k, sh in shapes.items():
            if sh != (d,):
                return f"iteration {i}: {k} has shape {sh}, its names {d} parameter(s)"
        for k in ("theta_train", "theta_validation"):
            sh = np.shape(getattr(r, k))
            if len(sh) != 2 or sh[1] != d:
                return f"iteration {i}: {k} has shape {sh}, not (n, {d})"
        post = r.posterior
        if post is None or np.ndim(post.samples) != 2 or post.samples.shape[1] != d:
            return f"iteration {i}: the posterior's samples do not have {d} column(s)"
    return ""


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
    harmonics = param.Integer(default=HARMONICS, bounds=HARMONICS_BOUNDS)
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
                                             "rng of flutterlab.identify.pseudo.tr9_pseudo_data")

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
        # not held (see Dispatcher): held, the TR9 arclength iterations made BokehJS fail painting a
        # legend ("Offset is outside the bounds of the DataView"); the placeholders' Bokeh callbacks do
        self.dispatcher = Dispatcher(doc, hold=False)
        self.worker = Worker("flutterlab-identify", threaded=threaded)
        # pseudo data have their own lane: generating them neither waits for nor cancels an identification
        self.data_worker = Worker("flutterlab-identify-data", threaded=threaded)
        self.iterations = IterationViewer()
        self.identification = None
        self.result = None
        self._uploaded_path: Path | None = None
        self._upload_label = ""  # the uploaded observation file's name as the user gave it (shown in messages)
        self._n_uploads = 0
        self._tmpdir = tempfile.mkdtemp(prefix="flutterlab-ui-")
        # one store shared by the server's sessions (runs are reused); FLUTTERLAB_APP_STORE overrides it
        # (default: the user's cache folder, owner-only; never a predictable path in the shared /tmp)
        if store_path is None and not os.environ.get("FLUTTERLAB_APP_STORE"):
            from ...execution import default_store_path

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
        return list(_pseudo_sources(model) or _dataset_sources(model)) + ["upload"]

    def _pseudo_dataset(self):
        """The TR9 dataset (1 or 2) of the current source, or None."""
        return _pseudo_sources(self.model).get(self.data_source)

    def _dataset(self):
        """The shipped dataset (flutterlab.datasets) of the current source, or None."""
        return _dataset_sources(self.model).get(self.data_source)

    def _set_dofs(self, system=None):
        """DoF choices: the dataset's quantity for TR9 pseudo data, else the model's DoFs (and the
        wing-tip deflection of models with wing bending ``q1``)."""
        ds = self._pseudo_dataset()
        if ds is not None:
            choices = [identification_defaults(self.model).pseudo_data[ds]]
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
        defaults = identification_defaults(self.model)
        units = getattr(system, "units", None) or {}
        self.iterations.units.update({d: units[d] for d in system.dofs if d in units and len(units[d]) <= 4})
        names = list(system.nonlinear_parameters)
        self.param.params.objects = names
        self.params = [n for n in self.params if n in names] or names
        prior = {}
        for n in names:
            prior[n] = tuple(self.prior.get(n, defaults.prior(n, system.nonlinear_parameters[n])))
        self.prior = prior
        # sigma_p: the model's default while the user has not chosen another value
        # (a dataset's sigma_p stays when the model has none of its own)
        if self.sigma in default_values("sigma"):
            self.sigma = defaults.sigma if defaults.sigma is not None else (
                self.sigma if self.sigma in _dataset_sigmas() else DEFAULT_SIGMA)
        if self.harmonics in default_values("harmonics"):
            self.harmonics = defaults.harmonics
        sources = self._sources()
        self.param.data_source.objects = sources
        if self.data_source not in sources:
            self.data_source = sources[0]  # loads its observations (and sets the DoFs)
        self._set_dofs(system)

    @param.depends("data_source", "data_seed", watch=True)
    def _source_changed(self):
        name = self._dataset()
        self._set_dofs()
        if name is not None:
            ds = datasets.get_dataset(name)
            self.columns = _file_columns(self.dof, name)
            self.where = _mapping_text(ds.where)
            model = f"{ds.model}-lee"  # the rig model with Lee's aerodynamics
            if model in self.param.model.objects:
                self.model = model
            if self.sigma in _dataset_sigmas():
                self.sigma = ds.sigma
        self.load_observations()

    @param.depends("dof", "columns", "where", watch=True)
    def _mapping_changed(self):
        if self._pseudo_dataset() is not None:
            return
        if self._dataset() is not None or self._uploaded_path is not None:
            self.load_observations()

    def _data_path(self):
        name = self._dataset()
        if name is not None:
            return datasets.dataset_path(name)
        return self._uploaded_path

    def load_observations(self) -> bool:
        """Read the observations of the current source, mapping and filters (error shown on failure)."""
        from ...identify import read_observations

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
            obs = read_observations(path, dof=self.dof, columns=parse_pairs(self.columns, "columns", ",;"),
                                    where=parse_pairs(self.where, "where", ",;"))
            from ... import limits  # the app's own (strict) limits, per session

            limits.check("observations", len(obs), "observations", limits=limits.APP, how=limits.APP_HOW)
            limits.check("speed", float(np.max(np.abs(obs.V))), "largest observed speed V", limits=limits.APP,
                         how=limits.APP_HOW)
        except (ValueError, OSError, RecursionError, MemoryError) as exc:  # FlutterlabError is a ValueError
            # name the file as the user knows it: the dataset or the uploaded file's name, never a server path
            ds = self._dataset()
            shown = f"dataset {ds!r}" if ds is not None else (self._upload_label or "the uploaded file")
            self.error = (f"{type(exc).__name__}: {exc}".replace(str(path), shown)
                          .replace(str(self._tmpdir) + os.sep, ""))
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
        if tr9_cached(dataset, seed):
            self._set_observations(tr9_observations(dataset, seed))
            return True
        self.observations = None
        self.iterations.observations = None
        self.error = ""
        self.loading = True
        self.status = (f"generating TR9 pseudo data {dataset} (seed {seed}): {identification_defaults(self.model).pseudo_data[dataset]} on the whirl branch "
                       "from the second flutter onset, continued at H = 12 with Hill stability (tens of seconds) ...")
        disp = self.dispatcher

        def work(job):
            obs = tr9_observations(dataset, seed)
            disp.call(lambda: self._pseudo_ready(key, obs))

        def failed(msg):
            disp.call(lambda: setattr(self, "error", f"TR9 pseudo data {dataset} (seed {seed}) failed: {msg}"))

        def done():  # still loading if the source now wants other data that are not ready
            disp.call(lambda: setattr(self, "loading", self._pseudo_dataset() is not None and not tr9_cached(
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
        self._n_uploads += 1  # the server names the file: a user's name may be too long, or hold NUL or a path
        path = Path(self._tmpdir) / f"upload-{self._n_uploads}.csv"
        try:
            path.write_bytes(data)
        except OSError as exc:
            self.error = f"{label}: could not be stored for reading ({type(exc).__name__})"
            return False
        self._uploaded_path = path
        self._upload_label = label if len(label) <= 120 else label[:117] + "..."
        with param.parameterized.discard_events(self):
            self.data_source = "upload"
        self._set_dofs()
        header = data.split(b"\n", 1)[0].decode("utf-8", "replace")
        with param.parameterized.discard_events(self):
            name = datasets.file_dataset(header)
            if name is not None:  # a shipped file as it is (the Bristol file)
                self.columns = _file_columns(self.dof, name)
                if "config" not in self.where:
                    self.where = _mapping_text(datasets.get_dataset(name).where)
            else:  # the documented format
                self.columns, self.where = "", ""
        return self.load_observations()

    # ------------------------------------------------------------------- run
    @property
    def arclength(self) -> bool:
        """Whether the identification will use arclength features (before it runs: "auto" decides for
        tr9 at once, for other models on the first runs, which are then identified with the amplitude budget)."""
        return uses_arclength(self.model, self.features)

    def _settings(self) -> dict:
        """Identification settings: the budget (of arclength identifications for those), the model's
        own settings (TR9: second flutter onset, 150-350 m/s), the features, then ``settings``."""
        st = dict((ARCLENGTH_BUDGETS if self.arclength else BUDGETS)[self.budget])
        st.update(identification_defaults(self.model).settings())
        st["features"] = self.features
        st.update(self.settings)
        return st

    def run(self):
        """Start the identification in the background (cancels a running one)."""
        from ...identify import Identification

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
                from ...execution import SerialExecutor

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
        from ...identify import IterationRecord, Observations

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
        bad = _record_mismatch(records)
        if bad:  # checked before anything shown is replaced: the open results stay
            self.error = f"{label}: not saved iterations of an identification ({bad})"
            return False
        old = (list(self.iterations.records), self.iterations.observations)
        self._run_id += 1  # updates of a running identification are held off while the file is shown
        try:
            self.iterations.set_records(records, observations=obs, follow=True)
        except Exception as exc:  # noqa: BLE001 - a file the checks let through: everything shown before comes back
            self.iterations.set_records(old[0], observations=old[1])
            self._run_id -= 1  # a running identification goes on updating the page
            self.error = f"{label}: its iterations cannot be shown ({type(exc).__name__}); the earlier ones are kept"
            return False
        self.worker.cancel()  # the file is shown: a running identification stops, its result is no longer the page's
        self.running = False
        self.identification = None
        self.result = None
        self.error = ""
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
        def on_upload(event):
            if event.new is not None:
                self.load_bytes(event.new, upload.filename)
                upload.clear()  # the same file uploaded again (after fixing it, or another mapping) is read again

        upload.param.watch(on_upload, "value")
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
        alert = _esc.error_alert(self, sizing_mode="stretch_width", css_classes=["ident-error"])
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

_SEEDED_STORES: set = set()
_SEED_LOCK = threading.Lock()


def _seed_shipped_runs(store: str) -> int:
    """Copy the runs shipped with the package (the default TR9 identification's) into the app's run
    store, once per store and process; the executor then reuses them under their own run keys."""
    from ...identify.shipped_runs import seed_store

    with _SEED_LOCK:
        if store in _SEEDED_STORES:
            return 0
        try:
            n = seed_store(store)
        except FlutterlabError:  # a missing or damaged shipped file: the runs are computed instead
            n = 0
        _SEEDED_STORES.add(store)
        return n
