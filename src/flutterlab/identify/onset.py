"""Probabilistic LCO onset after an identification: P(onset < V), flutter speed, P(subcritical).

From a posterior sample of model parameters theta (SDB / IDB / PIDB, :mod:`flutterlab.identify`):

* **flutter speed** V_F(theta): the first flutter onset of the linear eigenproblem (thesis Eq 3.5);
  exact for every draw (when theta holds only nonlinear coefficients V_F does not depend on it);
* **criticality**: the first Lyapunov coefficient l1(theta) at that Hopf point
  (:mod:`flutterlab.boundaries.lyapunov`), exact for every draw, so ``P(subcritical) = P(l1 > 0)``;
* **onset speed** V_on(theta): the lowest speed at which an LCO exists, the minimum of V over the
  LCO branch continued from the Hopf point (the lowest fold on a subcritical branch, V_F on a
  supercritical one without folds below it).  A continuation per draw is too dear, so V_on is
  computed by harmonic balance at ``n_design`` draws chosen by a greedy maximin rule in the
  posterior's standardised coordinates, and a Kriging surrogate
  (:class:`flutterlab.surrogate.kriging.MultiOutputKriging`, thesis §4.2.4) predicts it with its
  epistemic standard deviation sigma(theta) at every draw.  ``n_validation`` further draws are
  computed and compared with the prediction (``validation_rrms``, ``validation_max_z``) before they
  join the design; the design grows until the validation error is below ``accuracy`` (relative)
  or ``max_design`` runs are spent.

The CDF is ``P(V_on < V) = mean_i Phi((V - mu_i) / sigma_i)`` over the draws; the surrogate's
epistemic band is the pair ``mean_i 1[mu_i + 2 sigma_i < V]`` (lower) and
``mean_i 1[mu_i - 2 sigma_i < V]`` (upper).  ``onset_speed`` summarises draws
``mu_i + sigma_i eps_i`` (posterior and surrogate uncertainty together).

Units: speeds in m/s.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.special import ndtr

from ..errors import ConvergenceError, DataFileError, FlutterlabError, NoHopfError, ParameterError
from ..defaults import HARMONICS

__all__ = ["OnsetDistribution", "onset_distribution", "onset_from_identification", "lco_onset_speed"]


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "std": None, "ci95": [None, None]}
    return {"mean": float(np.mean(x)), "std": float(np.std(x)),
            "ci95": [float(np.quantile(x, 0.025)), float(np.quantile(x, 0.975))]}


def lco_onset_speed(system, harmonics: int = HARMONICS, v_min: float = 0.0, v_max: float = 100.0, hopf_index: int = 0,
                    max_points: int = 400, max_step: float = 0.05, amplitude_max: float = math.inf):
    """``(V_on, V_F, status)``: the lowest LCO speed on the branch from the Hopf point, and V_F (m/s).

    ``V_on = min(V)`` over the branch's points (its refined folds included).  A branch that fails
    returns its minimum so far with its status; no Hopf point raises :class:`NoHopfError`.
    """
    from ..continuation import Continuation
    from ..linear import linear_analysis

    la = linear_analysis(system, v_min, v_max)
    onsets = la.onsets
    if len(onsets) <= hopf_index:
        raise NoHopfError(f"no flutter onset #{hopf_index} of {system.name!r} in [{v_min:g}, {v_max:g}] m/s")
    hopf = onsets[hopf_index]
    br = Continuation(system, harmonics, "none", hopf=hopf, v_min=v_min, v_max=v_max, max_points=max_points,
                      max_step=max_step, amplitude_max=amplitude_max).run()
    return float(np.min(br.V)), float(hopf.V), br.status


@dataclass
class OnsetDistribution:
    """Distribution of the LCO onset and flutter speeds over a posterior (see module docstring).

    ``V`` grid (m/s) with ``cdf_onset``, ``cdf_onset_lower``, ``cdf_onset_upper`` (epistemic band),
    ``cdf_flutter``; per draw ``flutter_speed``, ``l1``, ``onset_mean``, ``onset_std``; the design
    (``design_theta``, ``design_onset``) and its validation figures.
    """

    names: tuple
    V: np.ndarray
    cdf_onset: np.ndarray
    cdf_onset_lower: np.ndarray
    cdf_onset_upper: np.ndarray
    cdf_flutter: np.ndarray
    flutter_speed: np.ndarray
    l1: np.ndarray
    #: per draw, the onset surrogate's mean and std (m/s); the onset itself is this normal censored at the draw's
    #: flutter speed (``onset_draws``, ``cdf_onset``, :meth:`probability_below`)
    onset_mean: np.ndarray
    onset_std: np.ndarray
    onset_draws: np.ndarray
    design_theta: np.ndarray
    design_onset: np.ndarray
    validation: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    status: str = "completed"
    message: str = ""
    wall_time_s: float = 0.0
    model: str = ""
    harmonics: int = HARMONICS
    failed_runs: int = 0

    @property
    def p_subcritical(self) -> float:
        ok = np.isfinite(self.l1)
        return float(np.mean(self.l1[ok] > 0)) if ok.any() else float("nan")

    def probability_below(self, V: float) -> float:
        """P(an LCO exists below speed V), with the surrogate's std folded in: each draw's onset is the surrogate's
        normal N(onset_mean, onset_std) censored at its flutter speed (the Hopf point is on its branch).  Over the
        draws that have an onset: draws whose runs failed (``onset_mean`` NaN; a note says how many) are in the band
        ``cdf_onset_lower/upper`` only."""
        m, s = self.onset_mean, np.maximum(self.onset_std, 1e-300)
        ok = np.isfinite(m)
        if not ok.any():
            return float("nan")
        cap = np.where(np.isfinite(self.flutter_speed), self.flutter_speed, np.inf)[ok]
        return float(np.mean(np.where(V >= cap, 1.0, ndtr((V - m[ok]) / s[ok]))))

    def summary(self) -> dict:
        last = self.validation[-1] if self.validation else {}
        return {
            "model": self.model, "parameters": list(self.names), "status": self.status, "message": self.message,
            "onset_speed": _stats(self.onset_draws), "flutter_speed": _stats(self.flutter_speed),
            "p_subcritical": self.p_subcritical,
            "n_draws": int(self.flutter_speed.size), "harmonics": self.harmonics,
            "surrogate": {"n_design": int(self.design_onset.size), "failed_runs": self.failed_runs,
                          "validation_rrms": last.get("rrms"), "validation_max_z": last.get("max_z"),
                          "max_std": float(np.nanmax(self.onset_std)) if self.onset_std.size else None,
                          "mean_std": float(np.nanmean(self.onset_std)) if self.onset_std.size else None,
                          "rounds": self.validation},
            "notes": self.notes, "wall_time_s": self.wall_time_s,
        }

    def to_table(self) -> dict:
        return {"V": self.V, "cdf_onset": self.cdf_onset, "cdf_onset_lower": self.cdf_onset_lower,
                "cdf_onset_upper": self.cdf_onset_upper, "cdf_flutter": self.cdf_flutter}

    def save(self, directory) -> Path:
        """Write ``onset.csv`` (V, CDFs) and ``summary.json`` (and ``draws.csv``: per-draw values)."""
        from ..serialize import dumps, write_csv

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        tab = self.to_table()
        write_csv(d / "onset.csv", list(tab), zip(*(tab[k] for k in tab)))
        write_csv(d / "draws.csv", ["flutter_speed", "l1", "onset_mean", "onset_std"],
                  zip(self.flutter_speed, self.l1, self.onset_mean, self.onset_std))
        (d / "summary.json").write_text(dumps(self.summary(), indent=2))
        return d


def _maximin(U: np.ndarray, k: int, chosen: list, rng) -> list:
    """Greedy maximin: add ``k`` rows of U farthest from the chosen ones (first one random)."""
    chosen = list(chosen)
    if not chosen:
        chosen.append(int(rng.integers(U.shape[0])))
        k -= 1
    d = np.min(np.linalg.norm(U[:, None, :] - U[chosen][None, :, :], axis=2), axis=1)
    for _ in range(max(k, 0)):
        j = int(np.argmax(d))
        if d[j] <= 0:
            break
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(U - U[j], axis=1))
    return chosen


def _stop_if(cancel) -> None:
    from .._cancel import is_cancelled

    if is_cancelled(cancel):
        raise ConvergenceError("onset distribution cancelled")


def onset_distribution(system, names, samples, weights=None, harmonics: int = HARMONICS, n_draws: int = 2000,
                       n_design: int = 12, n_validation: int = 6, max_design: int = 40, accuracy: float = 2e-3,
                       v_min: float = 0.0, v_max: float = 100.0, hopf_index: int = 0, rng=None, n_grid: int = 400,
                       progress=None, max_step: float = 0.05, cancel=None) -> OnsetDistribution:
    """:class:`OnsetDistribution` of ``system`` over posterior ``samples`` (n, d) of parameters ``names``.

    ``weights`` (n,) importance weights or None; ``n_draws`` equally weighted draws are resampled
    with ``rng`` (a seed or numpy Generator).  See the module docstring for the design, the surrogate
    and its validation.  ``progress(fraction, message)`` is called after each HBM run
    (fraction of the most runs it may take); ``cancel() -> bool`` (or an Event) is asked before each
    draw's linear analysis and each HBM run, and raises :class:`~flutterlab.errors.ConvergenceError`
    ("cancelled") when set.
    """
    from ..inference._common import as_rng
    from ..linear import linear_analysis
    from ..boundaries.lyapunov import lyapunov_coefficient
    from ..surrogate.kriging import MultiOutputKriging
    from ..inference.posterior import Posterior

    t0 = time.perf_counter()
    rng = as_rng(rng)
    names = tuple(names)
    samples = np.asarray(samples, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != len(names) or samples.shape[0] == 0:
        raise ParameterError(f"samples must have shape (n > 0, {len(names)}), got {samples.shape}")
    if not np.all(np.isfinite(samples)):
        raise ParameterError("posterior samples contain non-finite values")
    unknown = [n for n in names if n not in system.parameters]
    if unknown:
        raise ParameterError(f"posterior parameters {unknown} are not parameters of model {system.name!r}")
    for nm, v in (("n_draws", n_draws), ("n_design", n_design), ("max_design", max_design)):
        if int(v) < 2:
            raise ParameterError(f"{nm} must be >= 2, got {v}")
    post = Posterior(samples, None if weights is None else np.asarray(weights, dtype=float), names=names)
    draws = post.resample(int(n_draws), rng)
    notes = []
    # ---- flutter speed and l1: exact for every draw
    nonlinear_only = all(n not in system.physical for n in names)
    Vf = np.full(len(draws), np.nan)
    Wf = np.full(len(draws), np.nan)
    l1 = np.full(len(draws), np.nan)
    if nonlinear_only:
        la = linear_analysis(system, v_min, v_max)
        onsets = la.onsets
        if len(onsets) <= hopf_index:
            raise NoHopfError(f"no flutter onset #{hopf_index} of {system.name!r} in [{v_min:g}, {v_max:g}] m/s")
        Vf[:], Wf[:] = onsets[hopf_index].V, onsets[hopf_index].omega
        notes.append("the posterior holds nonlinear coefficients only: the flutter speed is the same for every draw")
    else:
        for i, th in enumerate(draws):
            _stop_if(cancel)
            try:
                la = linear_analysis(system.with_parameters(**dict(zip(names, th))), v_min, v_max, dv=0.25)
                onsets = la.onsets
                if len(onsets) > hopf_index:
                    Vf[i], Wf[i] = onsets[hopf_index].V, onsets[hopf_index].omega
            except FlutterlabError:
                pass
    for i, th in enumerate(draws):
        if np.isfinite(Vf[i]):
            try:
                l1[i] = lyapunov_coefficient(system.with_parameters(**dict(zip(names, th))), Vf[i], Wf[i])[0]
            except FlutterlabError:
                pass
    # ---- onset: HBM at a maximin design, Kriging elsewhere
    mu_d, sd_d = draws.mean(axis=0), draws.std(axis=0)
    U = (draws - mu_d) / np.where(sd_d > 0, sd_d, 1.0)
    spread = sd_d > 0
    design: list = []
    y: dict[int, float] = {}
    #: the lowest speed a failed branch reached before it failed (m/s): its onset lies at or below it
    reached: dict[int, float] = {}
    failed = 0
    total = min(max_design, len(draws))

    def compute(idx):
        nonlocal failed
        for j in idx:
            if j in y:
                continue
            _stop_if(cancel)
            try:
                von, _, status = lco_onset_speed(system.with_parameters(**dict(zip(names, draws[j]))), harmonics,
                                                 v_min, v_max, hopf_index, max_step=max_step)
                if status == "failed":  # min(V) so far only bounds the onset from above: no value for the surrogate
                    failed += 1
                    reached[j] = von
                    von = float("nan")
                y[j] = von
            except (ConvergenceError, NoHopfError, ParameterError):
                failed += 1
                y[j] = float("nan")
            if progress is not None:
                progress(len(y) / max(total, 1), f"onset speed by harmonic balance: {len(y)} of at most {total} runs")

    validation = []
    gp = None
    mean = np.full(len(draws), np.nan)
    std = np.full(len(draws), np.nan)
    status, message = "completed", ""
    # a posterior whose weight sits on few points resamples into few distinct draws: harmonic balance at each of
    # them is exact and cheaper than a surrogate (a Kriging fit on repeated design points hung)
    uniq, first, inverse = np.unique(draws, axis=0, return_index=True, return_inverse=True)
    if len(uniq) <= total:
        compute(first.tolist())
        yu = np.array([y[j] for j in first])
        mean, std = yu[np.ravel(inverse)], np.zeros(len(draws))
        if not np.isfinite(yu).any():
            status, message = "failed", f"none of the {len(uniq)} onset runs converged"
        else:
            message = f"harmonic balance at every one of the {len(uniq)} distinct posterior draws (no surrogate)"
        if len(uniq) < 20:
            notes.append(f"the {len(draws)} posterior draws hold only {len(uniq)} distinct parameter values "
                         f"(effective sample size {post.ess():.3g}, Kish's of the importance weights): the posterior "
                         f"rests on few points, so the onset distribution shows its spread poorly")
        design = first.tolist()
    else:
        design = _maximin(U, min(n_design, total), [], rng)
        compute(design)
    while len(uniq) > total:
        Xd = draws[design][:, spread] if spread.any() else np.zeros((len(design), 1))
        yd = np.array([y[j] for j in design])
        ok = np.isfinite(yd)
        if ok.sum() < 2:
            status, message = "failed", f"only {int(ok.sum())} of {len(design)} onset runs converged"
            break
        if np.ptp(yd[ok]) == 0 or not spread.any():
            mean[:] = float(np.mean(yd[ok]))
            std[:] = 0.0
            notes.append("the onset speed does not vary over the design: taken as constant")
            break
        gp = MultiOutputKriging(random_state=int(rng.integers(2 ** 31)))
        gp.fit(Xd[ok], yd[ok][:, None])
        Xall = draws[:, spread]
        m_, s_ = gp.predict(Xall, return_std=True)
        mean, std = np.ravel(m_), np.ravel(s_)
        if len(design) >= total:
            status = "max design"
            message = f"design budget of {max_design} runs spent; last validation {validation[-1] if validation else None}"
            break
        val = _maximin(U, min(n_validation, total - len(design)), design, rng)[len(design):]
        compute(val)
        yv = np.array([y[j] for j in val])
        okv = np.isfinite(yv)
        if okv.any():
            err = (mean[val][okv] - yv[okv])
            rr = float(np.sqrt(np.mean(err ** 2)) / max(float(np.mean(np.abs(yv[okv]))), 1e-300))
            z = float(np.max(np.abs(err) / np.maximum(std[val][okv], 1e-300)))
            validation.append({"n_design": len(design), "n_validation": int(okv.sum()), "rrms": rr, "max_z": z})
            design = design + val
            if rr < accuracy:
                # refit with the validation runs included (the band is that of the final design)
                Xd = draws[design][:, spread]
                yd = np.array([y[j] for j in design])
                ok = np.isfinite(yd)
                gp = MultiOutputKriging(random_state=int(rng.integers(2 ** 31)))
                gp.fit(Xd[ok], yd[ok][:, None])
                m_, s_ = gp.predict(Xall, return_std=True)
                mean, std = np.ravel(m_), np.ravel(s_)
                message = f"surrogate validated: relative RMS error {rr:.3g} < {accuracy:g} on {int(okv.sum())} runs"
                break
        else:
            design = design + val
    if status == "max design":
        notes.append("the onset surrogate did not reach the requested accuracy within the design budget: "
                     "the band (cdf_onset_lower/upper) shows how far the CDF can be trusted")
    if failed:
        notes.append(f"{failed} onset run(s) failed (no convergence, no Hopf point, or a branch that broke off before its "
                     f"lowest speed); they are left out of the surrogate")
    # the Hopf point is on its branch, so V_on <= V_F exactly: a surrogate mean above V_F is impossible, and each
    # draw's onset is min(surrogate, V_F) (a distribution censored at V_F)
    capped = np.isfinite(Vf) & np.isfinite(mean) & (mean > Vf)
    if capped.any():
        notes.append(f"the onset surrogate predicted an onset above the flutter speed for {int(capped.sum())} of "
                     f"{len(draws)} draws ({100 * capped.mean():.1f} %), which cannot be (the Hopf point is on its "
                     f"branch): those onsets are set to the flutter speed"
                     + ("; so many point to a poor surrogate: raise --max-design" if capped.mean() > 0.05 else ""))
    cap = np.where(np.isfinite(Vf), Vf, np.inf)
    eps = rng.standard_normal(len(draws))
    onset_draws = np.minimum(mean + np.nan_to_num(std) * eps, cap)
    lo_v = np.nanmin(np.concatenate([mean - 3 * np.nan_to_num(std), Vf]))
    hi_v = np.nanmax(np.concatenate([mean + 3 * np.nan_to_num(std), Vf]))
    pad = 0.05 * max(hi_v - lo_v, 1e-3 * max(abs(hi_v), 1.0))
    grid = np.linspace(lo_v - pad, hi_v + pad, int(n_grid))
    okm = np.isfinite(mean)
    s_safe = np.maximum(np.nan_to_num(std[okm]), 1e-12 * max(abs(hi_v), 1.0))
    above = grid[:, None] >= cap[okm][None, :]  # at and above V_F every draw has its onset
    cdf = (np.where(above, 1.0, ndtr((grid[:, None] - mean[okm][None, :]) / s_safe[None, :])).mean(axis=1)
           if okm.any() else np.full(grid.size, np.nan))
    # the band over every draw: one without an onset (its run failed, no surrogate) may have it anywhere from below
    # the range (upper CDF) to the lowest speed its branch reached or its flutter speed (lower CDF)
    hi_bound = np.where(okm, np.minimum(np.nan_to_num(mean, nan=np.inf) + 2 * np.nan_to_num(std), cap), cap)
    same = np.ravel(inverse)  # draws with equal parameters share the index of their distinct value
    for j, vr in reached.items():
        hi_bound[same == same[j]] = np.minimum(hi_bound[same == same[j]], vr)
    lo_bound = np.where(okm, np.minimum(np.nan_to_num(mean, nan=-np.inf) - 2 * np.nan_to_num(std), cap), -np.inf)
    lower = (hi_bound[None, :] < grid[:, None]).mean(axis=1)
    upper = (lo_bound[None, :] < grid[:, None]).mean(axis=1)
    if not okm.all():
        notes.append(f"{int((~okm).sum())} of {len(draws)} draws ({100 * (~okm).mean():.1f} %) have no onset speed "
                     f"(their harmonic-balance runs failed): cdf_onset and the onset statistics are over the other "
                     f"draws, and the band cdf_onset_lower/upper counts these anywhere from below the range to the "
                     f"lowest speed their branch reached (or their flutter speed), so read the band, not cdf_onset")
    okf = np.isfinite(Vf)
    cdf_f = (Vf[okf][None, :] <= grid[:, None]).mean(axis=1)
    return OnsetDistribution(names=names, V=grid, cdf_onset=cdf, cdf_onset_lower=lower, cdf_onset_upper=upper,
                             cdf_flutter=cdf_f, flutter_speed=Vf, l1=l1, onset_mean=mean, onset_std=std,
                             onset_draws=onset_draws, design_theta=draws[design], design_onset=np.array([y[j] for j in design]),
                             validation=validation, notes=notes, status=status, message=message,
                             wall_time_s=time.perf_counter() - t0, model=system.name, harmonics=int(harmonics),
                             failed_runs=failed)


def onset_from_identification(directory, model=None, harmonics: int | None = None, **options) -> OnsetDistribution:
    """:func:`onset_distribution` from an identification's output folder (``posterior.csv`` + ``summary.json``).

    The model is the identification's (``summary.json`` ``model``) unless ``model`` is given; the
    harmonic order, speed range and Hopf index default to the identification's settings.
    """
    from ..inference.posterior import Posterior
    from ..models import get_model

    d = Path(directory)
    try:
        summ = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise DataFileError(f"cannot read the identification summary {str(d / 'summary.json')!r}: {exc}") from None
    if not (d / "posterior.csv").exists():
        raise DataFileError(f"no posterior.csv in {str(d)!r}")
    post = Posterior.from_csv(d / "posterior.csv")
    if post.samples.shape[0] == 0:
        raise DataFileError(f"{str(d / 'posterior.csv')!r} holds no samples (the identification did not finish)")
    st = summ.get("settings", {}) or {}
    system = get_model(model or summ.get("model", ""))
    H = int(harmonics if harmonics is not None else st.get("harmonics", 5))
    if H < 1:
        raise ParameterError(f"harmonics must be >= 1, got {H}")
    opts = {"v_max": float(st.get("v_max") or 100.0), "hopf_index": int(st.get("hopf_index") or 0)}
    if st.get("v_min") is not None:
        opts["v_min"] = float(st["v_min"])
    opts.update(options)
    w = post.weights
    out = onset_distribution(system, post.names, post.samples, w, harmonics=H, **opts)
    if summ.get("status") not in (None, "completed"):
        out.notes.append(f"the identification's status is {summ.get('status')!r}: its posterior may not be final")
    return out
