"""Quality metrics of an identification (thesis Section 4.4) and sampler diagnostics.

* ``cov = std / mu`` (coefficient of variation of a prediction),
* ``bias = |mu - e| / e`` (Eq 4.13; ``e`` the true or experimental value),
* ``quality = sqrt(bias^2 + cov^2)`` (Eq 4.14; 0 is ideal),
* acceptance rate of Metropolis moves,
* effective sample size: autocorrelation-based for Markov chains (Geyer's initial monotone
  sequence over the multi-chain autocorrelation, as in Stan), Kish's for importance weights,
* split R-hat (Gelman-Rubin) for several chains.

``bias`` and ``cov`` divide by ``|e|`` and ``|mu|`` (the thesis writes ``e`` and ``mu``, positive
there) so that they stay non-negative for negative quantities; a zero denominator gives ``inf``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError, ShapeError
from ._common import kish_ess

__all__ = ["cov", "bias", "quality", "quality_metrics", "acceptance_rate", "effective_sample_size",
           "kish_ess", "split_rhat", "autocorrelation"]


def _safe_div(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(b != 0, a / np.where(b != 0, b, 1.0), np.where(a == 0, 0.0, np.inf))
    return out if out.ndim else float(out)


def cov(std=None, mean=None, *, samples=None, weights=None, axis=0):
    """Coefficient of variation ``std / |mean|``.

    Either ``cov(std, mean)`` from moments, or ``cov(samples=..., weights=None)`` from a sample
    (per column for a 2-D array)."""
    if samples is not None:
        x = np.asarray(samples, dtype=float)
        if weights is None:
            mean = x.mean(axis=axis)
            std = x.std(axis=axis, ddof=1) if x.shape[axis] > 1 else np.zeros_like(mean)
        else:
            w = np.asarray(weights, dtype=float)
            if x.ndim == 1:
                x = x[:, None]
            if w.shape != (x.shape[0],):
                raise ShapeError(f"weights must have shape ({x.shape[0]},), got {w.shape}")
            w = w / w.sum()
            mean = w @ x
            std = np.sqrt(w @ (x - mean) ** 2)
            if np.ndim(samples) == 1:
                mean, std = float(mean[0]), float(std[0])
    if std is None or mean is None:
        raise ParameterError("cov needs (std, mean) or samples=")
    return _safe_div(std, np.abs(mean))


def bias(mean, true):
    """Relative bias ``|mean - true| / |true|`` (thesis Eq 4.13)."""
    m = np.asarray(mean, dtype=float)
    e = np.asarray(true, dtype=float)
    return _safe_div(np.abs(m - e), np.abs(e))


def quality(bias_value, cov_value):
    """``sqrt(bias^2 + cov^2)`` (thesis Eq 4.14)."""
    b = np.asarray(bias_value, dtype=float)
    c = np.asarray(cov_value, dtype=float)
    out = np.sqrt(b * b + c * c)
    return out if out.ndim else float(out)


def quality_metrics(mean, std, true) -> dict:
    """``{"cov", "bias", "quality"}`` for predictions ``mean +- std`` against ``true`` (arrays broadcast)."""
    c = cov(std, mean)
    b = bias(mean, true)
    return {"cov": c, "bias": b, "quality": quality(b, c)}


def acceptance_rate(accepted) -> float:
    """Fraction of accepted proposals; ``accepted`` is a boolean array (any shape) or a chain
    ``(n, d)`` whose repeated consecutive rows count as rejections."""
    a = np.asarray(accepted)
    if a.dtype == bool:
        if a.size == 0:
            raise ParameterError("acceptance_rate of an empty array")
        return float(a.mean())
    x = np.asarray(a, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.shape[0] < 2:
        raise ParameterError("acceptance_rate of a chain needs at least two states")
    moved = np.any(x[1:] != x[:-1], axis=1)
    return float(moved.mean())


def _as_chains(chains) -> np.ndarray:
    x = np.asarray(chains, dtype=float)
    if x.ndim == 1:
        x = x[None, :, None]
    elif x.ndim == 2:
        x = x[None, :, :]
    if x.ndim != 3:
        raise ShapeError(f"chains must have shape (n,), (n, d) or (n_chains, n, d), got {np.shape(chains)}")
    if x.shape[1] < 4:
        raise ParameterError(f"chains need at least 4 draws, got {x.shape[1]}")
    return x


def autocorrelation(x) -> np.ndarray:
    """Autocorrelation of a 1-D series at all lags (FFT, biased estimator), ``rho[0] = 1``."""
    x = np.asarray(x, dtype=float)
    n = x.size
    xc = x - x.mean()
    nfft = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(xc, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[:n]
    return ac / ac[0] if ac[0] > 0 else np.where(np.arange(n) == 0, 1.0, 0.0)


def _autocov(x):
    n = x.size
    xc = x - x.mean()
    nfft = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(xc, nfft)
    return np.fft.irfft(f * np.conj(f), nfft)[:n] / n


def effective_sample_size(chains) -> np.ndarray:
    """Autocorrelation-based ESS per parameter, shape ``(d,)``.

    ``chains`` is ``(n,)``, ``(n, d)`` or ``(n_chains, n, d)``.  The multi-chain autocorrelation
    ``rho_t = 1 - (W - mean_c acov_c(t)) / var+`` (``W`` within-chain variance, ``var+`` the pooled
    variance estimate including between-chain spread) is summed in adjacent pairs, truncated at
    the first negative pair and made monotone (Geyer 1992); ``ESS = m n / tau`` with
    ``tau = -1 + 2 sum pairs``.
    """
    x = _as_chains(chains)
    m, n, d = x.shape
    out = np.empty(d)
    for j in range(d):
        acov = np.array([_autocov(x[c, :, j]) for c in range(m)])
        means = x[:, :, j].mean(axis=1)
        W = np.mean(acov[:, 0]) * n / (n - 1)
        var_plus = W * (n - 1) / n + (np.var(means, ddof=1) if m > 1 else 0.0)
        if var_plus <= 0:
            out[j] = float(m * n)
            continue
        rho = 1.0 - (W - acov.mean(axis=0)) / var_plus
        rho[0] = 1.0
        tau = -1.0
        prev = np.inf
        for k in range(0, n - 1, 2):
            p = rho[k] + rho[k + 1]
            if p < 0:
                break
            p = min(p, prev)
            tau += 2.0 * p
            prev = p
        out[j] = m * n / max(tau, 1.0 / np.log10(max(m * n, 10)))
    return out


def split_rhat(chains) -> np.ndarray:
    """Split-R-hat per parameter (Gelman et al. 2013), shape ``(d,)``; needs ``(n_chains, n, d)``."""
    x = _as_chains(chains)
    m, n, d = x.shape
    half = n // 2
    s = np.concatenate([x[:, :half], x[:, n - half:]], axis=0)  # 2m chains of length half
    means = s.mean(axis=1)
    W = s.var(axis=1, ddof=1).mean(axis=0)
    B = half * means.var(axis=0, ddof=1)
    var_plus = (half - 1) / half * W + B / half
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(var_plus / W)
    return np.where(W > 0, r, 1.0)
