"""Model selection among candidate nonlinearities (thesis §4.2.3, §4.6, Tables 4.4-4.6).

Each candidate is a nonlinear form on the pitch DoF with its own prior box:

========  ==========================  ==============================================
name      f_nl(alpha)                 prior (thesis §4.5-4.6)
========  ==========================  ==============================================
ka2ka3    Ka2 a^2 + Ka3 a^3           Ka2 in [0, 1500], Ka3 in [0, 1e4]
ka2neg    -|Ka2| a^2 + Ka3 a^3        Ka2 in [-1500, 0], Ka3 in [0, 1e4]
ka3ka5    -|Ka3| a^3 + Ka5 a^5        Ka3 in [-1e4, 0], Ka5 in [0, 3e5]
========  ==========================  ==============================================

(the signs live in the prior: Ka2 a^2 with negative Ka2 is the softening quadratic).  For the ``tr9``
model the candidates are its averaged flap spring ``Kb2 beta^3 + Kb3 beta^5`` (``kb2kb3``) and the
same without the lower term (``kb3``, Kb2 = 0); they run with the arclength settings of the TR9
identification (``features=auto, hopf_index=1, v_min=150, v_max=350``).  Candidates that do not fit
the model (pitch forms on tr9, flap forms on the rig) raise :class:`ParameterError` before any run.
The result names what it ranks (model, DoF, data, sigma_p, method) and notes when the evidence winner
has fewer observations in its band than the runner-up, and when two neighbours in the ranking differ by a log Bayes
factor below ``BARE_MENTION`` or within twice its error (the data do not order them).  For every
candidate an :class:`~flutterlab.identify.Identification` (SDB by default, as in Chapter 4) gives the
TMCMC evidence ``log P(z | f)`` (relative to the candidate's prior box) and the posterior; the
*quality* is the mean over observations of ``sqrt(bias^2 + COV^2)`` (Eqs 4.13-4.14), ``bias = |mu -
V_i| / V_i`` and ``COV = std / mu`` of the predicted speed at the observation's amplitude over
posterior draws.  Candidates are ranked by evidence (higher first) and by quality (lower first).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..execution import get_executor
from ..inference import metrics
from ..serialize import jsonable

#: a log Bayes factor below this orders two candidates no better than chance ("not worth more than a bare mention":
#: 2 ln B < 2, Kass & Raftery 1995, J. Am. Stat. Assoc. 90, 773)
BARE_MENTION = 1.0
from ..defaults import HARMONICS
from .presets import candidate_settings, identification_defaults, model_stem
from .scheme import Identification

__all__ = ["CANDIDATES", "SelectionResult", "select_models", "prediction_quality", "check_candidates"]

CANDIDATES = {
    "ka2ka3": {"label": "Ka2 a^2 + Ka3 a^3", "form": "quadratic-cubic", "params": ("Ka2", "Ka3"),
               "prior": {"Ka2": (0.0, 1500.0), "Ka3": (0.0, 1.0e4)}},
    "ka2neg": {"label": "-Ka2 a^2 + Ka3 a^3", "form": "quadratic-cubic", "params": ("Ka2", "Ka3"),
               "prior": {"Ka2": (-1500.0, 0.0), "Ka3": (0.0, 1.0e4)}},
    "ka3ka5": {"label": "-Ka3 a^3 + Ka5 a^5", "form": "cubic-quintic", "params": ("Ka3", "Ka5"),
               "prior": {"Ka3": (-1.0e4, 0.0), "Ka5": (0.0, 3.0e5)}},
    # TR9 (thesis §6.5): the averaged flap spring Kb2 beta^3 + Kb3 beta^5, with and without its lower term
    "kb2kb3": {"label": "Kb2 beta^3 + Kb3 beta^5", "form": None, "params": ("Kb2", "Kb3"), "model": "tr9",
               "prior": {"Kb2": (-100.0, 0.0), "Kb3": (0.0, 1000.0)}},
    "kb3": {"label": "Kb3 beta^5 (Kb2 = 0)", "form": None, "params": ("Kb2", "Kb3"), "model": "tr9",
            # Kb2 = 0 as a prior of width 2e-6: the evidence is that of Kb3 alone (uniform density)
            "prior": {"Kb2": (-1.0e-6, 1.0e-6), "Kb3": (0.0, 1000.0)}},
}

#: default candidates per model family (from the engine's per-model defaults, flutterlab.identify.presets)
DEFAULT_CANDIDATES = {"tr9": identification_defaults("tr9").candidates}


def model_family(model) -> str:
    """``"tr9"`` for the TR9 model (a flap-spring nonlinearity), ``"pitch"`` for the others."""
    return "tr9" if model_stem(model) == "tr9" else "pitch"


def check_candidates(model, dof, specs) -> None:
    """Raise :class:`ParameterError` before any run when a candidate does not fit the model or the DoF
    (e.g. the rig's pitch forms on the TR9 model, whose nonlinearity is the flap spring)."""
    from .runs import build_system

    fam = model_family(model)
    for name, spec in specs.items():
        want = spec.get("model", "pitch") if spec.get("model") == "tr9" else "pitch"
        if want != fam:
            known = [c for c, v in CANDIDATES.items() if (v.get("model") == "tr9") == (fam == "tr9")]
            raise ParameterError(f"candidate {name!r} ({spec.get('label', name)}) is a form for "
                                 f"{'the tr9 model' if want == 'tr9' else 'a pitch (alpha) nonlinearity'}, not for "
                                 f"model {model!r}; candidates for it: {', '.join(known)}")
        try:
            sysm = build_system(model, spec.get("form"), {})
        except ParameterError as exc:
            raise ParameterError(f"candidate {name!r} does not fit model {model!r}: {exc}") from None
        missing = [p for p in spec["params"] if p not in sysm.parameters and p not in sysm.nonlinear_parameters]
        if missing:
            raise ParameterError(f"candidate {name!r}: model {model!r} has no parameter(s) {missing}")
        if dof not in sysm.dofs and dof != "tip_deflection":
            raise ParameterError(f"model {model!r} has no DoF {dof!r} (the observations' DoF); DoFs are "
                                 f"{', '.join(sysm.dofs)}")


def prediction_quality(record, observations, n_draws: int = 1000, seed: int = 0) -> dict:
    """Per-observation bias, COV and quality of the predicted speed (Eqs 4.13-4.14) for one record.

    With an arclength surrogate the predicted speed of an observation is that of the nearest point of
    each draw's curve (in the metric of the arclength features)."""
    draws = record.posterior.resample(int(n_draws), np.random.default_rng(seed))
    if getattr(record.surrogate, "features", "amplitude") == "arclength":
        # V of the curve point nearest to each observation (metric of the arclength features)
        sur = record.surrogate
        pr = sur.predict(draws).refine(200)
        dv = (pr.V[:, None, :] - observations.V[None, :, None]) / sur.V_scale
        da = (pr.amp[:, None, :] - observations.amplitude[None, :, None]) / sur.amp_scale
        j = np.argmin(dv * dv + da * da, axis=2)  # (n_draws, n_obs)
        v = np.take_along_axis(pr.V, j, axis=1)
    else:
        y, _ = record.surrogate.predict_V(draws, return_std=True)
        W = record.surrogate.at(observations.amplitude)
        v = y @ W.T  # (n_draws, n_obs)
    mu, sd = v.mean(axis=0), v.std(axis=0, ddof=1)
    q = metrics.quality_metrics(mu, sd, observations.V)
    return {"mean": mu, "std": sd, "bias": np.asarray(q["bias"]), "cov": np.asarray(q["cov"]),
            "quality": np.asarray(q["quality"])}


@dataclass
class SelectionResult:
    """Ranking of candidates: ``entries`` (one dict per candidate, best evidence first) and the
    :class:`~flutterlab.identify.IdentificationResult` of each in ``results``."""

    entries: list
    results: dict = field(default_factory=dict)
    sigma: float = float("nan")
    #: what is ranked: model, observed DoF, data source and size, sigma_p, method
    model: str = ""
    dof: str = ""
    data: str = ""
    n_observations: int = 0
    method: str = ""
    notes: list = field(default_factory=list)

    def describe(self) -> str:
        """One line naming what the ranking ranks."""
        return (f"ranking of {len(self.entries)} candidate(s) on model {self.model!r}, {self.n_observations} "
                f"observation(s) of {self.dof} ({self.data or 'data without a source'}), sigma_p {self.sigma:g} m/s, "
                f"{self.method.upper()}")

    @property
    def by_evidence(self) -> list[str]:
        return [e["candidate"] for e in sorted(self.entries, key=lambda e: -_num(e["log_evidence"]))]

    @property
    def by_quality(self) -> list[str]:
        return [e["candidate"] for e in sorted(self.entries, key=lambda e: _num(e["quality"], math.inf))]

    def rows(self) -> list[dict]:
        out = []
        for e in self.entries:
            r = {k: e.get(k) for k in ("rank_evidence", "rank_quality", "candidate", "label", "log_evidence",
                                       "log_evidence_error", "log_bayes_factor_to_next", "quality", "fraction_in_band",
                                       "hbm_runs", "runs_made", "note")}
            for j, nm in enumerate(e["params"]):
                r[f"param{j + 1}"] = nm
                r[f"param{j + 1}_mean"] = e["mean"][j]
                r[f"param{j + 1}_cov"] = e["cov"][j]
            out.append(r)
        return out

    def to_csv(self, path) -> None:
        rows = self.rows()
        keys = list(rows[0]) if rows else ["candidate"]
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if v is None else v) for k, v in r.items()})

    def to_dict(self) -> dict:
        return jsonable({"sigma": self.sigma, "model": self.model, "dof": self.dof, "data": self.data,
                          "n_observations": self.n_observations, "method": self.method, "ranks": self.describe(),
                          "notes": self.notes, "by_evidence": self.by_evidence, "by_quality": self.by_quality,
                          "candidates": self.entries})

    def to_json(self, path) -> None:
        from ..provenance import stamp

        Path(path).write_text(json.dumps(stamp(self.to_dict()), indent=2))

    def save(self, directory, results: bool = True) -> Path:
        """``ranking.csv``, ``ranking.json`` and (``results``) one identification directory per candidate."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.to_csv(d / "ranking.csv")
        self.to_json(d / "ranking.json")
        if results:
            for name, res in self.results.items():
                res.save(d / name)
        return d


def _num(v, default=-math.inf):
    return default if v is None or not math.isfinite(float(v)) else float(v)


def _add_note(entry: dict, note: str, notes: list) -> None:
    """``note`` on a ranking entry (after any it has) and in the result's notes."""
    entry["note"] = f"{entry['note']}; {note}" if entry["note"] else note
    notes.append(note)


def select_models(model, observations, dof: str = "h", candidates=None, sigma: float = 0.6, method: str = "sdb",
                  sampler: str = "tmcmc", harmonics: int = HARMONICS, seed: int = 1, store=None, executor=None,
                  progress=None, priors=None, **settings) -> SelectionResult:
    """Identify every candidate nonlinearity and rank them by evidence and quality (module docstring).

    Parameters
    ----------
    model : str
        Preset or model file whose pitch nonlinearity is replaced by each candidate form.
    candidates : sequence of names from :data:`CANDIDATES`, or dicts of the same shape; default all.
    priors : dict, optional
        ``{candidate: {param: (lo, hi)}}`` overriding the default prior boxes.
    method, sampler, sigma, harmonics, seed, store, executor, progress, **settings
        As for :class:`~flutterlab.identify.Identification` (one executor serves every candidate).
    """
    if candidates is None or (not isinstance(candidates, str) and len(candidates) == 0):
        candidates = list(identification_defaults(model).candidates)
    if isinstance(candidates, str):
        candidates = [c.strip() for c in candidates.split(",") if c.strip()]
    specs = {}
    for c in candidates:
        if isinstance(c, dict):
            specs[c["name"]] = c
        elif c in CANDIDATES:
            specs[c] = {"name": c, **CANDIDATES[c]}
        else:
            raise ParameterError(f"unknown candidate {c!r}; known: {', '.join(CANDIDATES)}")
    check_candidates(model, dof, specs)
    if observations.dof and observations.dof != dof:
        raise ParameterError(f"the observations are of DoF {observations.dof!r}, the ranking of {dof!r}")
    priors = priors or {}
    own = executor is None
    ex = get_executor() if own else executor
    entries, results = [], {}
    try:
        for i, (name, spec) in enumerate(specs.items()):
            prior = dict(spec["prior"])
            prior.update(priors.get(name, {}))

            def prog(frac, msg, _name=name):
                if progress is not None:
                    progress(frac, f"{_name}: {msg}")

            kw = {**(candidate_settings(spec["model"]) if spec.get("model") else {}), **settings}
            ident = Identification(model, dof, spec["params"], prior, observations, method=method, sampler=sampler,
                                   sigma=sigma, harmonics=harmonics, seed=seed, store=store, executor=ex,
                                   progress=prog, form=spec.get("form"), **kw)
            res = ident.run()
            results[name] = res
            rec = res.last
            q = prediction_quality(rec, observations, seed=seed) if rec is not None else None
            entries.append({
                "note": "",
                "candidate": name, "label": spec.get("label", name), "form": spec.get("form"),
                "params": list(spec["params"]), "prior": {k: list(v) for k, v in prior.items()},
                "log_evidence": None if rec is None else rec.log_evidence,
                "log_evidence_error": None if rec is None else rec.log_evidence_error,
                "mean": [] if rec is None else rec.mean.tolist(), "std": [] if rec is None else rec.std.tolist(),
                "cov": [] if rec is None else rec.cov.tolist(),
                "quality": None if q is None else float(np.mean(q["quality"])),
                "quality_per_observation": None if q is None else q["quality"].tolist(),
                "bias_per_observation": None if q is None else q["bias"].tolist(),
                "fraction_in_band": None if rec is None else rec.fraction_in_band,
                "hbm_runs": res.hbm_runs, "runs_made": res.runs_made, "status": res.status,
                "wall_time_s": res.wall_time_s,
            })
    finally:
        if own:
            ex.close()
    ev = sorted(range(len(entries)), key=lambda k: -_num(entries[k]["log_evidence"]))
    ql = sorted(range(len(entries)), key=lambda k: _num(entries[k]["quality"], math.inf))
    for r, k in enumerate(ev):
        entries[k]["rank_evidence"] = r + 1
    for r, k in enumerate(ql):
        entries[k]["rank_quality"] = r + 1
    entries = [entries[k] for k in ev]
    notes = []
    # a log Bayes factor below 1 ("not worth more than a bare mention", Kass & Raftery 1995) or within twice its
    # sampling error does not order two candidates: the order is then that of --candidates, and the result says so
    for a_, b_ in zip(entries, entries[1:]):
        la, lb = _num(a_["log_evidence"]), _num(b_["log_evidence"])
        if not (math.isfinite(la) and math.isfinite(lb)):
            a_["log_bayes_factor_to_next"] = None
            continue
        lbf = la - lb
        err = math.hypot(_num(a_["log_evidence_error"], 0.0), _num(b_["log_evidence_error"], 0.0))
        a_["log_bayes_factor_to_next"] = lbf
        if lbf < BARE_MENTION or lbf < 2.0 * err:
            why = (f"below {BARE_MENTION:g}, 'not worth more than a bare mention'" if lbf < BARE_MENTION else
                   "within twice its sampling error")
            note = (f"the evidence cannot tell {a_['candidate']} from {b_['candidate']}: log Bayes factor {lbf:.3g} "
                    f"+- {err:.2g} ({why}); their order is not decided by the data")
            _add_note(a_, note, notes)
    if entries:
        entries[-1]["log_bayes_factor_to_next"] = None
    if len(entries) > 1:  # the evidence winner fitting fewer observations in its band is worth a word
        a_, b_ = entries[0], entries[1]
        fa, fb = a_["fraction_in_band"], b_["fraction_in_band"]
        if fa is not None and fb is not None and fa < fb:
            note = (f"the evidence winner {a_['candidate']} has {fa:.2f} of the observations inside its 95 % band, "
                    f"the runner-up {b_['candidate']} {fb:.2f}: check the fit before trusting the ranking")
            _add_note(a_, note, notes)
    for e in entries:
        if e["status"] != "completed":
            notes.append(f"{e['candidate']}: status {e['status']}")
    return SelectionResult(entries=entries, results=results, sigma=float(sigma), model=str(model), dof=str(dof),
                           data=str(getattr(observations, "source", "") or ""), n_observations=len(observations),
                           method=str(method), notes=notes)
