"""SDB, IDB and PIDB identification (thesis §5.2-5.3, Algorithms 1-2) as an iterator of records.

One *iteration* ``n`` of :class:`Identification`:

1. **Training (Algorithm 1).**  In the current prior box, Latin-hypercube increments of
   ``n_increment`` HBM runs (plus one fixed set of ``n_validation`` comparison runs) are added to
   the runs *held* from earlier iterations that lie inside the box, until the validation RRMS of
   the V surrogate changes by at most ``accuracy`` (after at least ``min_train`` new runs; or
   ``max_train`` training runs).  Each run goes through the executor and the run store: a run
   already stored is never recomputed (Algorithm 2, line 11).  The mean predictive std of the
   converged surrogate over the validation runs, calibrated against their errors, is
   ``surrogate_std`` (``sigma_i``).
2. **Width parameter.**  SDB: ``sigma_p``.  IDB: ``(L + 1 - n) sigma_p`` (Eq 5.2), L =
   ``n_iterations``.  PIDB: ``max(sigma_i, sigma_p)`` (Eq 5.4); when the 95 % upper bound of
   ``sigma_i`` from the comparison runs is below ``sigma_p`` (the thesis: ``sigma_i < sigma_p``; issue
   #14) the iteration is the last and uses ``sigma_p`` (also at ``max_iterations``).
3. **Bayesian updating** with the chosen sampler over the box prior (uniform), likelihood
   :class:`~flutterlab.identify.model.LCOLikelihood`.
4. **Polymorphic UQ**: bands of the probabilistic bifurcation diagram (p-box, Eqs 5.5-5.6) from
   ``n_band_samples`` posterior draws.
5. **Next prior**: the posterior's box, ``mean +- box_sigmas * std`` (3-sigma rule, Algorithm 2
   line 26) or its support (``box_rule="support"``: the 0.1 / 99.9 % quantiles, widened by 5 %),
   within the initial prior.  Runs (training and comparison) inside the box are held.  A last
   iteration whose posterior presses against an edge of its box (more than 2 % of its mass within
   5 % of the width, an edge inside the initial prior) is not the last: the next box contains the
   current one and reaches half a width beyond the pressed edges (at most ``max_extensions``
   times), since a box must not truncate the final posterior.

Issue #14 (honest posteriors).  *Symmetries*: the exact parameter maps that leave every observation
unchanged (:func:`~flutterlab.identify.symmetry.find_symmetries`; the sign of an even-degree
polynomial coefficient under ``x -> -x``) are found at construction; with ``mirror=True`` (default)
every iteration works in the fundamental domain (``Ka2 >= 0``) and each record's ``full_posterior``
is the mirrored posterior over the whole prior box (prior asymmetry counted; the evidence corrected).
*Modes*: separated modes with >= ``min_mode_mass`` each (:func:`~flutterlab.identify.modes.find_modes`)
get a box each in the next iteration (LHS runs shared out by mass, prior the union of the boxes,
:class:`~flutterlab.identify.modes.BoxUnion`), and the box-extension rule is applied per mode.
*Convergence*: a last iteration whose surrogate std sigma_i is not below sigma_p with 95 % confidence
(``sigma_i sqrt(m / chi2_0.05(m))`` for m comparison runs, ``surrogate_std_upper``) is ``converged =
False`` (status ``"not converged"``); its reported posterior (``widened_posterior``) samples the
likelihood tempered by ``beta = 1 / (1 + N sigma_i^2 / sigma_p^2)``: the surrogate's error is common to
all N observations (a shift of the predicted curve), and this restores the variance
``sigma_p^2 / N + sigma_i^2`` of a shift parameter that independent per-point widths would shrink by N.

Each finished iteration is an :class:`IterationRecord`; :meth:`Identification.iterate` yields them
as they finish (the app steps through them), :meth:`Identification.run` runs to the end, and
:attr:`Identification.result` is the :class:`IdentificationResult` of what is done so far.
Randomness comes from ``numpy.random.default_rng([seed, iteration, stage])`` streams and run
results do not depend on the executor, so the same seed gives the same records on the local or a
Dask executor, and a resumed identification over the same store gives them again without running
one HBM continuation.

Evidence.  Each iteration's sampler gives ``log Z`` with respect to that iteration's box prior;
``log_evidence`` is corrected to the initial prior by ``log(vol box / vol initial)`` (exact when the
posterior has no mass outside the box, which is how the box is chosen).
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy.stats import chi2

from ..errors import ConvergenceError, ParameterError
from ..execution import RunStore, get_executor
from ..inference import Posterior, Uniform, mcmc, smc, tmcmc
from ..sampling import latin_hypercube
from ..surrogate import MultiOutputKriging, rrms
from .model import ArclengthLCOSurrogate, LCOLikelihood, LCOSurrogate, arclength_likelihood
from .modes import BoxUnion, allocate, find_modes, mode_posterior
from .observations import Observations
from .symmetry import find_symmetries, fundamental_box, mirror
from .pbox import (ARCLENGTH_BAND_KEYS, BAND_KEYS, arclength_bands, arclength_fraction_in_band, fraction_in_band,
                   pbox_bands)
from .runs import RunSpec, arclength_branch_features, branch_features, hbm_branch, is_monotone

__all__ = ["Identification", "IdentificationSettings", "IterationRecord", "IdentificationResult", "METHODS",
           "SAMPLERS"]

METHODS = ("sdb", "idb", "pidb")
FEATURES = ("amplitude", "arclength", "auto")
#: models whose branches are identified on the arclength with ``features="auto"``
ARCLENGTH_MODELS = ("tr9",)
SAMPLERS = {"tmcmc": tmcmc, "mcmc": mcmc, "smc": smc}


class _Cancelled(Exception):
    pass


@dataclass
class IdentificationSettings:
    """Tuning of an identification (keyword ``**settings`` of :class:`Identification`).

    n_increment      N0, HBM runs added per step of Algorithm 1 (default 20).
    n_validation     comparison runs drawn once per iteration (default 20).
    accuracy         A: stop Algorithm 1 when the validation RRMS changes by <= A (fraction; default
                     0.005; the thesis' Table 5.1 uses 0.02 for IDB / PIDB, which the calibration study
                     found overconfident on the rig, bench/results/calibration.json).
    max_train        cap on training runs per iteration, held ones included (default 400 SDB, 160 else).
    min_train        new training runs an iteration draws before the accuracy test may stop it
                     (default 300 for SDB, whose one surrogate must cover the whole prior; 60 for IDB /
                     PIDB, calibrated by bench/bench_calibration.py: bench/results/calibration_budget.json;
                     both capped at max_train).
    patience         consecutive accuracy tests that must pass (default 1, as in Algorithm 1).
    max_runs         cap on the new HBM runs of the whole identification (None: no cap).
    n_iterations     L of IDB (default 3).
    max_iterations   safety cap of PIDB iterations (default 6).
    n_grid           amplitudes in the surrogate's grid (default 40).
    amplitude_range  (low, high) of the grid in the observed DoF's units (default 0.25 x the smallest
                     to 1.15 x the largest observed amplitude).
    v_max            speed at which runs stop; also the censoring speed (default 1.5 x the larger of
                     the Hopf speed and the largest observed speed).
    max_step, max_points   continuation step cap and point budget per run.
    measure          amplitude measure compared with the data: "amp" (half peak-to-peak) or "a1".
    stability_weight, stability_floor   the stability term of the likelihood (see LCOLikelihood).
    n_samples        sampler population / kept draws (default 1000; 4000 for mcmc).
    sampler_options  extra keywords for the sampler.
    n_band_samples   posterior draws for the p-box bands (default 1000).
    box_rule         "3sigma" (default) or "support"; box_sigmas (default 3).
    pbox_width       c of the p-box: bands of y -+ c sigma (default 1, Eq 5.6).
    form             nonlinear form imposed on the model (None, "quadratic-cubic", "cubic-quintic").
    nu               Matern smoothness of the Kriging models (default 2.5).
    surrogate_variance  widen the likelihood to sqrt(sigma_p^n^2 + sigma_i^2), sigma_i the (calibrated)
                     surrogate std, except where sigma_p^n already is sigma_i (PIDB before its last
                     iteration).  Default True; False: the thesis' likelihood (Eq 4.3 with sigma_p^n).
    max_extensions   when the last iteration's posterior presses against an edge of its box (inside the
                     initial prior), run one more iteration in a box reaching half a width beyond that
                     edge, at most this many times (IDB and PIDB; default 2; 0 switches it off).
    calibrate_std    scale the Kriging std so that it matches the errors on the comparison runs
                     (default True; see LCOSurrogate.calibrate).  It sets surrogate_std (PIDB's
                     sigma_p^n) and the p-box width.  False: the raw Kriging std, as in the thesis.
    features         surrogate features (issue #5): "amplitude" (default; V on a fixed amplitude grid,
                     thesis §4.4), "arclength" (V, amplitude and mu_max at n_arclength values of
                     normalised arclength, ArclengthSurrogate, likelihood CurveLikelihood: for branches
                     on which V is not a function of the amplitude, thesis §6.4) or "auto" (arclength
                     for the tr9 model, or when a run of the first batch is not monotone in amplitude).
    hopf_index       flutter onset each run starts from (0: the first, default; 1: the second, e.g. the
                     TR9 wing-chord whirl at 296.2 m/s).  Onsets are counted in [v_min (or 0),
                     max(v_max, 450)] m/s.  Part of the run-store key when not 0.
    v_min            lower speed limit of the runs (None: none); part of the store key when set.
    n_arclength      arclength grid points of the arclength features (default 50).
    sigma_amp        arclength features: amplitude width of the likelihood at sigma_p (observed
                     units; None: 5 % of each observed amplitude).  It is scaled with sigma_p^n / sigma_p.
    mirror           exact sign symmetries (:mod:`flutterlab.identify.symmetry`): sample in the fundamental
                     domain and mirror the posterior onto the whole prior box (default True); False runs the
                     raw sampler over the whole box (the symmetries are still reported).
    min_mode_mass    separated posterior modes with at least this mass each get their own box in the
                     next IDB / PIDB iteration (runs shared out by mass) and are listed in the summary
                     (default 0.05; :func:`flutterlab.identify.modes.find_modes`).
    max_modes        at most this many mode boxes (the heaviest; default 4).
    """

    n_increment: int = 20
    n_validation: int = 20
    accuracy: float | None = None
    max_train: int | None = None
    min_train: int | None = None
    patience: int = 1
    max_runs: int | None = None
    n_iterations: int = 3
    max_iterations: int = 6
    n_grid: int = 40
    amplitude_range: tuple | None = None
    v_max: float | None = None
    max_step: float = 0.1
    max_points: int = 150
    measure: str = "amp"
    stability_weight: float = 1.0
    stability_floor: float = 0.05
    n_samples: int | None = None
    sampler_options: dict = field(default_factory=dict)
    n_band_samples: int = 1000
    box_rule: str = "3sigma"
    box_sigmas: float = 3.0
    pbox_width: float = 1.0
    form: str | None = None
    nu: float = 2.5
    calibrate_std: bool = True
    max_extensions: int = 2
    surrogate_variance: bool = True
    features: str = "amplitude"
    hopf_index: int = 0
    v_min: float | None = None
    n_arclength: int = 50
    sigma_amp: float | None = None
    mirror: bool = True
    min_mode_mass: float = 0.05
    max_modes: int = 4


@dataclass
class IterationRecord:
    """Everything one iteration produced (a viewer steps through these; JSON/CSV-able).

    Arrays: ``prior_lower``/``prior_upper`` (d,) the box; ``theta_train`` (n, d) the training runs
    (held ones first) and ``is_new`` (n,) True for runs drawn in this iteration; ``theta_validation``
    (m, d) the comparison runs.  Counts: ``runs_made`` HBM runs computed in this iteration,
    ``runs_reused`` drawn in this iteration but found in the store, ``runs_held`` kept from earlier
    iterations, ``runs_failed`` failed runs.  ``rrms`` the validation RRMS (``accuracy = 1 - rrms``),
    ``surrogate_std`` the mean predictive std sigma_i (m/s; calibrated on the comparison runs, the
    raw Kriging value is ``surrogate_std_raw``, the factor ``std_scale``, the comparison runs' RMS
    error ``validation_rmse``), ``sigma_p`` the width parameter sigma_p^n of the scheme and
    ``sigma_likelihood`` the width the likelihood used (see ``surrogate_variance``).
    ``posterior`` the :class:`~flutterlab.inference.Posterior`; ``mean``, ``std``, ``cov`` (COV =
    std / |mean|) per parameter; ``ci95_low``/``ci95_high`` its 95 % equal-tailed interval;
    ``log_evidence`` relative to the initial prior.  ``bands``: dict of (g,) arrays with keys
    ``amplitude, mean, aleatory_lo, aleatory_hi, polymorphic_lo, polymorphic_hi,
    stability_probability``; ``in_band`` per observation.  ``surrogate`` (not serialised) the
    fitted :class:`~flutterlab.identify.model.LCOSurrogate` of this iteration.

    With ``features="arclength"`` the bands are along the normalised arclength s (see
    :func:`~flutterlab.identify.pbox.arclength_bands`), keys :data:`~flutterlab.identify.pbox.ARCLENGTH_BAND_KEYS`:
    ``s``; the predicted mean curve ``V_mean, amp_mean``; the 95 % percentile bands of the means
    ``V_aleatory_lo/hi, amp_aleatory_lo/hi`` and the p-box bands ``V_polymorphic_lo/hi,
    amp_polymorphic_lo/hi``; the envelope ellipses (centre ``ellipse_V, ellipse_amp``, semi-axes
    ``ellipse_V_half, ellipse_amp_half``); ``stability_probability``.  ``in_band`` is then "inside
    the union of the polymorphic ellipses", ``surrogate`` an
    :class:`~flutterlab.identify.model.ArclengthLCOSurrogate`, ``settings["features"]`` "arclength".
    """

    index: int
    names: tuple
    sigma_p: float
    sigma_likelihood: float
    prior_lower: np.ndarray
    prior_upper: np.ndarray
    theta_train: np.ndarray
    is_new: np.ndarray
    theta_validation: np.ndarray
    runs_made: int
    runs_reused: int
    runs_held: int
    runs_failed: int
    rrms: float
    surrogate_std: float
    surrogate_std_raw: float
    std_scale: float
    validation_rmse: float
    training_history: list
    training_status: str
    posterior: Posterior
    mean: np.ndarray
    std: np.ndarray
    cov: np.ndarray
    ci95_low: np.ndarray
    ci95_high: np.ndarray
    log_evidence: float | None
    log_evidence_box: float | None
    log_evidence_error: float | None
    acceptance: float
    bands: dict
    in_band: np.ndarray
    fraction_in_band: float
    fraction_in_aleatory_band: float
    last: bool
    message: str
    wall_time_s: float
    stage_times_s: dict = field(default_factory=dict)
    surrogate: object = field(default=None, repr=False, compare=False)
    observations: object = field(default=None, repr=False, compare=False)
    settings: dict = field(default_factory=dict, repr=False)
    #: mode boxes of this iteration [(lower, upper), ...] (one entry: the box prior_lower/upper itself)
    boxes: list = field(default_factory=list)
    #: separated modes of the posterior (dicts of flutterlab.identify.modes.Mode.to_dict)
    modes: list = field(default_factory=list)
    #: the posterior mirrored onto the whole prior box (exact symmetry; None without one)
    full_posterior: object = field(default=None, repr=False, compare=False)
    #: surrogate std below the data width sigma_p (False: "not converged")
    converged: bool = True
    #: the posterior with the likelihood tempered for the surrogate's correlated error (not converged)
    widened_posterior: object = field(default=None, repr=False, compare=False)
    #: 95 % upper bound of the surrogate std from the comparison runs (m/s); converged when below sigma_p
    surrogate_std_upper: float = float("nan")

    @property
    def reported_posterior(self):
        """The posterior the result reports: widened when not converged, mirrored when symmetric."""
        return self.full_posterior if self.full_posterior is not None else (
            self.widened_posterior if self.widened_posterior is not None else self.posterior)

    @property
    def accuracy(self) -> float:
        return 1.0 - self.rrms

    @property
    def n_train(self) -> int:
        return int(self.theta_train.shape[0])

    @property
    def runs_new(self) -> int:
        """HBM runs drawn in this iteration (computed or found in the store)."""
        return int(self.runs_made + self.runs_reused)

    def to_row(self) -> dict:
        """One line of ``iterations.csv`` (the columns of thesis Tables 5.2-5.3 and more)."""
        row = {"iteration": self.index, "runs_new": self.runs_new, "runs_held": self.runs_held,
               "runs_made": self.runs_made, "runs_reused": self.runs_reused, "runs_failed": self.runs_failed,
               "n_train": self.n_train, "n_validation": int(self.theta_validation.shape[0]),
               "accuracy": self.accuracy, "rrms": self.rrms, "surrogate_std": self.surrogate_std,
               "surrogate_std_raw": self.surrogate_std_raw, "validation_rmse": self.validation_rmse,
               "sigma_p": self.sigma_p, "sigma_likelihood": self.sigma_likelihood,
               "surrogate_std_upper": self.surrogate_std_upper, "converged": int(self.converged),
               "n_modes": len(self.modes)}
        for j, nm in enumerate(self.names):
            row[f"{nm}_mean"] = float(self.mean[j])
            row[f"{nm}_std"] = float(self.std[j])
            row[f"{nm}_cov"] = float(self.cov[j])
            row[f"{nm}_ci95_low"] = float(self.ci95_low[j])
            row[f"{nm}_ci95_high"] = float(self.ci95_high[j])
            row[f"{nm}_prior_lower"] = float(self.prior_lower[j])
            row[f"{nm}_prior_upper"] = float(self.prior_upper[j])
        row.update({"log_evidence": self.log_evidence, "acceptance": self.acceptance,
                    "fraction_in_band": self.fraction_in_band,
                    "fraction_in_aleatory_band": self.fraction_in_aleatory_band,
                    "last": int(self.last), "wall_time_s": self.wall_time_s})
        return row

    def to_dict(self) -> dict:
        """JSON-able dict of every field but the surrogate (posterior included in full)."""
        out = {}
        for f in fields(self):
            if f.name in ("surrogate", "observations"):
                continue
            v = getattr(self, f.name)
            if f.name in ("posterior", "full_posterior", "widened_posterior"):
                v = None if v is None else v.to_dict()
            out[f.name] = _jsonable(v)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "IterationRecord":
        kw = dict(d)
        kw["posterior"] = Posterior.from_dict(kw["posterior"])
        for k in ("full_posterior", "widened_posterior"):
            if kw.get(k) is not None:
                kw[k] = Posterior.from_dict(kw[k])
        kw["boxes"] = [(np.asarray(a, dtype=float), np.asarray(b, dtype=float)) for a, b in kw.get("boxes", [])]
        for k in ("prior_lower", "prior_upper", "theta_train", "theta_validation", "mean", "std", "cov",
                  "ci95_low", "ci95_high", "in_band"):
            kw[k] = np.asarray(kw[k], dtype=float)
        kw["is_new"] = np.asarray(kw["is_new"], dtype=bool)
        kw["in_band"] = kw["in_band"].astype(bool)
        d_ = len(kw["names"])
        for k in ("theta_train", "theta_validation"):
            kw[k] = kw[k].reshape(-1, d_)
        kw["bands"] = {k: np.asarray([np.nan if v is None else v for v in kw["bands"][k]], dtype=float)
                       for k in kw["bands"]}
        kw["names"] = tuple(kw["names"])
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in kw.items() if k in known})


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        x = float(v)
        return x if math.isfinite(x) else None
    return v


@dataclass
class IdentificationResult:
    """The records of an identification and what they add up to.

    ``posterior`` is the last record's reported posterior (mirrored over the whole prior box when a
    sign symmetry holds, widened when not converged); ``status`` ``"completed"``, ``"not converged"``
    (the surrogate std is not below sigma_p: intervals widened, :attr:`warnings` says so),
    ``"cancelled"`` or ``"running"``.  :meth:`summary` gives the ``summary.json`` dict (with
    ``symmetries``, ``modes``, ``warnings``; a sign-unidentifiable parameter reported as its
    magnitude with ``sign_identifiable: false``), :meth:`save` writes ``posterior.csv``,
    ``posterior.nc`` (ArviZ InferenceData), ``iterations.csv``, ``bands.csv`` and ``summary.json``
    (and ``records.json`` with ``full=True``).
    """

    method: str
    sampler: str
    names: tuple
    sigma: float
    records: list
    observations: Observations | None = None
    status: str = "running"
    message: str = ""
    wall_time_s: float = 0.0
    model: str = ""
    dof: str = ""
    prior_lower: np.ndarray | None = None
    prior_upper: np.ndarray | None = None
    seed: int | None = None
    settings: dict = field(default_factory=dict)
    #: flutterlab.identify.symmetry.SymmetryReport.to_dict() of the model and observable
    symmetry_report: dict = field(default_factory=dict)

    @property
    def posterior(self) -> Posterior | None:
        """The reported posterior over the whole prior box: mirrored when a sign symmetry holds (and
        ``mirror`` is on), widened for the surrogate's error when not converged."""
        return self.records[-1].reported_posterior if self.records else None

    @property
    def sampler_posterior(self) -> Posterior | None:
        """The last sampler output as it is (fundamental domain when mirrored)."""
        return self.records[-1].posterior if self.records else None

    @property
    def symmetries(self) -> list:
        return list(self.symmetry_report.get("symmetries", []))

    @property
    def unidentifiable_signs(self) -> tuple:
        return tuple(n for s in self.symmetries for n in s["map"])

    @property
    def warnings(self) -> list[str]:
        """Everything a reader of the numbers must know (not converged, sign symmetry, several modes)."""
        out = []
        rec = self.last
        if rec is not None and not rec.converged:
            out.append(f"NOT CONVERGED: the surrogate std {rec.surrogate_std:.4g} m/s (95 % upper bound "
                       f"{rec.surrogate_std_upper:.4g} m/s from the comparison runs) is not below sigma_p "
                       f"{self.sigma:.4g} m/s; the intervals are widened for the surrogate's error and the result "
                       "needs a larger budget (more runs, comparison runs, iterations) before it is trusted")
        for s in self.symmetries:
            for n in s["map"]:
                out.append(f"the sign of {n} is not identifiable (exact symmetry {n} -> -{n}); {n} is reported as |{n}|")
        # modes beyond the mirror images of an exact symmetry (those are explained by it)
        distinct = [m for i, m in enumerate(rec.modes if rec is not None else [])
                    if not ("mirror_image_of" in m and m["mirror_image_of"] - 1 < i)]
        if len(distinct) > 1:
            out.append(f"the posterior has {len(distinct)} separated modes besides mirror images (all listed under "
                       "'modes'); a mean over all of them may lie between modes")
        return out

    @property
    def last(self) -> IterationRecord | None:
        return self.records[-1] if self.records else None

    @property
    def runs_made(self) -> int:
        return int(sum(r.runs_made for r in self.records))

    @property
    def runs_reused(self) -> int:
        return int(sum(r.runs_reused for r in self.records))

    @property
    def hbm_runs(self) -> int:
        """Distinct HBM runs of the design (made now or found in the store), all iterations."""
        return int(sum(r.runs_new for r in self.records))

    @property
    def bands(self) -> dict | None:
        return self.records[-1].bands if self.records else None

    def summary(self) -> dict:
        """The ``summary.json`` dict (keys of issue #3 plus details)."""
        rec = self.last
        params = {}
        post = self.posterior
        if rec is not None:
            flipped = set(self.unidentifiable_signs)
            x = post.samples.copy()
            for j, nm in enumerate(self.names):
                if nm in flipped:
                    x[:, j] = np.abs(x[:, j])
            pa = Posterior(samples=x, weights=post.weights, names=self.names)
            m, sd = pa.mean(), pa.std()
            q = pa.quantile([0.025, 0.25, 0.75, 0.975])
            for j, nm in enumerate(self.names):
                ent = {"mean": float(m[j]), "std": float(sd[j]),
                       "cov": float(sd[j] / abs(m[j])) if m[j] != 0 else float("inf"),
                       "ci95": [float(q[0, j]), float(q[3, j])], "ci50": [float(q[1, j]), float(q[2, j])],
                       "sign_identifiable": nm not in flipped}
                if nm in flipped:
                    w = post._w()
                    ent["quantity"] = f"|{nm}|"
                    ent["p_negative"] = float(w @ (post.samples[:, j] < 0))
                params[nm] = ent
        status = self.status
        if status == "completed" and rec is not None and not rec.converged:
            status = "not converged"
        out = {
            "method": self.method,
            "parameters": params,
            "log_evidence": None if rec is None else rec.log_evidence,
            "runs_made": self.runs_made,
            "runs_reused": self.runs_reused,
            "iterations": len(self.records),
            "fraction_in_band": None if rec is None else rec.fraction_in_band,
            "wall_time_s": self.wall_time_s,
            "symmetries": self.symmetries,
            "symmetry_notes": list(self.symmetry_report.get("notes", [])),
            "modes": [] if rec is None else rec.modes,
            "converged": None if rec is None else bool(rec.converged),
            "warnings": self.warnings,
            # details
            "status": status,
            "message": self.message,
            "model": self.model,
            "dof": self.dof,
            "sampler": self.sampler,
            "sigma": self.sigma,
            "seed": self.seed,
            "hbm_runs": self.hbm_runs,
            "runs_held": [r.runs_held for r in self.records],
            "log_evidence_error": None if rec is None else rec.log_evidence_error,
            "fraction_in_aleatory_band": None if rec is None else rec.fraction_in_aleatory_band,
            "in_band": [] if rec is None else [bool(b) for b in rec.in_band],
            "n_observations": 0 if self.observations is None else len(self.observations),
            "prior": {nm: [float(self.prior_lower[j]), float(self.prior_upper[j])]
                      for j, nm in enumerate(self.names)} if self.prior_lower is not None else {},
            "accuracy": None if rec is None else rec.accuracy,
            "surrogate_std": None if rec is None else rec.surrogate_std,
            "settings": self.settings,
            "mirrored": bool(rec is not None and rec.full_posterior is not None),
            "boxes": [] if rec is None else [{"lower": list(map(float, b_[0])), "upper": list(map(float, b_[1]))}
                                             for b_ in rec.boxes],
        }
        return _jsonable(out)

    def iterations_table(self) -> list[dict]:
        return [r.to_row() for r in self.records]

    def save(self, directory, full: bool = False) -> Path:
        """Write ``posterior.csv``, ``iterations.csv``, ``bands.csv``, ``summary.json`` (+ ``records.json``)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        if self.posterior is not None:
            self.posterior.to_csv(d / "posterior.csv")
        else:
            (d / "posterior.csv").write_text(",".join(list(self.names) + ["weight"]) + "\n")
        rows = self.iterations_table()
        _write_csv(d / "iterations.csv", rows, header=None if rows else ["iteration"])
        b = self.bands
        if b is not None:
            keys = BAND_KEYS if "amplitude" in b else [k for k in ARCLENGTH_BAND_KEYS if k in b]
            n = len(b[keys[0]])
            _write_csv(d / "bands.csv", [{k: float(b[k][i]) for k in keys} for i in range(n)], header=list(keys))
        else:
            _write_csv(d / "bands.csv", [], header=list(BAND_KEYS))
        from ..provenance import stamp

        (d / "summary.json").write_text(json.dumps(stamp(self.summary()), indent=2))
        if self.posterior is not None:
            from ..inference.arviz_io import write_netcdf

            write_netcdf(self, d / "posterior.nc", seed=0 if self.seed is None else int(self.seed))
        if full:
            (d / "records.json").write_text(json.dumps({
                "records": [r.to_dict() for r in self.records],
                "observations": None if self.observations is None else self.observations.to_dict()}))
        return d

    @classmethod
    def load(cls, directory) -> "IdentificationResult":
        """Read a directory written by :meth:`save` (records in full only if ``records.json`` exists)."""
        d = Path(directory)
        s = json.loads((d / "summary.json").read_text())
        names = tuple(s["parameters"]) or tuple(s.get("prior", {}))
        records, obs = [], None
        if (d / "records.json").exists():
            doc = json.loads((d / "records.json").read_text())
            records = [IterationRecord.from_dict(r) for r in doc["records"]]
            if doc.get("observations"):
                obs = Observations.from_dict(doc["observations"])
        prior = s.get("prior", {})
        return cls(method=s["method"], sampler=s.get("sampler", ""), names=names, sigma=s.get("sigma", float("nan")),
                   records=records, observations=obs, status=s.get("status", ""), message=s.get("message", ""),
                   wall_time_s=s.get("wall_time_s", 0.0), model=s.get("model", ""), dof=s.get("dof", ""),
                   prior_lower=np.array([prior[n][0] for n in names]) if prior else None,
                   prior_upper=np.array([prior[n][1] for n in names]) if prior else None,
                   seed=s.get("seed"), settings=s.get("settings", {}),
                   symmetry_report={"symmetries": s.get("symmetries", []), "notes": s.get("symmetry_notes", [])})


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return repr(float(v)) if math.isfinite(v) else ""
    return v


def _write_csv(path, rows, header=None):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        keys = header if header is not None else (list(rows[0]) if rows else [])
        w.writerow(keys)
        for r in rows:
            w.writerow([_fmt(r.get(k)) for k in keys])


def _touching(post: Posterior, lo, hi, lo0, hi0, edge: float = 0.05, mass: float = 0.02):
    """Box edges (inside the initial prior) that the posterior presses against: more than ``mass``
    of its weight lies within ``edge`` box widths of the edge.  ``(low_touch, high_touch)`` bool arrays.

    An untruncated Gaussian posterior in its own 3-sigma box puts 0.35 % there, one cut at 1.4 sigma 3.8 %."""
    w = hi - lo
    x = post.samples
    wts = np.full(x.shape[0], 1.0 / x.shape[0]) if post.weights is None else post.weights
    eps = 1e-9 * (hi0 - lo0)
    m_lo = wts @ (x <= lo + edge * w)
    m_hi = wts @ (x >= hi - edge * w)
    return (m_lo > mass) & (lo > lo0 + eps), (m_hi > mass) & (hi < hi0 - eps)


def _box_from_posterior(post: Posterior, lo, hi, rule: str, k: float, lo0, hi0, extend=None):
    """Next prior box: the posterior's box (3-sigma rule or support) within the initial prior.

    ``extend = (low_touch, high_touch)``: the posterior pressed against those edges of the current
    box in what should have been the last iteration; the next box then contains the current one and
    reaches half a box width beyond each pressed edge."""
    if rule == "3sigma":
        m, s = post.mean(), post.std()
        nlo, nhi = m - k * s, m + k * s
    else:
        q = post.quantile([0.001, 0.999])
        w = q[1] - q[0]
        nlo, nhi = q[0] - 0.05 * w, q[1] + 0.05 * w
    if extend is not None:
        t_lo, t_hi = extend
        w = hi - lo
        nlo, nhi = np.minimum(nlo, lo), np.maximum(nhi, hi)
        nlo = np.where(t_lo, np.minimum(nlo, lo - 0.5 * w), nlo)
        nhi = np.where(t_hi, np.maximum(nhi, hi + 0.5 * w), nhi)
    nlo, nhi = np.maximum(lo0, nlo), np.minimum(hi0, nhi)
    tiny = 1e-6 * (hi0 - lo0)
    bad = ~(nhi - nlo > tiny)
    if np.any(bad):
        c = 0.5 * (nlo + nhi)
        nlo = np.where(bad, np.maximum(lo0, c - tiny), nlo)
        nhi = np.where(bad, np.minimum(hi0, c + tiny), nhi)
    return nlo, nhi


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
    method : "sdb" | "idb" | "pidb"
    sampler : "tmcmc" | "mcmc" | "smc"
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
                 harmonics=5, seed=1, store=None, executor=None, progress=None, run_function=None, **settings):
        if method not in METHODS:
            raise ParameterError(f"parameter 'method' must be one of {', '.join(METHODS)}, got {method!r}")
        if sampler not in SAMPLERS:
            raise ParameterError(f"parameter 'sampler' must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
        unknown = set(settings) - {f.name for f in fields(IdentificationSettings)}
        if unknown:
            raise ParameterError(f"unknown identification setting(s): {', '.join(sorted(unknown))}")
        self.settings = IdentificationSettings(**settings)
        st = self.settings
        if isinstance(params, str):
            params = [p.strip() for p in params.split(",") if p.strip()]
        self.names = tuple(params)
        if not self.names:
            raise ParameterError("parameter 'params' must name at least one parameter")
        prior = dict(prior or {})
        missing = [n for n in self.names if n not in prior]
        if missing:
            raise ParameterError(f"no prior range for parameter(s) {missing}; give --prior NAME=LO:HI")
        extra = [n for n in prior if n not in self.names]
        if extra:
            raise ParameterError(f"prior given for {extra}, which are not among the identified parameters {self.names}")
        self.lower0 = np.array([float(prior[n][0]) for n in self.names])
        self.upper0 = np.array([float(prior[n][1]) for n in self.names])
        Uniform(self.lower0, self.upper0, self.names)  # validates the box
        if not isinstance(observations, Observations):
            raise ParameterError(f"parameter 'observations' must be an Observations, got {type(observations).__name__}")
        self.obs = observations
        self.dof = str(dof)
        if observations.dof and observations.dof != self.dof:
            raise ParameterError(f"observations are of DoF {observations.dof!r}, the identification of {self.dof!r}")
        sigma = float(sigma)
        if not (math.isfinite(sigma) and sigma > 0):
            raise ParameterError(f"parameter 'sigma' must be positive and finite, got {sigma!r}")
        self.sigma = sigma
        self.method = method
        self.sampler = sampler
        self.harmonics = int(harmonics)
        self.seed = int(seed)
        self.model = str(model)
        self.progress = progress
        if st.measure not in ("amp", "a1"):
            raise ParameterError(f"setting 'measure' must be 'amp' or 'a1', got {st.measure!r}")
        if st.features not in FEATURES:
            raise ParameterError(f"setting 'features' must be one of {', '.join(FEATURES)}, got {st.features!r}")
        if isinstance(st.hopf_index, bool) or not isinstance(st.hopf_index, (int, np.integer)) or st.hopf_index < 0:
            raise ParameterError(f"setting 'hopf_index' must be an integer >= 0, got {st.hopf_index!r}")
        if isinstance(st.n_arclength, bool) or not isinstance(st.n_arclength, (int, np.integer)) or st.n_arclength < 4:
            raise ParameterError(f"setting 'n_arclength' must be an integer >= 4, got {st.n_arclength!r}")
        if st.sigma_amp is not None and not (math.isfinite(float(st.sigma_amp)) and float(st.sigma_amp) > 0):
            raise ParameterError(f"setting 'sigma_amp' must be positive, got {st.sigma_amp!r}")
        # feature mode: None while "auto" waits for the first batch of runs
        if st.features == "auto":
            stem = Path(self.model).stem.lower() if self.model.lower().endswith(".toml") else self.model.lower()
            self.features = "arclength" if stem in ARCLENGTH_MODELS else None
        else:
            self.features = st.features
        self._features0 = self.features
        if st.box_rule not in ("3sigma", "support"):
            raise ParameterError(f"setting 'box_rule' must be '3sigma' or 'support', got {st.box_rule!r}")
        for name in ("n_increment", "n_validation", "n_grid", "n_iterations", "max_iterations", "n_band_samples"):
            v = getattr(st, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (2 if name == "n_grid" else 1):
                raise ParameterError(f"setting {name!r} must be a positive integer, got {v!r}")
        # IDB / PIDB defaults calibrated on the rig (bench/results/calibration_budget.json: min_train 60,
        # accuracy 0.005 put the 50 % and 95 % coverages inside the binomial band; the thesis' A = 0.02
        # with min_train 2 N0 gave Ka2 coverages 0.33 and 0.85, bench/results/calibration.json)
        self.accuracy = st.accuracy if st.accuracy is not None else 0.005
        self.max_train = st.max_train if st.max_train is not None else (400 if method == "sdb" else 160)
        self.min_train = st.min_train if st.min_train is not None else (
            min(300, self.max_train) if method == "sdb" else min(60, self.max_train))
        if self.max_train < st.n_increment:
            raise ParameterError(f"setting 'max_train' ({self.max_train}) must be >= n_increment ({st.n_increment})")

        # grid, speed range and the run description
        a = observations.amplitude
        lo_a, hi_a = st.amplitude_range if st.amplitude_range is not None else (0.25 * a.min(), 1.15 * a.max())
        if not (0 < lo_a < hi_a):
            raise ParameterError(f"setting 'amplitude_range' must satisfy 0 < low < high, got {(lo_a, hi_a)}")
        self.grid = np.linspace(lo_a, hi_a, int(st.n_grid))
        if st.v_max is None:
            from ..linear import linear_analysis
            from .runs import build_system

            base = build_system(self.model, st.form, {n: 0.5 * (l + h) for n, l, h in
                                                      zip(self.names, self.lower0, self.upper0)})
            v_lo = 0.0 if st.v_min is None else float(st.v_min)
            la = linear_analysis(base, v_lo, max(100.0, 3 * float(observations.V.max()), 450.0 if st.hopf_index else 0.0))
            onsets = [c.V for c in la.flutter if c.direction > 0]
            k = int(st.hopf_index)
            vh = onsets[k] if len(onsets) > k else float(observations.V.max())
            self.v_max = 1.5 * max(vh, float(observations.V.max()))
        else:
            self.v_max = float(st.v_max)
        opts = {"v_max": self.v_max, "max_step": float(st.max_step), "max_points": int(st.max_points),
                "amplitude_stop": float(1.02 * hi_a), "measure": st.measure}
        if st.hopf_index:
            opts["hopf_index"] = int(st.hopf_index)
        if st.v_min is not None:
            opts["v_min"] = float(st.v_min)
            if not float(st.v_min) < self.v_max:
                raise ParameterError(f"setting 'v_min' ({st.v_min}) must be below v_max ({self.v_max})")
        self.spec = RunSpec(self.model, self.names, self.dof, self.harmonics, form=st.form, options=opts)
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
        # arclength metric and cut of every run (fixed, so that all runs line up)
        Vo = observations.V
        self._arc = {"n": int(st.n_arclength), "V_scale": max(float(np.ptp(Vo)), 0.05 * float(np.mean(Vo))),
                     "amp_scale": float(hi_a),
                     "v_range": (-math.inf if st.v_min is None else float(st.v_min), self.v_max),
                     "amp_max": float(hi_a)}
        # store and executor
        if store is None or isinstance(store, RunStore):
            self.store = store
        else:
            self.store = RunStore(store)
        # the high-fidelity run (item -> branch dict, picklable); another function (a closed-form branch in
        # the tests) must return the same keys as hbm_branch
        self._run_fn = hbm_branch if run_function is None else run_function
        self._own_executor = executor is None
        self._executor = executor
        self._cancel = False
        self.records: list[IterationRecord] = []
        self._status, self._message = "running", ""
        self._t0 = None
        self._wall = 0.0
        # pool of every run of this identification: theta row bytes -> (theta, V, logmu)
        self._failures: list[str] = []
        self._pool: dict[bytes, tuple] = {}
        self._pool_order: list[bytes] = []

    # ------------------------------------------------------------------ public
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
            settings=_jsonable({**asdict(self.settings), "accuracy": self.accuracy, "max_train": self.max_train,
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
        self.features = self._features0
        self._pool, self._pool_order, self._failures = {}, [], []
        self._status, self._message = "running", ""
        self._cancel = False
        self._wall = 0.0
        self._t0 = time.perf_counter()
        try:
            yield from self._iterate()
            if self._status == "running":
                self._status = "completed" if (not self.records or self.records[-1].converged) else "not converged"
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

    def _run_batch(self, X, n, counts):
        """Run (or fetch) the HBM runs of X through executor and store; return V features (m, g)."""
        self._check_cancel()
        X = np.asarray(X, dtype=float)
        items = [self.spec.item(x) for x in X]
        label = f"iteration {n}: HBM runs"

        def prog(done, total):
            self._report(done / max(total, 1), f"{label} {done}/{total}")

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
        if self.features is None:  # "auto": arclength as soon as one run is not monotone in amplitude
            mono = all(is_monotone(r) for r in out.results)
            self.features = "amplitude" if mono else "arclength"
            self._report(1.0, f"iteration {n}: {'all runs monotone in amplitude' if mono else 'a run is not monotone in amplitude'}: "
                              f"{self.features} features")
        a = self._arc
        for x, res in zip(X, out.results):
            Vg, lm = branch_features(res, self.grid, self.v_max)
            arc = arclength_branch_features(res, a["n"], a["V_scale"], a["amp_scale"], a["v_range"], a["amp_max"])
            k = x.tobytes()
            if k not in self._pool:
                self._pool_order.append(k)
            self._pool[k] = (x.copy(), (Vg, lm), arc)
        return np.array([self._feat(x)[0] for x in X]).reshape(X.shape[0], -1)

    def _feat(self, x):
        """Feature arrays of a pooled run in the current mode: (V, logmu) or (V, amp, mu_max) along s."""
        e = self._pool.get(np.asarray(x, dtype=float).tobytes())
        if e is None:
            g = self._n_features
            return tuple(np.full(g, np.nan) for _ in range(2 if self.features == "amplitude" else 3))
        return e[1] if self.features == "amplitude" else e[2]

    @property
    def _n_features(self) -> int:
        return int(self.grid.size) if self.features == "amplitude" else int(self._arc["n"])

    def _held(self, boxes):
        X, V = [], []
        for k in self._pool_order:
            x = self._pool[k][0]
            f = self._feat(x)
            inside = any(np.all(x >= lo) and np.all(x <= hi) for lo, hi in boxes)
            if inside and all(np.all(np.isfinite(a)) for a in f):
                X.append(x)
                V.append(f[0])
        d = len(self.names)
        if not X:
            return np.empty((0, d)), np.empty((0, self._n_features))
        return np.array(X), np.array(V)

    def _lhs(self, boxes, masses, n_runs, gen):
        """Latin-hypercube designs in every box, ``n_runs`` shared out by mass (at least 2 per box)."""
        if len(boxes) == 1:
            return latin_hypercube(boxes[0][0], boxes[0][1], n_runs, gen)
        parts = [latin_hypercube(lo, hi, k, gen) for (lo, hi), k in zip(boxes, allocate(n_runs, masses, 2))]
        return np.vstack(parts)

    def _train(self, n, boxes, masses, Xh, Vh, counts, max_train):
        """Algorithm 1 in the box [lo, hi]: LHS increments until the validation RRMS settles.

        Stops when ``|A_i - A_{i-1}| <= accuracy`` has held ``patience`` times in a row and at least
        ``min_train`` new training runs were drawn, or when another increment would exceed
        ``max_train`` training runs (held ones included)."""
        st = self.settings
        gen = self._rng(n, 0)
        d = len(self.names)
        N0, nv = int(st.n_increment), int(st.n_validation)
        min_new = self.min_train
        lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
        Xv = self._lhs(boxes, masses, nv, gen)
        new = self._lhs(boxes, masses, N0, gen)
        both = self._run_batch(np.vstack([Xv, new]), n, counts)
        Yv, Yn = both[:Xv.shape[0]], both[Xv.shape[0]:]
        Xt = np.vstack([Xh.reshape(-1, d), new])
        Yt = np.vstack([Vh.reshape(-1, Yn.shape[1]), Yn])
        n_new = N0
        seed = int(gen.integers(0, 2**31 - 1))
        prev, streak, history = None, 0, []
        status = "running"
        while True:
            ok = int(np.all(np.isfinite(Yt), axis=1).sum())
            if ok < 2:
                first = self._failures[0] if self._failures else "features not finite"
                raise ConvergenceError(f"iteration {n}: only {ok} of {Yt.shape[0]} HBM runs in the box "
                                       f"{lo.tolist()} - {hi.tolist()} gave a usable branch; first failure: {first}")
            model = MultiOutputKriging(bounds=np.vstack([lo, hi]), random_state=seed, nu=st.nu).fit(Xt, Yt)
            mean, std = model.predict(Xv, return_std=True)
            A = rrms(Yv, mean)
            conv = abs(A - prev) if prev is not None else float("nan")
            streak = streak + 1 if (prev is not None and conv <= self.accuracy) else 0
            with np.errstate(invalid="ignore"):
                mstd = np.nanmean(np.where(np.isfinite(Yv), std, np.nan), axis=0)
            prev = A
            history.append({"n_train": int(Xt.shape[0]), "n_new": int(n_new), "rrms": float(A), "conv": float(conv),
                            "mean_std": float(np.nanmean(mstd))})
            self._report(1.0, f"iteration {n}: surrogate of {Xt.shape[0]} runs, RRMS {A:.4f}")
            if streak >= int(st.patience) and n_new >= min_new:
                status = "converged"
            elif Xt.shape[0] + N0 > max_train:
                status = "max_train"
            if status != "running":
                break
            self._check_cancel()
            new = self._lhs(boxes, masses, N0, gen)
            Yn = self._run_batch(new, n, counts)
            Xt, Yt = np.vstack([Xt, new]), np.vstack([Yt, Yn])
            n_new += N0
        return SimpleNamespace(X_train=Xt, Y_train=Yt, X_val=Xv, Y_val=Yv, surrogate=model, mean_std=mstd,
                               history=history, status=status)

    def _iterate(self):
        st = self.settings
        lo, hi = self.lower0.copy(), self.upper0.copy()
        boxes, masses = [(lo.copy(), hi.copy())], [1.0]
        extensions = 0
        n = 0
        runs_so_far = 0
        while True:
            n += 1
            t_it = time.perf_counter()
            times = {}
            self._check_cancel()
            lo = np.min([b[0] for b in boxes], axis=0)
            hi = np.max([b[1] for b in boxes], axis=0)
            Xh, Vh = self._held(boxes)
            n_held = Xh.shape[0]
            counts = {"made": 0, "reused": 0, "failed": 0}
            max_train = self.max_train
            if st.max_runs is not None:
                remaining = int(st.max_runs) - runs_so_far
                max_train = min(max_train, n_held + max(remaining - st.n_validation, 2 * st.n_increment))
            max_train = max(max_train, n_held + st.n_increment)
            where = "; ".join(f"{np.round(b[0], 6).tolist()} - {np.round(b[1], 6).tolist()}" for b in boxes)
            self._report(0.0, f"iteration {n}: training in {'box' if len(boxes) == 1 else f'{len(boxes)} mode boxes'} "
                              f"{where} ({n_held} runs held)")
            t0 = time.perf_counter()
            tres = self._train(n, boxes, masses, Xh, Vh, counts, int(max_train))
            history = tres.history
            times["training_s"] = time.perf_counter() - t0
            runs_so_far += counts["made"] + counts["reused"]

            # surrogates (V from Algorithm 1, log mu_max on the same runs)
            t0 = time.perf_counter()
            Xt = tres.X_train
            arcl = self.features == "arclength"
            rs = int(self._rng(n, 3).integers(2**31 - 1))
            if arcl:
                F = [self._feat(x) for x in Xt]
                At = np.array([f[1] for f in F])
                Mt = np.array([f[2] for f in F])
                surr = ArclengthLCOSurrogate(self._arc["n"], lo, hi, self.v_max, self._arc["V_scale"],
                                             self._arc["amp_scale"], random_state=rs, nu=st.nu).fit(
                    Xt, tres.Y_train, At, Mt, V_model=tres.surrogate)
                Av = np.array([self._feat(x)[1] for x in tres.X_val])
                cal = surr.calibrate(tres.X_val, tres.Y_val, Av) if st.calibrate_std else {
                    "raw_std": float(np.nanmean(tres.mean_std)), "std_scale": 1.0, "rmse": float("nan")}
            else:
                Mt = np.array([self._feat(x)[1] for x in Xt])
                surr = LCOSurrogate(self.grid, lo, hi, self.v_max, random_state=rs,
                                    nu=st.nu).fit(Xt, tres.Y_train, Mt, V_model=tres.surrogate)
                cal = surr.calibrate(tres.X_val, tres.Y_val) if st.calibrate_std else {
                    "raw_std": float(np.nanmean(tres.mean_std)), "std_scale": 1.0, "rmse": float("nan")}
            sigma_i = float(np.nanmean(tres.mean_std)) * surr.std_scale
            # the surrogate std with 95 % confidence given the m comparison runs it was calibrated on
            # (chi-square upper bound of a std estimated from m runs; m = 20 by default gives a factor 1.36,
            # a demo budget's m = 3 a factor 2.92): PIDB's stopping test and the "converged" flag use it
            m_val = int(np.sum(np.all(np.isfinite(tres.Y_val), axis=1)))
            sigma_up = sigma_i * math.sqrt(m_val / chi2.ppf(0.05, m_val)) if m_val > 0 else math.inf
            rr = float(tres.history[-1]["rrms"])
            times["surrogate_s"] = time.perf_counter() - t0

            # width parameter and convergence (Algorithm 2, lines 22-30)
            if self.method == "sdb":
                sig, last, msg = self.sigma, True, "single iteration"
            elif self.method == "idb":
                L = int(st.n_iterations)
                sig = max(L + 1 - n, 1) * self.sigma  # (extension iterations beyond L use sigma_p)
                last = n >= L
                msg = f"IDB iteration {n} of {L}"
            else:
                if sigma_up < self.sigma:
                    sig, last, msg = self.sigma, True, (f"surrogate std {sigma_i:.4g} (95 % bound {sigma_up:.4g}) < "
                                                        f"sigma_p {self.sigma:.4g}: converged")
                elif n >= st.max_iterations:
                    sig, last, msg = self.sigma, True, (f"max_iterations {st.max_iterations} reached with surrogate "
                                                        f"std {sigma_i:.4g} >= sigma_p {self.sigma:.4g}")
                else:  # (never narrower than sigma_p: the std may be below it while its bound is not)
                    sig, last, msg = max(sigma_i, self.sigma), False, f"sigma_p^{n} = surrogate std {sigma_i:.4g}"
            self._check_cancel()

            # Bayesian updating
            t0 = time.perf_counter()
            prior = Uniform(lo, hi, self.names) if len(boxes) == 1 else BoxUnion(boxes, self.names)
            sig_l = sig
            add_std = st.surrogate_variance and not (self.method == "pidb" and not last)
            if add_std:
                sig_l = math.hypot(sig, sigma_i)
            if arcl:
                # the curve distance adds the surrogate's own std at each curve point (add_std), so the
                # V width passed is sigma_p^n; sigma_likelihood records the mean total width
                sa0 = (0.05 * self.obs.amplitude if st.sigma_amp is None
                       else np.full(len(self.obs), float(st.sigma_amp)))
                ll = arclength_likelihood(surr, self.obs, sig, sa0 * (sig / self.sigma), st.stability_weight,
                                          st.stability_floor, include_predictive_std=add_std)
            else:
                ll = LCOLikelihood(surr, self.obs, sig_l, st.stability_weight, st.stability_floor)
            post = self._sample(ll, prior, n)
            if post.diagnostics.get("status") == "cancelled":
                raise _Cancelled()
            # a surrogate whose std is not below the data width has not converged: its error is common to
            # every observation (a shift of the whole curve), which independent widths shrink by
            # 1/sqrt(N); tempering the likelihood by beta = 1 / (1 + N sigma_i^2 / sigma_p^2) restores the
            # posterior variance of a shift parameter, sigma_p^2 / N + sigma_i^2 (reported intervals only)
            converged = bool(sigma_up < self.sigma)
            widened = None
            if last and not converged:
                beta = 1.0 / (1.0 + len(self.obs) * min(sigma_up, 1e6 * self.sigma) ** 2 / self.sigma ** 2)
                widened = self._sample(_Tempered(ll, beta), prior, n, stage=4)
                if widened.diagnostics.get("status") == "cancelled":
                    raise _Cancelled()
                widened.diagnostics["tempering_beta"] = beta
            times["sampling_s"] = time.perf_counter() - t0
            # separated modes (of the fundamental-domain posterior)
            t0 = time.perf_counter()
            modes = find_modes(post, lo, hi, min_mass=float(st.min_mode_mass), rng=self._rng(n, 5))[:int(st.max_modes)]
            times["modes_s"] = time.perf_counter() - t0

            # polymorphic UQ
            t0 = time.perf_counter()
            draws = post.resample(int(st.n_band_samples), self._rng(n, 2))
            if arcl:
                bands = arclength_bands(surr, draws, pbox_width=st.pbox_width)
                frac, inside = arclength_fraction_in_band(bands, self.obs, "polymorphic")
                frac_a, _ = arclength_fraction_in_band(bands, self.obs, "aleatory")
            else:
                bands = pbox_bands(surr, draws, pbox_width=st.pbox_width)
                frac, inside = fraction_in_band(bands, self.obs, "polymorphic")
                frac_a, _ = fraction_in_band(bands, self.obs, "aleatory")
            times["bands_s"] = time.perf_counter() - t0

            # every mode keeps a box: the mode's own box, or its current box extended where it presses
            extend = [None] * len(modes)
            mode_box = []
            for i, md in enumerate(modes):
                mp = mode_posterior(post, md.members)
                bi = int(np.argmax([np.sum(np.all((mp.samples >= b[0]) & (mp.samples <= b[1]), axis=1) * mp._w())
                                    for b in boxes]))
                mode_box.append(boxes[bi])
            if last and self.method != "sdb" and st.max_extensions > 0:
                pressed = []
                for i, md in enumerate(modes):
                    mp = mode_posterior(post, md.members)
                    t_lo, t_hi = _touching(mp, mode_box[i][0], mode_box[i][1], self.lower0, self.upper0,
                                           mass=0.02)
                    if t_lo.any() or t_hi.any():
                        extend[i] = (t_lo, t_hi)
                        pressed += [f"{nm} {'low' if a else 'high'}" + (f" (mode {i + 1})" if len(modes) > 1 else "")
                                    for nm, a, b in zip(self.names, t_lo, t_hi) if a or b]
                if pressed:
                    if extensions < st.max_extensions:
                        last = False
                        extensions += 1
                        msg += f"; posterior presses against the box ({', '.join(pressed)}): box extended"
                    else:
                        msg += (f"; posterior presses against the box ({', '.join(pressed)}) after {extensions} "
                                "extension(s): the box may truncate the posterior")
                        extend = [None] * len(modes)
            if last and not converged:
                msg += (f"; NOT CONVERGED: surrogate std {sigma_i:.4g} (95 % upper bound {sigma_up:.4g} from {m_val} "
                        f"comparison runs) not below sigma_p {self.sigma:.4g}, intervals widened "
                        f"for the surrogate's error (likelihood tempered by {widened.diagnostics['tempering_beta']:.3g})")
            rep_post = widened if widened is not None else post
            mean, std = rep_post.mean(), rep_post.std()
            ci_lo, ci_hi = rep_post.interval(0.95)
            with np.errstate(divide="ignore", invalid="ignore"):
                cov = np.where(mean != 0, std / np.abs(mean), np.inf)
            # evidence relative to the whole initial prior box (fundamental domain and mirror counted)
            vol = float(prior.log_volume - np.sum(np.log(self.prior_upper_full - self.prior_lower_full)))
            full = None
            if self._mirror:
                full, factor = mirror(rep_post, self.symmetry, self.prior_lower_full, self.prior_upper_full)
                _, f_post = mirror(post, self.symmetry, self.prior_lower_full, self.prior_upper_full)
                vol += math.log(f_post)
            lz_box = post.log_evidence
            lz = None if lz_box is None else float(lz_box) + vol
            shown = full if full is not None else rep_post
            lo_f = self.prior_lower_full if full is not None else lo
            hi_f = self.prior_upper_full if full is not None else hi
            mode_dicts = []
            for md in find_modes(shown, lo_f, hi_f, min_mass=float(st.min_mode_mass), rng=self._rng(n, 6)):
                dct = md.to_dict(self.names)
                mode_dicts.append(dct)
            if self.symmetry is not None and len(mode_dicts) > 1:  # name the mirror images
                for i, a_ in enumerate(mode_dicts):
                    m_a = self.symmetry.apply([a_["mean"][nm] for nm in self.names])
                    for j, b_ in enumerate(mode_dicts):
                        m_b = np.array([b_["mean"][nm] for nm in self.names])
                        sd = np.array([max(a_["std"][nm], b_["std"][nm], 1e-12) for nm in self.names])
                        if i != j and np.all(np.abs(m_a - m_b) <= 2.0 * sd):
                            a_["mirror_image_of"] = j + 1
            acc = float(np.mean(post.acceptance_rates)) if len(post.acceptance_rates) else float("nan")
            rec = IterationRecord(
                index=n, names=self.names, sigma_p=float(sig), sigma_likelihood=float(sig_l), prior_lower=lo.copy(), prior_upper=hi.copy(),
                theta_train=Xt.copy(), is_new=np.arange(Xt.shape[0]) >= n_held, theta_validation=tres.X_val.copy(),
                runs_made=counts["made"], runs_reused=counts["reused"], runs_held=n_held, runs_failed=counts["failed"],
                rrms=rr, surrogate_std=sigma_i, surrogate_std_raw=float(np.nanmean(tres.mean_std)),
                std_scale=float(surr.std_scale), validation_rmse=float(cal["rmse"]), training_history=history, training_status=tres.status,
                posterior=post, mean=mean, std=std, cov=cov, ci95_low=ci_lo, ci95_high=ci_hi, log_evidence=lz,
                log_evidence_box=None if lz_box is None else float(lz_box),
                log_evidence_error=post.log_evidence_error, acceptance=acc, bands=bands, in_band=inside,
                fraction_in_band=frac, fraction_in_aleatory_band=frac_a, last=last, message=msg,
                wall_time_s=time.perf_counter() - t_it, stage_times_s=times, surrogate=surr, observations=self.obs,
                settings={"v_max": self.v_max, "features": self.features,
                          # arclength likelihood: amplitude width per m/s of V width (sigma_sensitivity)
                          **({"sigma_amp_per_sigma": (sa0 / self.sigma).tolist()} if arcl else {})},
                boxes=[(b_[0].copy(), b_[1].copy()) for b_ in boxes], modes=mode_dicts, full_posterior=full,
                converged=converged, widened_posterior=widened, surrogate_std_upper=float(sigma_up))
            self.records.append(rec)
            self._message = msg
            yield rec
            if last:
                return
            if len(modes) <= 1:
                nb = _box_from_posterior(post, lo, hi, st.box_rule, st.box_sigmas, self.lower0, self.upper0,
                                         extend=extend[0] if extend else None)
                boxes, masses = [nb], [1.0]
            else:  # a box per mode (thesis boxes around one mode would drop the others)
                boxes = [_box_from_posterior(mode_posterior(post, md.members), mb[0], mb[1], st.box_rule,
                                             st.box_sigmas, self.lower0, self.upper0, extend=ex)
                         for md, mb, ex in zip(modes, mode_box, extend)]
                masses = [md.mass for md in modes]
                self._report(1.0, f"iteration {n}: {len(modes)} separated modes (masses "
                                  f"{', '.join(f'{m:.2f}' for m in masses)}): one box each")

    def _sample(self, ll, prior, n, stage=1):
        st = self.settings
        fn = SAMPLERS[self.sampler]
        ns = st.n_samples if st.n_samples is not None else (4000 if self.sampler == "mcmc" else 1000)
        opts = dict(st.sampler_options)
        if self.sampler == "mcmc":
            opts.setdefault("evidence", True)
        label = f"iteration {n}: {self.sampler.upper()}"

        def prog(frac, message):
            self._report(frac, f"{label}: {message}")

        return fn(ll, prior, n_samples=int(ns), rng=self._rng(n, stage), progress=prog, cancel=lambda: self._cancel,
                  **opts)


class _Tempered:
    """``beta * log L`` (a log-likelihood callable on ``(n, d)``), for the widened posterior."""

    def __init__(self, ll, beta):
        self.ll, self.beta = ll, float(beta)

    def __call__(self, theta):
        return self.beta * np.asarray(self.ll(theta), dtype=float)
