"""Gaussian mixtures fitted to (weighted) posterior samples, and the importance-sampling evidence.

Used by the samplers' evidence refinement (``evidence="importance"``): the tempering run gives a
sample of the posterior; a Gaussian mixture ``g`` (components chosen by BIC) is fitted to it and
widened slightly; fresh draws from the *defensive* proposal ``q = a prior + (1 - a) g``
(Hesterberg 1995) give the unbiased estimate ``Z = mean(L p / q)`` with a CLT standard error.
Because ``q >= a p``, every weight is at most ``L / a``: the weights have finite variance whatever
the fit, so the estimate is consistent.  Its standard error is not to be trusted when the fit misses a
mode, though: the defensive part puts only a fraction ``a`` of the draws on the prior, and a narrow mode
the samples never visited is then hit by almost none of them, so the error looks small while the
estimate lacks that mode's mass (an MCMC run whose chains all sit in one mode of two: log Z off by
log 0.7 with a standard error of 0.004).  TMCMC and SMC, which reach the posterior from the prior,
are the samplers for the evidence of a multimodal posterior.
"""

from __future__ import annotations

import math

import numpy as np

from ._common import weighted_mean_cov

__all__ = ["GaussianMixture", "fit_mixture", "row_sum"]

_LOG2PI = math.log(2.0 * math.pi)


class GaussianMixture:
    """``sum_k pi_k N(mu_k, S_k)`` with sampling and log density."""

    def __init__(self, weights, means, covs):
        self.weights = np.asarray(weights, dtype=float)
        self.weights = self.weights / self.weights.sum()
        self.means = np.asarray(means, dtype=float)
        self.covs = np.asarray(covs, dtype=float)
        self.chols = np.linalg.cholesky(self.covs)
        self._inv_chols = np.linalg.inv(self.chols)
        self.logdets = 2.0 * np.sum(np.log(np.diagonal(self.chols, axis1=1, axis2=2)), axis=1)

    @property
    def n_components(self) -> int:
        return self.weights.size

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    def widened(self, factor: float) -> "GaussianMixture":
        """The same mixture with every covariance multiplied by ``factor``."""
        return GaussianMixture(self.weights, self.means, self.covs * factor)

    def component_logpdf(self, x: np.ndarray) -> np.ndarray:
        """``(n, K)`` array of ``log pi_k + log N(x; mu_k, S_k)``."""
        x = np.asarray(x, dtype=float)
        n, d = x.shape
        q = np.empty((n, self.n_components))
        for k in range(self.n_components):
            z = (x - self.means[k]) @ self._inv_chols[k].T
            q[:, k] = row_sum(z * z)
        return np.log(self.weights) - 0.5 * q - 0.5 * self.logdets - 0.5 * d * _LOG2PI

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        return _lse_rows(self.component_logpdf(x))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        k = rng.choice(self.n_components, size=n, p=self.weights)
        z = rng.standard_normal((n, self.dim))
        return self.means[k] + np.einsum("nij,nj->ni", self.chols[k], z)


def row_sum(a: np.ndarray) -> np.ndarray:
    """``np.sum(a, axis=1)`` of a 2-D array bit for bit, by column additions when it has at most 15 columns.

    numpy sums a short row left to right below 8 elements and, from 8 to 15, as the tree
    ``((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))`` followed by the rest in order (its pairwise
    summation); the same additions over whole columns take a tenth of the time on the (n, 2 to 8) arrays
    of the mixture fits (tested against ``np.sum`` for 1 to 20 columns)."""
    a = np.asarray(a)
    K = a.shape[1]
    if K == 0 or K > 15:
        return np.sum(a, axis=1)
    if K == 1:
        return a[:, 0].copy()
    if K < 8:
        s = a[:, 0] + a[:, 1]
        for j in range(2, K):
            s = s + a[:, j]
        return s
    c = [a[:, j] for j in range(8)]
    s = ((c[0] + c[1]) + (c[2] + c[3])) + ((c[4] + c[5]) + (c[6] + c[7]))
    for j in range(8, K):
        s = s + a[:, j]
    return s


def _lse_rows(a: np.ndarray) -> np.ndarray:
    m = np.max(a, axis=1)
    m = np.where(np.isfinite(m), m, 0.0)
    return m + np.log(row_sum(np.exp(a - m[:, None])))


def _kmeanspp(x, w, K, rng):
    n = x.shape[0]
    centres = [x[rng.choice(n, p=w)]]
    d2 = np.sum((x - centres[0]) ** 2, axis=1)
    for _ in range(1, K):
        p = w * d2
        s = p.sum()
        if s <= 0:
            break
        centres.append(x[rng.choice(n, p=p / s)])
        d2 = np.minimum(d2, np.sum((x - centres[-1]) ** 2, axis=1))
    return np.array(centres)


def _em(x, w, K, rng, reg, n_iter=60, tol=1e-4):
    """Weighted EM for a K-component Gaussian mixture; returns (mixture, weighted log-likelihood)."""
    n, d = x.shape
    # standardise so k-means++ distances are meaningful
    mu0, c0 = weighted_mean_cov(x, w)
    sd = np.sqrt(np.maximum(np.diag(c0), 1e-300))
    xs = (x - mu0) / sd
    centres = _kmeanspp(xs, w, K, rng)
    K = centres.shape[0]
    lab = np.argmin(((xs[:, None, :] - centres[None, :, :]) ** 2).sum(-1), axis=1)
    R = np.zeros((n, K))
    R[np.arange(n), lab] = 1.0
    prev = -np.inf
    ll = -np.inf
    gm = None
    for _ in range(n_iter):
        Rw = R * w[:, None]
        nk = Rw.sum(axis=0)
        keep = nk > 1e-10
        if not keep.all():
            Rw, nk = Rw[:, keep], nk[keep]
        pis = nk / nk.sum()
        means = (Rw.T @ x) / nk[:, None]
        covs = np.empty((nk.size, d, d))
        for k in range(nk.size):
            xc = x - means[k]
            covs[k] = (xc * Rw[:, k:k + 1]).T @ xc / nk[k] + reg
        gm = GaussianMixture(pis, means, covs)
        lp = gm.component_logpdf(x)
        lse = _lse_rows(lp)
        ll = float(np.sum(w * lse))
        R = np.exp(lp - lse[:, None])
        if ll - prev < tol:
            break
        prev = ll
    return gm, ll


def fit_mixture(x: np.ndarray, w: np.ndarray | None, rng: np.random.Generator, max_components: int = 8,
                n_init: int = 2) -> GaussianMixture:
    """Fit a Gaussian mixture to weighted samples, choosing the number of components by BIC.

    The effective sample size (Kish) of the weights plays the role of ``n`` in the BIC.  A small
    ridge (``1e-6`` of each marginal variance) keeps the covariances positive definite.
    """
    x = np.asarray(x, dtype=float)
    n, d = x.shape
    w = np.full(n, 1.0 / n) if w is None else np.asarray(w, dtype=float) / np.sum(w)
    n_eff = 1.0 / np.sum(w * w)
    _, c0 = weighted_mean_cov(x, w)
    reg = np.diag(np.maximum(1e-6 * np.diag(c0), 1e-300))
    best, best_bic = None, np.inf
    n_par = lambda K: K * (d + d * (d + 1) / 2) + K - 1
    Kmax = int(max(1, min(max_components, n_eff // (4 * (d + d * (d + 1) / 2 + 1)))))
    worse = 0
    for K in range(1, Kmax + 1):
        fits = [_em(x, w, K, rng, reg) for _ in range(1 if K == 1 else n_init)]
        gm, ll = max(fits, key=lambda t: t[1])
        bic = -2.0 * n_eff * ll + n_par(gm.n_components) * math.log(n_eff)
        if bic < best_bic:
            best, best_bic, worse = gm, bic, 0
        else:
            worse += 1
            if worse >= 2:
                break
    return best


def importance_evidence(loglik, prior, x, w, rng, *, n_max: int = 8000, n_min: int = 1000, batch: int = 1000,
                        tol: float = 0.005, defensive: float = 0.05, widen: float = 1.2,
                        max_components: int = 8, reporter=None, fraction0: float = 0.9):
    """Importance-sampling estimate of ``log Z`` from a mixture fitted to posterior samples ``(x, w)``.

    Draws are added in batches of ``batch`` until the standard error of ``log Z`` is below ``tol``
    (after at least ``n_min`` draws) or ``n_max`` draws were made.  Rows outside the prior support
    have zero weight and are not evaluated.  Returns a dict (see the keys below) or ``None`` if
    cancelled before the first batch.
    """
    gm = fit_mixture(x, w, rng, max_components=max_components).widened(widen)
    la, lb = math.log(defensive), math.log1p(-defensive)
    thetas, logws = [], []
    n_drawn = 0
    log_z = se = None
    while n_drawn < n_max:
        if reporter is not None and reporter.should_stop():
            break
        m = min(batch, n_max - n_drawn)
        from_prior = rng.random(m) < defensive
        t = np.empty((m, x.shape[1]))
        n_p = int(from_prior.sum())
        if n_p:
            t[from_prior] = prior.sample(n_p, rng)
        if m - n_p:
            t[~from_prior] = gm.sample(m - n_p, rng)
        lp = prior.logpdf(t)
        ok = np.isfinite(lp)
        lq = np.logaddexp(la + lp, lb + gm.logpdf(t))
        ll = loglik.where(t, ok)
        lw = np.where(ok & np.isfinite(ll), ll + lp - lq, -np.inf)
        thetas.append(t)
        logws.append(lw)
        n_drawn += m
        all_lw = np.concatenate(logws)
        mx = np.max(all_lw)
        if np.isfinite(mx):
            ww = np.exp(all_lw - mx)
            mean = ww.mean()
            log_z = float(math.log(mean) + mx)
            se = float(ww.std(ddof=1) / (mean * math.sqrt(ww.size))) if ww.size > 1 else float("inf")
        if reporter is not None:
            reporter.report(fraction0 + (1 - fraction0) * n_drawn / n_max,
                            f"importance sampling: {n_drawn} draws, log Z = {log_z if log_z is not None else float('nan'):.4f}"
                            f" +- {se if se is not None else float('nan'):.4f}")
        if n_drawn >= n_min and se is not None and se <= tol:
            break
    if not thetas:
        return None
    theta = np.vstack(thetas)
    lw = np.concatenate(logws)
    fin = np.isfinite(lw)
    ww = np.exp(lw - np.max(lw)) if fin.any() else np.zeros_like(lw)
    ess = float(ww.sum() ** 2 / np.sum(ww ** 2)) if fin.any() else 0.0
    cv2 = float(ww.var() / ww.mean() ** 2) if fin.any() else float("inf")
    return {"log_z": log_z, "se": se, "theta": theta, "log_weights": lw, "n_draws": n_drawn, "ess": ess,
            "cv2": cv2, "n_components": gm.n_components, "defensive": defensive, "widen": widen}
