"""Sequential Monte Carlo sampler with adaptive tempering (Del Moral, Doucet & Jasra 2006).

Weighted particles ``(theta_i, W_i)`` target ``prior * L^beta``; each iteration

1. picks the next ``beta`` by bisection so that the *conditional* ESS of the incremental weights
   ``w_i = L_i^(beta' - beta)`` equals ``target_ess * N`` (Zhou, Johansen & Aston 2016),
2. adds ``log sum_i W_i w_i`` to ``log Z`` and reweights ``W_i <- W_i w_i``,
3. resamples (systematic, Carpenter, Clifford & Fearnhead 1999) only when the ESS of ``W`` falls
   below ``resample_threshold * N`` (importance resampling),
4. rejuvenates every particle with ``n_steps`` random-walk MH steps invariant for the new
   tempered target (the weights are unchanged by an invariant kernel), proposal covariance
   ``scale^2 * Cov_W`` with ``scale`` adapted toward ``target_acceptance``.

The thesis' SMC (Section 4.2.2 c) lets each particle make one MH move per stage, the default.
Compared with :func:`~flutterlab.inference.tmcmc` it takes more, smaller tempering steps, carries
weights between resamplings and spends one likelihood row per particle per stage.

Evidence and its error: the particles are split into ``n_islands`` islands (10 by default) that
share the tempering schedule and the proposal covariance but are reweighted and resampled
separately (Verge, Dubarry, Del Moral & Moulines 2015).  Each island gives its own tempering
product ``Z_b`` (unbiased); ``log Z = log mean_b Z_b`` and the standard error is the spread of the
``Z_b``, ``sd(Z_b) / (mean(Z_b) sqrt(B))``.  That spread is an honest measure: a delta-method sum of
stage-weight variances assumes independent particles and, with one MH move per stage, was measured
three times too small.  ``n_islands=1`` gives the plain single-population sampler (error ``None``
then, unless ``evidence="importance"``).  ``evidence="importance"`` adds the importance-sampling
stage of :func:`~flutterlab.inference.tmcmc`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ._common import (CountedLikelihood, Reporter, as_rng, check_fraction, check_positive_int, combine_islands,
                      island_logsum, island_normalise, island_resample, kish_ess, next_beta_ess,
                      normalise_log_weights, prior_population, proposal_scale_or_default, weighted_mean_cov,
                      check_importance, check_prior, proposal_chol)
from ._mixture import importance_evidence
from .posterior import Posterior
from .tmcmc import mh_moves

__all__ = ["smc"]


def smc(log_likelihood, prior, n_samples: int = 1000, rng=None, *, target_ess: float = 0.9,
        resample_threshold: float = 0.5, n_steps: int = 1, n_islands: int | None = None, target_acceptance: float = 0.25,
        proposal_scale: float | None = None, max_stages: int = 500, evidence: str = "tempering",
        n_importance: int = 8000, evidence_tol: float = 0.005, defensive: float = 0.05, widen: float = 1.2,
        final_resample: bool = False, progress=None, cancel=None) -> Posterior:
    """Sample ``prior * L`` by adaptive-tempering SMC (see the module docstring).

    Parameters
    ----------
    n_samples
        Number of particles ``N`` (all islands together).
    target_ess
        Conditional ESS fraction kept by each tempering step (smaller: fewer, larger steps).
    resample_threshold
        An island is resampled when its ESS falls below ``resample_threshold`` times its size.
    n_steps
        MH rejuvenation steps per particle and stage.
    n_islands
        Independent islands for the evidence error (``1 <= n_islands <= N / 10``); default
        ``min(10, N // 10)``.
    evidence
        ``"tempering"`` (default) or ``"importance"`` (adds an importance-sampling stage).
    final_resample
        Return an equally weighted resample instead of the weighted particles.
    progress, cancel
        As for :func:`~flutterlab.inference.tmcmc`.
    """
    check_prior(prior)
    d = int(prior.dim)
    N = check_positive_int("n_samples", n_samples, 2)
    check_fraction("target_ess", target_ess, 0.0, 1.0, open_hi=True)
    check_fraction("resample_threshold", resample_threshold, 0.0, 1.0)
    check_positive_int("n_steps", n_steps, 1)
    B = max(1, min(10, N // 10)) if n_islands is None else check_positive_int("n_islands", n_islands, 1)
    if B > 1 and N < 10 * B:
        raise ParameterError(f"parameter 'n_islands' = {B} needs n_samples >= {10 * B} (10 particles per island)")
    check_positive_int("max_stages", max_stages, 1)
    check_fraction("target_acceptance", target_acceptance, 0.0, 1.0, open_hi=True)
    if evidence not in ("importance", "tempering"):
        raise ParameterError(f"parameter 'evidence' must be 'importance' or 'tempering', got {evidence!r}")
    rng = as_rng(rng)
    rep = Reporter(progress, cancel)
    loglik = CountedLikelihood(log_likelihood, d)
    scale = proposal_scale_or_default(proposal_scale, d)
    island = np.arange(N) % B
    sizes = np.bincount(island, minlength=B)

    theta, lp, ll = prior_population(prior, N, rng, loglik)
    n_dead0 = int(np.sum(~np.isfinite(ll)))
    # zero-likelihood particles carry no weight; each island starts with log Z_b = log(alive fraction)
    logW = np.where(np.isfinite(ll), 0.0, -np.inf)
    log_z_b = island_logsum(logW, island, B) - np.log(sizes)
    beta = 0.0
    betas, accs_stage, scales, ess_stage, n_resampled = [0.0], [], [], [], []
    status, message = "completed", ""
    rep.report(0.0, f"stage 0: {N} prior samples")

    def pooled_weights(logW, log_z_b):
        # posterior weights of the island mixture: island b gets mass Z_b / sum Z
        Wi = island_normalise(logW, island, B)
        zb = np.exp(log_z_b - np.max(log_z_b)) if np.any(np.isfinite(log_z_b)) else np.ones(B)
        Wp = Wi * zb[island]
        return Wp / Wp.sum()

    while beta < 1.0:
        if rep.should_stop():
            break
        if len(betas) > max_stages:
            status, message = "max_stages", f"stopped after {max_stages} stages at beta = {beta:.3g}"
            break
        Wsched = island_normalise(logW, island, B) / B
        beta_new = next_beta_ess(ll, Wsched, beta, target_ess)
        inc = np.where(np.isfinite(ll), (beta_new - beta) * ll, -np.inf)
        a = logW + inc
        log_z_b = log_z_b + island_logsum(a, island, B) - island_logsum(logW, island, B)
        logW = np.where(np.isfinite(a), a - np.max(a[np.isfinite(a)]), -np.inf)
        beta = beta_new
        betas.append(beta)
        Wi = island_normalise(logW, island, B)
        ess_b = np.array([kish_ess(Wi[island == b]) for b in range(B)])
        ess_stage.append(float(np.sum(ess_b)))
        _, C = weighted_mean_cov(theta, pooled_weights(logW, log_z_b))
        which = ess_b < resample_threshold * sizes
        if beta >= 1.0 and final_resample:
            which[:] = True
        if which.any():
            idx = island_resample(Wi, island, B, rng, which=which)
            theta, ll, lp = theta[idx], ll[idx], lp[idx]
            reset = which[island]
            logW = np.where(reset, 0.0, logW)
        n_resampled.append(int(which.sum()))
        chol = proposal_chol(C, 1.0)
        live = np.isfinite(logW) & np.isfinite(ll)
        th_l, ll_l, lp_l, scale, accs = mh_moves(
            loglik, prior, theta[live], ll[live], lp[live], beta, chol, scale, rng,
            target_acceptance=target_acceptance, n_moves=0.0, min_steps=n_steps, max_steps=n_steps,
            reporter=rep)
        theta[live], ll[live], lp[live] = th_l, ll_l, lp_l
        accs_stage.append(float(np.mean(accs)))
        scales.append(scale)
        frac = 0.9 * min(1.0, max(0.0, 1.0 + math.log10(max(beta, 1e-6)) / 6.0))
        rep.report(frac if evidence == "importance" else frac / 0.9,
                   f"stage {len(betas) - 1}: beta = {beta:.4g}, ESS {ess_stage[-1]:.0f}, "
                   f"acceptance {accs_stage[-1]:.2f}")

    finished = beta >= 1.0 and not rep.cancelled
    lz_t, err_t = combine_islands(log_z_b)
    if not finished:
        lz_t, err_t = None, None
    diagnostics = {
        "status": "cancelled" if rep.cancelled else status,
        "message": (f"cancelled at stage {len(betas) - 1}, beta = {beta:.4g}" if rep.cancelled else message),
        "n_stages": len(betas) - 1,
        "betas": betas,
        "proposal_scales": scales,
        "stage_ess": ess_stage,
        "islands_resampled": n_resampled,
        "n_islands": B,
        "log_evidence_islands": log_z_b.tolist() if finished else None,
        "target_ess": target_ess,
        "n_zero_likelihood_stage0": n_dead0,
        "n_nan": loglik.n_nan,
        "beta": beta,
        "log_evidence_tempering": lz_t,
        "log_evidence_tempering_error": err_t,
    }
    W = pooled_weights(logW, log_z_b)
    keep = W > 0
    samples, weights = theta[keep], W[keep]
    lz, lz_err = lz_t, err_t
    if finished and evidence == "importance":
        res = importance_evidence(loglik, prior, samples, weights, rng, n_max=n_importance,
                                  n_min=min(1000, n_importance), batch=1000, tol=evidence_tol, defensive=defensive,
                                  widen=widen, reporter=rep, fraction0=0.9)
        if res is not None and res["log_z"] is not None:
            ok = np.isfinite(res["log_weights"])
            diagnostics["particles"] = samples
            diagnostics["particle_weights"] = weights
            samples, weights = res["theta"][ok], normalise_log_weights(res["log_weights"][ok])
            lz, lz_err = res["log_z"], res["se"]
            diagnostics["importance"] = {k: res[k] for k in ("n_draws", "ess", "cv2", "n_components",
                                                             "defensive", "widen")}
            check_importance(diagnostics, lz, lz_err, lz_t, err_t)
        if rep.cancelled:
            diagnostics["status"] = "cancelled"
            diagnostics["message"] = "cancelled during the importance-sampling evidence stage"
    if weights.size and np.allclose(weights, weights[0], rtol=1e-12, atol=0):
        weights = None
    diagnostics["ess"] = kish_ess(weights) if weights is not None else float(samples.shape[0])
    diagnostics["wall_time"] = rep.elapsed()
    rep.report(1.0, f"done: {diagnostics['status']}")
    return Posterior(samples=samples, weights=weights, log_evidence=lz, log_evidence_error=lz_err,
                     n_evaluations=loglik.n_evaluations, acceptance_rates=accs_stage, diagnostics=diagnostics,
                     method="smc", names=tuple(getattr(prior, "names", ()) or ()))
