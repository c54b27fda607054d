"""SDB, IDB and PIDB identification (thesis §5.2-5.3, Algorithms 1-2) as an iterator of records.

One *iteration* ``n`` of :class:`Identification`:

1. **Training (Algorithm 1**, :func:`~flutterlab.identify.pool.train_in_boxes`).  In the current
   prior box, Latin-hypercube increments of ``n_increment`` HBM runs (plus ``n_validation``
   comparison runs) are added to the runs *held* from earlier iterations inside the box until the
   validation RRMS settles.  Each run goes through the executor and the run store: a stored run is
   never recomputed (Algorithm 2, line 11).  The feature mode (:mod:`~flutterlab.identify.features`)
   fits the surrogate; its calibrated mean predictive std is ``surrogate_std`` (``sigma_i``).
2. **Width parameter** of the scheme's schedule (:mod:`~flutterlab.identify.schedules`): SDB
   ``sigma_p``; IDB ``(L + 1 - n) sigma_p`` (Eq 5.2); PIDB ``max(sigma_i, sigma_p)`` (Eq 5.4) until
   the 95 % upper bound of ``sigma_i`` is below ``sigma_p``.
3. **Bayesian updating** with the sampler (a registered name or a
   :class:`~flutterlab.inference.registry.Sampler`) over the box prior, the feature mode's likelihood.
4. **Polymorphic UQ**: p-box bands (Eqs 5.5-5.6) from ``n_band_samples`` posterior draws.
5. **Next prior** (:mod:`~flutterlab.identify.box`): the posterior's box (3-sigma rule, Algorithm 2
   line 26, or its support) within the initial prior, a box per separated mode, extended when the
   last posterior presses against an edge.  Runs inside the box are held.

Settings: :mod:`~flutterlab.identify.settings` (validated once); records, saving, and what issue #14
(symmetries, modes, convergence, the widened posterior) and the evidence mean:
:mod:`~flutterlab.identify.records`.  This module holds the loop.

Each finished iteration is an :class:`IterationRecord`; :meth:`Identification.iterate` yields them
as they finish (the app steps through them), :meth:`Identification.run` runs to the end, and
:attr:`Identification.result` is the :class:`IdentificationResult` of what is done so far.
Randomness comes from ``numpy.random.default_rng([seed, iteration, stage])`` streams and run
results do not depend on the executor, so the same seed gives the same records on the local or a
Dask executor, and a resumed identification over the same store gives them again without running
one HBM continuation.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict

import numpy as np

from ..errors import ParameterError
from ..execution import RunStore, get_executor
from ..inference import Uniform, mcmc, smc, tmcmc
from ..inference.registry import get_sampler
from ..serialize import jsonable
from .box import extension, mode_boxes, next_boxes
from .features import AmplitudeGrid, Arclength
from .model import Tempered
from .modes import BoxUnion, find_modes, name_mirror_images
from .observations import Observations
from .pool import RunPool, std_upper_bound, train_in_boxes
from .records import IdentificationResult, IterationRecord, moments
from .runs import RunSpec, hbm_branch, is_monotone
from .schedules import METHODS, get_schedule
from .settings import IdentificationSettings, default_v_max, prior_box
from .symmetry import find_symmetries, fundamental_box, mirrored_report
from ..defaults import HARMONICS

__all__ = ["Identification", "IdentificationSettings", "IterationRecord", "IdentificationResult", "METHODS",
           "SAMPLERS"]

#: the built-in samplers by name (any registered name or Sampler object is accepted, see get_sampler)
SAMPLERS = {"tmcmc": tmcmc, "mcmc": mcmc, "smc": smc}


class _Cancelled(Exception):
    pass


class Identification:
    """An SDB / IDB / PIDB identification of nonlinear parameters from LCO observations.

    Parameters
    ----------
    model : str
        Preset name or TOML model file.
    dof : str
        DoF of the observed amplitudes.
    params : sequence of str
        Parameters to identify (e.g. ``("Ka2", "Ka3")``).
    prior : dict
        ``{name: (low, high)}`` uniform prior box of every parameter.
    observations : Observations
    method : "sdb" | "idb" | "pidb" or a :class:`~flutterlab.identify.schedules.WidthSchedule`
    sampler : "tmcmc" | "mcmc" | "smc" (a registered name), a
        :class:`~flutterlab.inference.registry.Sampler` or a callable with the sampler signature
    sigma : float
        sigma_p, the data width parameter (m/s).
    harmonics : int
        Harmonics of every HBM run.
    seed : int
        Seed of every random stream (LHS designs, Kriging restarts, sampler, band draws).
    store : None, path or RunStore
        Run store (SQLite); with one, repeated or resumed identifications recompute no run.
    executor : Executor, optional
        Default :func:`~flutterlab.execution.get_executor` (local processes, or Dask when
        ``FLUTTERLAB_SCHEDULER`` is set); an executor created here is closed at the end.
    progress : callable ``(fraction, message)``, optional
        ``fraction`` is the progress of the current stage (HBM runs of a batch, sampler tempering).
    run_function : callable, optional
        The run (default :func:`~flutterlab.identify.runs.hbm_branch`); any picklable function of a
        run item returning the same branch dict (e.g. a closed-form branch for testing the scheme).
    **settings
        See :class:`IdentificationSettings`.
    """

    def __init__(self, model, dof, params, prior, observations, method="pidb", sampler="tmcmc", sigma=0.6,
                 harmonics=HARMONICS, seed=1, store=None, executor=None, progress=None, run_function=None, **settings):
        self.schedule = get_schedule(method)
        self._sampler = get_sampler(sampler)
        self.settings = st = IdentificationSettings.from_kwargs(**settings)
        self.names, self.lower0, self.upper0 = prior_box(params, prior)
        if not isinstance(observations, Observations):
            raise ParameterError(f"parameter 'observations' must be an Observations, got {type(observations).__name__}")
        self.obs = observations
        self.dof = str(dof)
        if observations.dof and observations.dof != self.dof:
            raise ParameterError(f"observations are of DoF {observations.dof!r}, the identification of {self.dof!r}")
        sigma = float(sigma)
        if not (math.isfinite(sigma) and sigma > 0):
            raise ParameterError(f"parameter 'sigma' must be positive and finite, got {sigma!r}")
        self.sigma, self.method, self.sampler = sigma, self.schedule.name, self._sampler.name
        self.harmonics, self.seed, self.model, self.progress = int(harmonics), int(seed), str(model), progress
        self.accuracy, self.max_train, self.min_train = st.budget(self.schedule)

        # grid, speed range and the run description
        a = observations.amplitude
        lo_a, hi_a = st.amplitude_range if st.amplitude_range is not None else (0.25 * a.min(), 1.15 * a.max())
        if not (0 < lo_a < hi_a):
            raise ParameterError(f"setting 'amplitude_range' must satisfy 0 < low < high, got {(lo_a, hi_a)}")
        self.grid = np.linspace(lo_a, hi_a, int(st.n_grid))
        self.v_max = float(st.v_max) if st.v_max is not None else default_v_max(
            self.model, st.form, self.names, self.lower0, self.upper0, observations, st.v_min, st.hopf_index)
        self.spec = RunSpec(self.model, self.names, self.dof, self.harmonics, form=st.form,
                            options=st.run_options(self.v_max, hi_a))
        # exact sign symmetries: sample in the fundamental domain, mirror onto the whole box
        self.prior_lower_full, self.prior_upper_full = self.lower0.copy(), self.upper0.copy()
        mid = {n: 0.5 * (l + h) for n, l, h in zip(self.names, self.lower0, self.upper0)}
        self.symmetry_report = find_symmetries(self.model, self.names, form=st.form, measure=st.measure,
                                               params=mid, lco_options={"harmonics": self.harmonics,
                                                                        "dof": self.dof})
        self.symmetry = self.symmetry_report.symmetries[0] if self.symmetry_report.symmetries else None
        self._mirror = bool(st.mirror) and self.symmetry is not None
        if self._mirror:
            self.lower0, self.upper0, _ = fundamental_box(self.lower0, self.upper0, self.symmetry)
        # arclength metric and cut of every run (fixed, so that all runs line up); the feature modes
        arc = st.arclength_metric(observations, hi_a, self.v_max)
        self._modes = {"amplitude": AmplitudeGrid(self.grid), "arclength": Arclength(arc, observations, st.sigma_amp)}
        name0 = st.feature_name(self.model)  # None: "auto" decides on the first batch of runs
        self._feature0 = self.feature = None if name0 is None else self._modes[name0]
        self.pool = RunPool(self.grid, self.v_max, arc)
        self.store = store if (store is None or isinstance(store, RunStore)) else RunStore(store)
        # the high-fidelity run (item -> branch dict, picklable); another function (a closed-form branch in
        # the tests) must return the same keys as hbm_branch
        self._run_fn = hbm_branch if run_function is None else run_function
        self._own_executor, self._executor, self._cancel = executor is None, executor, False
        self.records: list[IterationRecord] = []
        self._status, self._message, self._t0, self._wall, self._failures = "running", "", None, 0.0, []

    # ------------------------------------------------------------------ public
    @property
    def features(self) -> str | None:
        """The feature mode's name ("amplitude", "arclength"; None while "auto" waits for the first runs)."""
        return None if self.feature is None else self.feature.name

    @property
    def executor(self):
        if self._executor is None:
            self._executor = get_executor()
        return self._executor

    def cancel(self):
        """Stop after the current stage (runs in flight may be lost; finished ones are stored)."""
        self._cancel = True

    @property
    def cancelled(self) -> bool:
        return self._cancel

    @property
    def result(self) -> IdentificationResult:
        return IdentificationResult(
            method=self.method, sampler=self.sampler, names=self.names, sigma=self.sigma, records=list(self.records),
            observations=self.obs, status=self._status, message=self._message,
            wall_time_s=self._wall + (time.perf_counter() - self._t0 if self._t0 is not None else 0.0),
            model=self.model, dof=self.dof, prior_lower=self.prior_lower_full, prior_upper=self.prior_upper_full,
            seed=self.seed,
            symmetry_report=self.symmetry_report.to_dict(),
            settings=jsonable({**asdict(self.settings), "accuracy": self.accuracy, "max_train": self.max_train,
                               "features_used": self.features,
                               "v_max": self.v_max, "harmonics": self.harmonics,
                               "grid": [float(self.grid[0]), float(self.grid[-1]), int(self.grid.size)]}))

    def run(self) -> IdentificationResult:
        for _ in self.iterate():
            pass
        return self.result

    def iterate(self):
        """Yield an :class:`IterationRecord` as each iteration finishes.

        Calling it again (e.g. after :meth:`cancel`) starts over; with a run store no HBM run that
        finished before is computed again, so this is how a cancelled identification resumes."""
        self.records = []
        self.feature = self._feature0
        self.pool.clear()
        self._failures = []
        self._status, self._message = "running", ""
        self._cancel = False
        self._wall = 0.0
        self._t0 = time.perf_counter()
        try:
            yield from self._iterate()
            if self._status == "running":
                self._status = "completed" if (not self.records or self.records[-1].trusted) else "not converged"
        except _Cancelled:
            self._status = "cancelled"
            self._message = f"cancelled after {len(self.records)} complete iteration(s)"
        finally:
            self._wall += time.perf_counter() - self._t0
            self._t0 = None
            if self._own_executor and self._executor is not None:
                self._executor.close()
                self._executor = None

    # ------------------------------------------------------------------ internals
    def _report(self, fraction, message):
        if self.progress is not None:
            self.progress(float(fraction), message)

    def _check_cancel(self):
        if self._cancel:
            raise _Cancelled()

    def _rng(self, n, stage):
        return np.random.default_rng([self.seed, int(n), int(stage)])

    def _feat(self, x):
        return self.pool.features(x, self.feature)

    def _run_batch(self, X, n, counts):
        """Run (or fetch) the HBM runs of X through executor and store; return V features (m, g)."""
        self._check_cancel()
        X = np.asarray(X, dtype=float)
        items = [self.spec.item(x) for x in X]
        label = f"iteration {n}: HBM runs"

        def prog(frac, message):
            self._report(frac, f"{label} {message}")

        out = self.executor.map_runs(self._run_fn, items, store=self.store, key_fn=self.spec.key, progress=prog,
                                     cancel=lambda: self._cancel, rerun_failed=False)
        counts["made"] += out.made
        counts["reused"] += out.reused
        counts["failed"] += out.failed
        for st_, msg_ in zip(out.statuses, out.messages):
            if st_ == "failed" and len(self._failures) < 20:
                self._failures.append(msg_)
        if out.cancelled:
            raise _Cancelled()
        if self.feature is None:  # "auto": arclength as soon as one run is not monotone in amplitude
            mono = all(is_monotone(r) for r in out.results)
            self.feature = self._modes["amplitude" if mono else "arclength"]
            self._report(1.0, f"iteration {n}: {'all runs monotone in amplitude' if mono else 'a run is not monotone in amplitude'}: "
                              f"{self.features} features")
        self.pool.add(X, out.results)
        return np.array([self._feat(x)[0] for x in X]).reshape(X.shape[0], -1)

    def _iterate(self):
        st, sch, feat = self.settings, self.schedule, None
        lo, hi = self.lower0.copy(), self.upper0.copy()
        boxes, masses = [(lo.copy(), hi.copy())], [1.0]
        extensions, n, runs_so_far = 0, 0, 0
        while True:
            n += 1
            t_it, times = time.perf_counter(), {}
            self._check_cancel()
            lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
            Xh, Vh = self.pool.held(boxes, self.feature, len(self.names))
            n_held = Xh.shape[0]
            counts = {"made": 0, "reused": 0, "failed": 0}
            max_train = st.iteration_max_train(self.max_train, n_held, runs_so_far)
            where = "; ".join(f"{np.round(b[0], 6).tolist()} - {np.round(b[1], 6).tolist()}" for b in boxes)
            self._report(0.0, f"iteration {n}: training in {'box' if len(boxes) == 1 else f'{len(boxes)} mode boxes'} "
                              f"{where} ({n_held} runs held)")
            t0 = time.perf_counter()
            tres = train_in_boxes(n, boxes, masses, Xh, Vh, lambda X: self._run_batch(X, n, counts), self._rng(n, 0),
                                  st, self.accuracy, self.min_train, int(max_train), self._report, self._check_cancel,
                                  self._failures)
            times["training_s"] = time.perf_counter() - t0
            runs_so_far += counts["made"] + counts["reused"]
            feat = self.feature

            # surrogates (V from Algorithm 1, log mu_max or the arclength curves on the same runs)
            t0 = time.perf_counter()
            Xt = tres.X_train
            surr, cal = feat.fit(tres, self._feat, lo, hi, self.v_max, int(self._rng(n, 3).integers(2**31 - 1)),
                                 st.nu, st.calibrate_std)
            sigma_i = float(np.nanmean(tres.mean_std)) * surr.std_scale
            # the surrogate std with 95 % confidence from the m comparison runs it was calibrated on (PIDB's
            # stopping test and the "converged" flag use it)
            m_val = int(np.sum(np.all(np.isfinite(tres.Y_val), axis=1)))
            sigma_up = std_upper_bound(sigma_i, m_val)
            times["surrogate_s"] = time.perf_counter() - t0

            # width parameter and convergence (Algorithm 2, lines 22-30)
            sig, last, msg = sch.width(n, self.sigma, sigma_i, sigma_up, st)
            self._check_cancel()

            # Bayesian updating
            t0 = time.perf_counter()
            prior = Uniform(lo, hi, self.names) if len(boxes) == 1 else BoxUnion(boxes, self.names)
            add_std = st.surrogate_variance and sch.adds_surrogate_std(last)
            sig_l = math.hypot(sig, sigma_i) if add_std else sig
            ll = feat.likelihood(surr, self.obs, sig, sig_l, self.sigma, st, add_std)
            post = self._sample(ll, prior, n)
            # not converged (surrogate std not below sigma_p): the reported posterior tempers the likelihood
            # by beta = 1 / (1 + N sigma_i^2 / sigma_p^2) for the error common to all N points (records.py)
            converged = bool(sigma_up < self.sigma)
            widened = None
            if last and not converged:
                beta = 1.0 / (1.0 + len(self.obs) * min(sigma_up, 1e6 * self.sigma) ** 2 / self.sigma ** 2)
                widened = self._sample(Tempered(ll, beta), prior, n, stage=4)
                widened.diagnostics["tempering_beta"] = beta
            times["sampling_s"] = time.perf_counter() - t0
            # separated modes (of the fundamental-domain posterior)
            t0 = time.perf_counter()
            modes = find_modes(post, lo, hi, min_mass=float(st.min_mode_mass), rng=self._rng(n, 5))[:int(st.max_modes)]
            times["modes_s"] = time.perf_counter() - t0

            # polymorphic UQ
            t0 = time.perf_counter()
            bands = feat.bands(surr, post.resample(int(st.n_band_samples), self._rng(n, 2)), st.pbox_width)
            frac, inside, frac_a = feat.in_band(bands, self.obs)
            times["bands_s"] = time.perf_counter() - t0

            # every mode keeps a box: the mode's own box, or its current box extended where it presses
            mode_box, extend = mode_boxes(post, modes, boxes), [None] * len(modes)
            truncating = []
            if last and sch.extends_box:  # with max_extensions = 0 too: a pressed edge is then only reported
                extend, extended, note, truncating = extension(post, modes, mode_box, self.lower0, self.upper0,
                                                               self.names, extensions, st.max_extensions)
                last, extensions, msg = last and not extended, extensions + int(extended), msg + note
            if last and not converged:
                msg += (f"; NOT CONVERGED: surrogate std {sigma_i:.4g} (95 % upper bound {sigma_up:.4g} from {m_val} "
                        f"comparison runs) not below sigma_p {self.sigma:.4g}, intervals widened "
                        f"for the surrogate's error (likelihood tempered by {widened.diagnostics['tempering_beta']:.3g})")
            rep_post = widened if widened is not None else post
            # evidence relative to the whole initial prior box (fundamental domain and mirror counted)
            full, vol = mirrored_report(post, rep_post, self.symmetry, prior.log_volume, self.prior_lower_full,
                                        self.prior_upper_full, on=self._mirror)
            lz_box = post.log_evidence
            shown, lo_f, hi_f = (full, self.prior_lower_full, self.prior_upper_full) if full is not None else (rep_post, lo, hi)
            mode_dicts = name_mirror_images([md.to_dict(self.names) for md in find_modes(
                shown, lo_f, hi_f, min_mass=float(st.min_mode_mass), rng=self._rng(n, 6))], self.symmetry, self.names)
            acc = float(np.mean(post.acceptance_rates)) if len(post.acceptance_rates) else float("nan")
            rec = IterationRecord(
                index=n, names=self.names, sigma_p=float(sig), sigma_likelihood=float(sig_l), prior_lower=lo.copy(), prior_upper=hi.copy(),
                theta_train=Xt.copy(), is_new=np.arange(Xt.shape[0]) >= n_held, theta_validation=tres.X_val.copy(),
                runs_made=counts["made"], runs_reused=counts["reused"], runs_held=n_held, runs_failed=counts["failed"],
                rrms=float(tres.history[-1]["rrms"]), surrogate_std=sigma_i, surrogate_std_raw=float(np.nanmean(tres.mean_std)),
                std_scale=float(surr.std_scale), validation_rmse=float(cal["rmse"]), training_history=tres.history,
                training_status=tres.status, posterior=post, **moments(rep_post),
                log_evidence=None if lz_box is None else float(lz_box) + vol,
                log_evidence_box=None if lz_box is None else float(lz_box),
                log_evidence_error=post.log_evidence_error, acceptance=acc, bands=bands, in_band=inside,
                fraction_in_band=frac, fraction_in_aleatory_band=frac_a, last=last, message=msg,
                wall_time_s=time.perf_counter() - t_it, stage_times_s=times, surrogate=surr, observations=self.obs,
                settings={"v_max": self.v_max, "features": feat.name, **feat.record_settings(self.sigma)},
                boxes=[(b_[0].copy(), b_[1].copy()) for b_ in boxes], modes=mode_dicts, full_posterior=full,
                converged=converged, widened_posterior=widened, surrogate_std_upper=float(sigma_up),
                box_truncated=list(truncating))
            self.records.append(rec)
            self._message = msg
            yield rec
            if last:
                return
            boxes, masses = next_boxes(post, modes, mode_box, extend, lo, hi, st.box_rule, st.box_sigmas,
                                       self.lower0, self.upper0)
            if len(modes) > 1:
                self._report(1.0, f"iteration {n}: {len(modes)} separated modes (masses "
                                  f"{', '.join(f'{m:.2f}' for m in masses)}): one box each")

    def _sample(self, ll, prior, n, stage=1):
        """The sampler on log-likelihood ``ll`` over ``prior`` (stream ``[seed, n, stage]``)."""
        spec, st = self._sampler, self.settings
        ns = st.n_samples if st.n_samples is not None else spec.default_samples
        opts = {**spec.default_options, **st.sampler_options}
        label = f"iteration {n}: {self.sampler.upper()}"

        def prog(frac, message):
            self._report(frac, f"{label}: {message}")

        post = spec.fn(ll, prior, n_samples=int(ns), rng=self._rng(n, stage), progress=prog,
                       cancel=lambda: self._cancel, **opts)
        if post.diagnostics.get("status") == "cancelled":
            raise _Cancelled()
        return post
