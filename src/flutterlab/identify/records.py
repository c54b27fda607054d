"""Records of an identification: one :class:`IterationRecord` per iteration and the
:class:`IdentificationResult` they add up to, with saving and loading.

Files (:meth:`IdentificationResult.save`): ``posterior.csv``, ``posterior.nc`` (ArviZ),
``iterations.csv`` (:meth:`IterationRecord.to_row`, the columns of thesis Tables 5.2-5.3), ``bands.csv``,
``summary.json`` (and ``records.json`` in full).  JSON and CSV follow :mod:`flutterlab.serialize`
(NaN -> null / empty field, +-inf -> "inf" / "-inf").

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

Evidence.  Each iteration's sampler gives ``log Z`` with respect to that iteration's box prior;
``log_evidence`` is corrected to the initial prior by ``log(vol box / vol initial)`` (exact when the
posterior has no mass outside the box, which is how the box is chosen).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ..inference import Posterior
from ..serialize import dumps, float_from_json, jsonable, write_csv
from .observations import Observations
from .pbox import ARCLENGTH_BAND_KEYS, BAND_KEYS

__all__ = ["IterationRecord", "IdentificationResult", "moments"]


def moments(post: Posterior) -> dict:
    """The record fields ``mean, std, cov`` (std / |mean|; inf at mean 0), ``ci95_low, ci95_high`` of ``post``."""
    mean, std = post.mean(), post.std()
    ci_lo, ci_hi = post.interval(0.95)
    with np.errstate(divide="ignore", invalid="ignore"):
        cov = np.where(mean != 0, std / np.abs(mean), np.inf)
    return {"mean": mean, "std": std, "cov": cov, "ci95_low": ci_lo, "ci95_high": ci_hi}


def _floats(v) -> np.ndarray:
    """A (nested) list written by :func:`~flutterlab.serialize.jsonable` as a float array."""
    if isinstance(v, list):
        return np.asarray([_floats(x) for x in v], dtype=float) if v else np.asarray(v, dtype=float)
    return np.asarray(float_from_json(v) if (v is None or isinstance(v, str)) else v, dtype=float)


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
    #: edges of the last box (inside the initial prior) that the posterior presses against after the last allowed
    #: extension (``"Ka2 low"``): the box truncates the posterior, whose intervals then cannot be trusted
    box_truncated: list = field(default_factory=list)

    @property
    def trusted(self) -> bool:
        """Converged and not truncated by its box: the status ``"completed"`` (else ``"not converged"``)."""
        return bool(self.converged) and not self.box_truncated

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
            out[f.name] = jsonable(v)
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
            kw[k] = _floats(kw[k])
        kw["is_new"] = np.asarray(kw["is_new"], dtype=bool)
        kw["in_band"] = kw["in_band"].astype(bool)
        d_ = len(kw["names"])
        for k in ("theta_train", "theta_validation"):
            kw[k] = kw[k].reshape(-1, d_)
        kw["bands"] = {k: np.asarray([float_from_json(v) for v in kw["bands"][k]], dtype=float)
                       for k in kw["bands"]}
        for f in fields(cls):  # scalars written as null / "inf" by flutterlab.serialize.jsonable
            if f.type in ("float", "float | None") and isinstance(kw.get(f.name), str):
                kw[f.name] = float_from_json(kw[f.name])
        kw["names"] = tuple(kw["names"])
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in kw.items() if k in known})


#: posterior sd above this fraction of the prior's (uniform box): the data barely inform the parameter (a posterior
#: uniform over 70 % of the prior's width has this ratio; the rig's identified Ka2, Ka3 are at 0.1-0.2)
PRIOR_DOMINATED = 0.7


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
        if rec is not None:  # what the sampler itself could tell (chains not mixed, an unreliable evidence)
            seen = set()
            for post in (rec.posterior, rec.widened_posterior):
                for w in (getattr(post, "diagnostics", None) or {}).get("warnings", []):
                    if w not in seen:
                        seen.add(w)
                        out.append(f"sampler: {w}")
        out += self._prior_dominated()
        if rec is not None and rec.box_truncated:
            out.append(f"BOX TRUNCATES THE POSTERIOR: it presses against the edge(s) {', '.join(rec.box_truncated)} of the "
                       f"last box, inside the prior, and no box extension was left (setting max_extensions); the "
                       f"posterior beyond them is cut off, so the means and intervals may miss the parameters: rerun "
                       f"with a larger max_extensions (it was {self.settings.get('max_extensions', 'n/a')}), a larger "
                       f"budget or a wider prior before the result is trusted")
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
    def reported_quantities(self) -> Posterior | None:
        """:attr:`posterior` over the quantities the result reports: ``|x|`` for a parameter whose sign is not
        identifiable (exact symmetry), the parameter itself otherwise."""
        post = self.posterior
        if post is None:
            return None
        flipped = set(self.unidentifiable_signs)
        x = post.samples.copy()
        for j, nm in enumerate(self.names):
            if nm in flipped:
                x[:, j] = np.abs(x[:, j])
        return Posterior(samples=x, weights=post.weights, names=self.names)

    def _prior_dominated(self) -> list[str]:
        """A warning per parameter whose posterior sd is above ``PRIOR_DOMINATED`` of its prior's (uniform on the
        initial box; the magnitude's when the sign is not identifiable): its interval is the prior's, not the data's."""
        post = self.posterior
        if post is None or self.prior_lower is None or self.prior_upper is None or post.samples.shape[0] < 2:
            return []
        flipped = set(self.unidentifiable_signs)
        pa = self.reported_quantities
        sd, q = pa.std(), pa.quantile([0.025, 0.975])
        out = []
        for j, nm in enumerate(self.names):
            lo, hi = float(self.prior_lower[j]), float(self.prior_upper[j])
            if nm in flipped:
                lo, hi = (0.0, max(-lo, hi)) if lo < 0 < hi else (min(abs(lo), abs(hi)), max(abs(lo), abs(hi)))
            sd_prior = (hi - lo) / math.sqrt(12.0)
            if not (sd_prior > 0 and math.isfinite(sd_prior)):
                continue
            ratio = float(sd[j]) / sd_prior
            if ratio > PRIOR_DOMINATED:
                label = f"|{nm}|" if nm in flipped else nm
                out.append(f"the data barely inform {label}: its posterior sd is {100 * ratio:.0f} % of its prior's "
                           f"(uniform on [{lo:.5g}, {hi:.5g}]), so its 95 % interval [{q[0, j]:.5g}, {q[1, j]:.5g}] is "
                           f"mostly the prior's, not a measurement of {label}")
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
            pa = self.reported_quantities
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
        if status == "completed" and rec is not None and not rec.trusted:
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
        return jsonable(out)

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
        write_csv(d / "iterations.csv", list(rows[0]) if rows else ["iteration"], rows)
        b = self.bands
        if b is not None:
            keys = BAND_KEYS if "amplitude" in b else [k for k in ARCLENGTH_BAND_KEYS if k in b]
            n = len(b[keys[0]])
            write_csv(d / "bands.csv", list(keys), [{k: float(b[k][i]) for k in keys} for i in range(n)])
        else:
            write_csv(d / "bands.csv", list(BAND_KEYS), [])
        from ..provenance import stamp

        (d / "summary.json").write_text(dumps(stamp(self.summary()), indent=2))
        if self.posterior is not None:
            from .netcdf import write_netcdf

            write_netcdf(self, d / "posterior.nc", seed=0 if self.seed is None else int(self.seed))
        if full:
            (d / "records.json").write_text(dumps({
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
