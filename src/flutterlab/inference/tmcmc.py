"""Transitional Markov chain Monte Carlo (Ching & Chen 2007; Betz, Papaioannou & Straub 2016).

Stages ``j = 0..m`` sample ``P_j ~ prior * L^beta_j`` with ``0 = beta_0 < ... < beta_m = 1``
(thesis Eq 4.4).  At each stage:

1. **Tempering.**  ``beta_{j+1}`` is found by bisection so that the coefficient of variation of the
   incremental weights ``w_k = L(theta_k)^(beta_{j+1} - beta_j)`` (thesis Eq 4.5) equals
   ``target_cov`` (1.0, i.e. a Kish ESS of N/2).  Weights are computed in log space.  Particles with
   ``-inf`` log-likelihood have weight 0 (if more than half of the prior samples have zero likelihood
   the COV target is applied to the others, which the resampling then keeps).
2. **Evidence.**  ``S_j = mean_k w_k`` (Eq 4.6); ``log Z = sum_j log S_j`` (Eq 4.7).
3. **Resampling** of N particles in proportion to ``w`` (systematic by default).
4. **Move.**  Metropolis-Hastings at ``beta_{j+1}`` from every resampled particle, with a Gaussian
   random-walk proposal of covariance ``scale^2 * Cov_w`` (``Cov_w`` the weighted covariance of the
   stage).  After every MH step ``scale`` is multiplied by ``exp(acc - target_acceptance)`` so the
   acceptance rate settles near the target (0.25); the scale carries over between stages.  Steps
   are repeated until the particles have moved ``n_moves`` times on average (the sum of the step
   acceptance rates), within ``[min_steps, max_steps]``, so the resampled copies decorrelate.
   Proposals outside the prior support (prior ``logpdf = -inf``, e.g. outside a box) are rejected
   without evaluating the likelihood.

Evidence estimate and its error
-------------------------------
``evidence="tempering"`` returns the Eq 4.7 product.  Its error estimate is the delta-method sum
``sum_j COV_j^2 / N`` (the variance of each ``log S_j`` were the particles independent).  The
resampled, partly decorrelated particles are not independent, so this is optimistic; the
benchmark (``bench/bench_inference.py``) measures by how much.

``evidence="importance"`` (default) keeps the tempering run as the *sampler* and adds one final
importance-sampling stage: a Gaussian mixture (BIC-selected, widened by ``widen``) is fitted to the
final particles and fresh draws from the defensive proposal ``q = a * prior + (1 - a) * mixture``
give the unbiased ``Z = mean(L p / q)``.  Since ``q >= a p`` the weights are bounded by ``L / a``,
so their variance is finite and the CLT standard error ``sd(w) / (mean(w) sqrt(M))`` is a valid
error estimate.  Draws are added in batches until that error is below ``evidence_tol`` (or
``n_importance`` draws).  Why: with ``N`` particles and ``m`` stages the product estimator has a
variance of roughly ``m * tau / N`` (tau > 1 from particle correlation).  Measured on the 2-D
benchmarks (20 seeds, ``bench/bench_inference.py``) its spread is 0.13-0.17 nats with the
defaults (7-14k rows) and still 0.06-0.08 nats with N = 1000 and twice the MH steps (27-52k
rows), while the importance stage brings the spread to 0.005-0.008 nats for 14-22k rows in all.
The returned sample is then the importance sample with its weights (the equally weighted TMCMC
particles are in ``diagnostics["particles"]``); the tempering estimate is kept in
``diagnostics["log_evidence_tempering"]`` and ``diagnostics["evidence_check"]`` is the z-score
of the difference of the two estimates (a note is added beyond 4, e.g. when the mixture missed a
mode).

Defaults: ``N = 500`` particles, one accepted move per particle and stage on average (2-8 MH
steps), COV target 1, acceptance target 0.25, importance tolerance 0.005 nats (at most 8000
draws): about 14-22k likelihood rows on the benchmarks (15.5k on a thesis-like problem whose
posterior sd is 2 % of the prior width).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ._common import (CountedLikelihood, Reporter, as_rng, check_fraction, check_positive_int, combine_islands,
                      island_logsum, island_normalise, island_resample, kish_ess, log_mean_exp,
                      multinomial_resample, next_beta_cov, normalise_log_weights, systematic_resample,
                      weighted_mean_cov, prior_population, proposal_scale_or_default,
                      check_importance, check_prior, proposal_chol)
from ._mixture import importance_evidence
from .posterior import Posterior
from .priors import Prior

__all__ = ["tmcmc"]


def mh_moves(loglik, prior, theta, ll, lp, beta, chol_cov, scale, rng, *, target_acceptance, n_moves,
             min_steps, max_steps, adapt=True, reporter=None):
    """Population random-walk MH at ``prior * L^beta``; returns updated arrays and step statistics."""
    n, d = theta.shape
    accs = []
    moved = 0.0
    steps = 0
    while True:
        L = scale * chol_cov
        prop = theta + rng.standard_normal((n, d)) @ L.T
        lp_p = prior.logpdf(prop)
        ok = np.isfinite(lp_p)
        ll_p = loglik.where(prop, ok)
        with np.errstate(invalid="ignore"):
            log_alpha = beta * (ll_p - ll) + (lp_p - lp)
        log_alpha = np.where(ok & np.isfinite(ll_p), log_alpha, -np.inf)
        accept = np.log(rng.random(n)) < log_alpha
        theta = np.where(accept[:, None], prop, theta)
        ll = np.where(accept, ll_p, ll)
        lp = np.where(accept, lp_p, lp)
        acc = float(accept.mean())
        accs.append(acc)
        moved += acc
        steps += 1
        if adapt:
            scale *= math.exp(acc - target_acceptance)
        if reporter is not None and reporter.should_stop():
            break
        if steps >= max_steps or (steps >= min_steps and moved >= n_moves):
            break
    return theta, ll, lp, scale, accs


def tmcmc(log_likelihood, prior: Prior, n_samples: int = 500, rng=None, *, target_cov: float = 1.0,
          target_acceptance: float = 0.25, proposal_scale: float | None = None, n_moves: float = 1.0,
          min_steps: int = 2, max_steps: int = 25, max_stages: int = 200, resample: str = "systematic",
          n_islands: int = 1,
          evidence: str = "importance", n_importance: int = 8000, evidence_tol: float = 0.005,
          defensive: float = 0.05, widen: float = 1.2, progress=None, cancel=None) -> Posterior:
    """Sample ``prior * L`` by transitional MCMC and estimate the evidence (see the module docstring).

    Parameters
    ----------
    log_likelihood
        ``(n, d) -> (n,)`` population log-likelihood (``-inf`` allowed).
    prior
        A prior (:class:`Uniform`, :class:`Gaussian`, :class:`SamplePrior`, ...).
    n_samples
        Particles per stage ``N``.
    rng
        ``numpy.random.Generator`` or seed.
    target_cov
        COV of the incremental weights that sets each tempering step (1.0 in Ching & Chen).
    target_acceptance, proposal_scale
        MH acceptance target and initial proposal scale (default ``2.38 / sqrt(d)``).
    n_moves, min_steps, max_steps
        MH steps per stage continue until the mean number of accepted moves per particle reaches
        ``n_moves``, with at least ``min_steps`` and at most ``max_steps`` steps.
    resample
        ``"systematic"`` (default, lower variance) or ``"multinomial"`` (as in Ching & Chen).
    n_islands
        With ``B > 1`` the particles are resampled within ``B`` islands (shared schedule and
        proposal), each giving its own Eq 4.7 product ``Z_b``; the tempering estimate is then
        ``log mean_b Z_b`` with the standard error from their spread (see :func:`smc`).
    evidence
        ``"importance"`` (default; final importance-sampling stage) or ``"tempering"`` (Eq 4.7 only).
    n_importance, evidence_tol, defensive, widen
        Importance stage: at most ``n_importance`` draws, stop once the standard error of
        ``log Z`` is below ``evidence_tol``; defensive prior fraction and covariance widening.
    progress, cancel
        ``progress(fraction, message)`` callback; ``cancel()`` returning True stops the run, which
        then returns the current particles with ``diagnostics["status"] == "cancelled"``.

    Returns
    -------
    Posterior
    """
    check_prior(prior)
    d = int(prior.dim)
    N = check_positive_int("n_samples", n_samples, 2)
    check_fraction("target_acceptance", target_acceptance, 0.0, 1.0, open_hi=True)
    if not (math.isfinite(target_cov) and target_cov > 0):
        raise ParameterError(f"parameter 'target_cov' must be positive, got {target_cov!r}")
    check_positive_int("min_steps", min_steps, 1)
    check_positive_int("max_steps", max_steps, 1)
    check_positive_int("max_stages", max_stages, 1)
    if resample not in ("systematic", "multinomial"):
        raise ParameterError(f"parameter 'resample' must be 'systematic' or 'multinomial', got {resample!r}")
    if evidence not in ("importance", "tempering"):
        raise ParameterError(f"parameter 'evidence' must be 'importance' or 'tempering', got {evidence!r}")
    check_fraction("defensive", defensive, 0.0, 1.0, open_hi=True)
    resampler = systematic_resample if resample == "systematic" else multinomial_resample
    B = check_positive_int("n_islands", n_islands, 1)
    if B > 1 and N < 10 * B:
        raise ParameterError(f"parameter 'n_islands' = {B} needs n_samples >= {10 * B} (10 particles per island)")
    island = np.arange(N) % B
    sizes = np.bincount(island, minlength=B)
    rng = as_rng(rng)
    rep = Reporter(progress, cancel)
    loglik = CountedLikelihood(log_likelihood, d)
    scale = proposal_scale_or_default(proposal_scale, d)

    theta, lp, ll = prior_population(prior, N, rng, loglik)

    beta = 0.0
    log_z = 0.0
    var_log_z = 0.0
    log_z_b = np.zeros(B)
    betas = [0.0]
    log_s = []
    scales, n_steps, acc_stage, ess_stage, notes = [], [], [], [], []
    n_dead0 = int(np.sum(~np.isfinite(ll)))
    status, message = "completed", ""
    rep.report(0.0, f"stage 0: {N} prior samples")

    while beta < 1.0:
        if rep.should_stop():
            break
        if len(betas) > max_stages:
            status, message = "max_stages", f"stopped after {max_stages} stages at beta = {beta:.3g}"
            break
        beta_new, note = next_beta_cov(ll, beta, target_cov)
        if note:
            notes.append(f"stage {len(betas)}: {note}")
        dlw = np.where(np.isfinite(ll), (beta_new - beta) * ll, -np.inf)
        ls = log_mean_exp(dlw)
        W = normalise_log_weights(dlw)
        wn = W * N
        cov_j = float(np.sqrt(np.mean((wn - 1.0) ** 2)))
        var_log_z += cov_j ** 2 / N
        log_z += ls
        log_s.append(ls)
        ess_stage.append(kish_ess(W))
        _, C = weighted_mean_cov(theta, W)
        if B > 1:
            log_z_b += island_logsum(dlw, island, B) - np.log(sizes)
            idx = island_resample(island_normalise(dlw, island, B), island, B, rng, resampler)
        else:
            idx = resampler(W, N, rng)
        theta, ll, lp = theta[idx], ll[idx], lp[idx]
        beta = beta_new
        betas.append(beta)
        chol = proposal_chol(C, 1.0)
        theta, ll, lp, scale, accs = mh_moves(
            loglik, prior, theta, ll, lp, beta, chol, scale, rng, target_acceptance=target_acceptance,
            n_moves=n_moves, min_steps=min_steps, max_steps=max_steps, reporter=rep)
        scales.append(scale)
        n_steps.append(len(accs))
        acc_stage.append(float(np.mean(accs)))
        frac = 0.9 * min(1.0, max(0.0, 1.0 + math.log10(max(beta, 1e-6)) / 6.0))
        rep.report(frac if evidence == "importance" else frac / 0.9,
                   f"stage {len(betas) - 1}: beta = {beta:.4g}, acceptance {acc_stage[-1]:.2f}, "
                   f"{len(accs)} MH steps, log Z so far {log_z:.4f}")

    diagnostics = {
        "status": status,
        "message": message,
        "n_stages": len(betas) - 1,
        "betas": betas,
        "log_evidence_increments": log_s,
        "proposal_scales": scales,
        "n_steps": n_steps,
        "stage_ess": ess_stage,
        "target_cov": target_cov,
        "target_acceptance": target_acceptance,
        "n_zero_likelihood_stage0": n_dead0,
        "n_nan": loglik.n_nan,
        "notes": notes,
        "particles": theta,
        "beta": beta,
    }
    finished = beta >= 1.0 and not rep.cancelled
    if rep.cancelled:
        diagnostics["status"] = "cancelled"
        diagnostics["message"] = f"cancelled at stage {len(betas) - 1}, beta = {beta:.4g}"
    lz_temp = log_z if finished else None
    err_temp = math.sqrt(var_log_z) if finished else None
    if finished and B > 1:
        lz_temp, err_temp = combine_islands(log_z_b)
        diagnostics["log_evidence_islands"] = log_z_b.tolist()
        diagnostics["log_evidence_pooled"] = log_z
    diagnostics["log_evidence_tempering"] = lz_temp
    diagnostics["log_evidence_tempering_error"] = err_temp

    samples, weights, lz, lz_err = theta, None, lz_temp, err_temp
    if finished and evidence == "importance":
        res = importance_evidence(loglik, prior, theta, None, rng, n_max=n_importance,
                                  n_min=min(1000, n_importance), batch=1000, tol=evidence_tol,
                                  defensive=defensive, widen=widen, reporter=rep, fraction0=0.9)
        if res is not None and res["log_z"] is not None:
            keep = np.isfinite(res["log_weights"])
            samples = res["theta"][keep]
            weights = normalise_log_weights(res["log_weights"][keep])
            lz, lz_err = res["log_z"], res["se"]
            diagnostics["importance"] = {k: res[k] for k in ("n_draws", "ess", "cv2", "n_components",
                                                             "defensive", "widen")}
            check_importance(diagnostics, lz, lz_err, lz_temp, err_temp)
        if rep.cancelled:
            diagnostics["status"] = "cancelled"
            diagnostics["message"] = "cancelled during the importance-sampling evidence stage"
    diagnostics["ess"] = kish_ess(weights) if weights is not None else float(samples.shape[0])
    diagnostics["wall_time"] = rep.elapsed()
    rep.report(1.0, f"done: {diagnostics['status']}")
    return Posterior(samples=samples, weights=weights, log_evidence=lz, log_evidence_error=lz_err,
                     n_evaluations=loglik.n_evaluations, acceptance_rates=acc_stage, diagnostics=diagnostics,
                     method="tmcmc", names=tuple(getattr(prior, "names", ()) or ()))
