"""Adaptive Metropolis-Hastings with several chains evaluated as one population.

``n_chains`` random-walk Metropolis chains advance together: each step proposes one point per
chain and evaluates the likelihood on all of them in a single call.

* **Start.**  ``n_init`` prior draws are evaluated and the chains start from a systematic
  resample of them in proportion to their likelihood (a cheap importance start that shortens the
  burn-in); or from ``initial`` if given.
* **Burn-in with adaptation** (Haario, Saksman & Tamminen 2001).  The Gaussian proposal covariance
  is ``lambda^2 * (C + eps I)`` with ``C`` the covariance of the pooled chain history (its most
  recent half, so the transient is forgotten), recomputed every ``adapt_interval`` steps, and
  ``lambda`` adjusted by a Robbins-Monro rule toward ``target_acceptance`` (started at
  ``2.38 / sqrt(d)``, the Gaussian optimum).  Burn-in draws are discarded.
* **Sampling.**  The proposal is frozen after burn-in, so the kept chains are exact (non-adaptive)
  Metropolis-Hastings chains.  Proposals outside the prior support are rejected without evaluating
  the likelihood.

Diagnostics: acceptance rate per chain, autocorrelation ESS and split R-hat per parameter.
MCMC does not give the evidence; ``evidence=True`` adds the importance-sampling stage used by
:func:`~flutterlab.inference.tmcmc` on the posterior sample.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError, ShapeError
from ._common import (CountedLikelihood, Reporter, as_rng, check_fraction, check_positive_int,
                      normalise_log_weights, prior_population, systematic_resample, weighted_mean_cov,
                      check_prior, proposal_chol)
from ._mixture import importance_evidence
from .posterior import Posterior

__all__ = ["mcmc"]


#: split R-hat above this: the chains disagree (Gelman & Rubin's classic 1.1; Vehtari et al. 2021 ask for 1.01 before a
#: result is final, so values between are reported in ``diagnostics`` but not warned about)
RHAT_WARN = 1.1
#: bulk effective sample size below this (per parameter): the intervals rest on too few independent draws
ESS_WARN = 50


def mixing_warnings(diagnostics: dict, names) -> None:
    """Add ``diagnostics["warnings"]`` when the chains have not mixed (R-hat, ESS; see RHAT_WARN, ESS_WARN).

    Chains that each stay in one of several modes give a high R-hat; chains that all sit in one mode give none:
    MCMC cannot see a mode it never visited, so the warnings name TMCMC or SMC for multimodal posteriors."""
    out = diagnostics.setdefault("warnings", [])
    rh = diagnostics.get("rhat")
    if rh is not None:
        bad = [(n, r) for n, r in zip(names, rh) if not (r <= RHAT_WARN)]
        if bad:
            out.append(f"MCMC chains have not mixed: split R-hat {', '.join(f'{n} {r:.3g}' for n, r in bad)} > "
                       f"{RHAT_WARN:g} (the chains disagree, e.g. each stays in another mode): the posterior, its mode "
                       f"masses and the evidence are not reliable; use the TMCMC or SMC sampler, or a longer burn-in")
    es = diagnostics.get("ess")
    if es is not None:
        low = [(n, e) for n, e in zip(names, es) if not (e >= ESS_WARN)]
        if low:
            out.append(f"MCMC effective sample size {', '.join(f'{n} {e:.0f}' for n, e in low)} < {ESS_WARN} "
                       f"independent draws: the intervals are rough; raise n_samples or thin less")


def mcmc(log_likelihood, prior, n_samples: int = 10000, rng=None, *, n_chains: int = 8, burn_in: int = 1000,
         thin: int = 1, initial=None, n_init: int | None = None, proposal_cov=None, adapt: bool = True,
         adapt_interval: int = 20, target_acceptance: float = 0.25, evidence: bool = False,
         n_importance: int = 8000, evidence_tol: float = 0.005, progress=None, cancel=None) -> Posterior:
    """Sample ``prior * L`` with adaptive Metropolis-Hastings (see the module docstring).

    Parameters
    ----------
    n_samples
        Kept draws over all chains (``ceil(n_samples / n_chains)`` per chain, after thinning).
    n_chains
        Chains advanced together (one likelihood call of ``n_chains`` rows per step).
    burn_in
        Steps per chain discarded (and used for adaptation).
    thin
        Keep every ``thin``-th state.
    initial
        ``(n_chains, d)`` starting points (inside the prior support); default: importance start.
    n_init
        Prior draws for the importance start (default ``max(20 * n_chains, 200)``).
    proposal_cov
        Initial proposal covariance (default: from the importance start).
    adapt
        Adapt the proposal during burn-in (Haario AM plus scale); ``False`` keeps it fixed.
    evidence
        Estimate ``log Z`` by importance sampling from a mixture fitted to the chains.
    progress, cancel
        ``progress(fraction, message)``; ``cancel()`` returning True stops and returns what is kept.
    """
    check_prior(prior)
    d = int(prior.dim)
    n_samples = check_positive_int("n_samples", n_samples, 1)
    m = check_positive_int("n_chains", n_chains, 1)
    burn_in = check_positive_int("burn_in", burn_in, 0)
    thin = check_positive_int("thin", thin, 1)
    adapt_interval = check_positive_int("adapt_interval", adapt_interval, 1)
    check_fraction("target_acceptance", target_acceptance, 0.0, 1.0, open_hi=True)
    rng = as_rng(rng)
    rep = Reporter(progress, cancel)
    loglik = CountedLikelihood(log_likelihood, d)
    n_keep = int(math.ceil(n_samples / m))
    n_total = burn_in + n_keep * thin

    # ---------------------------------------------------------------- start
    if initial is not None:
        x = np.asarray(initial, dtype=float)
        if x.shape != (m, d):
            raise ShapeError(f"initial must have shape (n_chains, d) = ({m}, {d}), got {x.shape}")
        lp = prior.logpdf(x)
        if not np.all(np.isfinite(lp)):
            raise ParameterError("every initial point must lie inside the prior support")
        ll = loglik(x)
        if not np.all(np.isfinite(ll)):
            raise ParameterError("every initial point must have a finite log-likelihood")
        C0 = prior.cov() * 0.01 if proposal_cov is None else None
    else:
        n0 = max(20 * m, 200) if n_init is None else check_positive_int("n_init", n_init, m)
        t0, lp0, ll0 = prior_population(prior, n0, rng, loglik)
        W0 = normalise_log_weights(ll0)
        idx = systematic_resample(W0, m, rng)
        x, lp, ll = t0[idx].copy(), lp0[idx].copy(), ll0[idx].copy()
        C0 = None
        if proposal_cov is None:
            _, Cw = weighted_mean_cov(t0, W0)
            ok = np.all(np.isfinite(Cw)) and np.linalg.matrix_rank(Cw) == d and 1.0 / np.sum(W0 ** 2) >= 2 * d
            C0 = Cw if ok else prior.cov() * 0.01
    if proposal_cov is not None:
        C0 = np.asarray(proposal_cov, dtype=float)
        if C0.shape != (d, d):
            raise ShapeError(f"proposal_cov must have shape ({d}, {d}), got {C0.shape}")
    lam = 2.38 / math.sqrt(d)
    chol = proposal_chol(C0, 1.0)
    eps = 1e-10 * np.diag(C0).max()

    chains = np.empty((m, n_keep, d))
    kept_ll = np.empty((m, n_keep))
    hist = np.empty((burn_in, m, d)) if burn_in else None
    acc_burn = np.zeros(m)
    acc_keep = np.zeros(m)
    n_kept = 0
    status = "completed"
    report_every = max(1, n_total // 100)
    for t in range(n_total):
        prop = x + lam * rng.standard_normal((m, d)) @ chol.T
        lp_p = prior.logpdf(prop)
        ok = np.isfinite(lp_p)
        ll_p = loglik.where(prop, ok)
        with np.errstate(invalid="ignore"):
            log_alpha = (ll_p - ll) + (lp_p - lp)
        log_alpha = np.where(ok & np.isfinite(ll_p), log_alpha, -np.inf)
        acc = np.log(rng.random(m)) < log_alpha
        x = np.where(acc[:, None], prop, x)
        ll = np.where(acc, ll_p, ll)
        lp = np.where(acc, lp_p, lp)
        if t < burn_in:
            hist[t] = x
            acc_burn += acc
            if adapt:
                gamma = 1.0 / (1.0 + t / adapt_interval) ** 0.6
                lam *= math.exp(gamma * (acc.mean() - target_acceptance))
                if (t + 1) % adapt_interval == 0 and t + 1 >= 2 * adapt_interval:
                    h = hist[(t + 1) // 2: t + 1].reshape(-1, d)
                    _, Ch = weighted_mean_cov(h)
                    if np.all(np.isfinite(Ch)) and np.max(np.diag(Ch)) > 0:
                        # Haario: s_d (C + eps I); the 2.38^2/d factor lives in lam
                        chol = proposal_chol(Ch + eps * np.eye(d), 1.0)
        else:
            acc_keep += acc
            k = t - burn_in
            if (k + 1) % thin == 0:
                chains[:, n_kept] = x
                kept_ll[:, n_kept] = ll
                n_kept += 1
        if (t + 1) % report_every == 0:
            rep.report((t + 1) / n_total, f"step {t + 1} of {n_total}" + (" (burn-in)" if t < burn_in else ""))
            if rep.should_stop():
                status = "cancelled"
                break
    chains = chains[:, :n_kept]
    n_steps_kept = max(1, (t + 1 - burn_in)) if n_kept else 0
    acc_rates = (acc_keep / n_steps_kept).tolist() if n_kept else (acc_burn / max(1, min(t + 1, burn_in))).tolist()
    diagnostics = {
        "status": status,
        "message": "" if status == "completed" else f"cancelled after {t + 1} of {n_total} steps",
        "n_chains": m,
        "burn_in": burn_in,
        "thin": thin,
        "n_per_chain": n_kept,
        "burn_in_acceptance": (acc_burn / max(1, burn_in)).tolist() if burn_in else [],
        "proposal_scale": lam,
        "proposal_cov": (lam ** 2) * (chol @ chol.T),
        "n_nan": loglik.n_nan,
    }
    if n_kept >= 4:  # ESS and R-hat by ArviZ (rank-normalised bulk ESS, split R-hat)
        from .arviz_io import ess as _az_ess, rhat as _az_rhat

        diagnostics["ess"] = _az_ess(chains).tolist()
        diagnostics["rhat"] = _az_rhat(chains).tolist() if m > 1 else None
        mixing_warnings(diagnostics, tuple(getattr(prior, "names", ()) or ()) or tuple(f"x{j}" for j in range(d)))
    samples = chains.reshape(-1, d) if n_kept else np.empty((0, d))
    diagnostics["chain_layout"] = "chain-major"
    if n_kept and n_kept * m > n_samples:
        # keep exactly n_samples draws: whole chain prefixes, chain-major order is not needed
        samples = np.transpose(chains, (1, 0, 2)).reshape(-1, d)[:n_samples]
        diagnostics["chain_layout"] = "draw-major" if n_samples % m == 0 else None
    lz = lz_err = None
    weights = None
    if evidence and status == "completed" and samples.shape[0] >= 10:
        res = importance_evidence(loglik, prior, samples, None, rng, n_max=n_importance,
                                  n_min=min(1000, n_importance), batch=1000, tol=evidence_tol, reporter=rep,
                                  fraction0=1.0)
        if res is not None and res["log_z"] is not None:
            lz, lz_err = res["log_z"], res["se"]
            diagnostics["importance"] = {k: res[k] for k in ("n_draws", "ess", "cv2", "n_components",
                                                             "defensive", "widen")}
    diagnostics["wall_time"] = rep.elapsed()
    rep.report(1.0, f"done: {status}")
    return Posterior(samples=samples, weights=weights, log_evidence=lz, log_evidence_error=lz_err,
                     n_evaluations=loglik.n_evaluations, acceptance_rates=acc_rates, diagnostics=diagnostics,
                     method="mcmc", names=tuple(getattr(prior, "names", ()) or ()))
