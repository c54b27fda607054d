"""Shared machinery of the samplers: random generators, the counted likelihood, resampling,
weighted moments, tempering by bisection and progress/cancel plumbing.

Nothing here is public API; the samplers (:mod:`.mcmc`, :mod:`.tmcmc`, :mod:`.smc`) build on it.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Callable

import numpy as np
from scipy.special import logsumexp

from ..errors import ParameterError, ShapeError

__all__ = [
    "check_prior", "check_importance", "proposal_chol",
    "as_rng",
    "CountedLikelihood",
    "Reporter",
    "systematic_resample",
    "multinomial_resample",
    "weighted_mean_cov",
    "normalise_log_weights",
    "kish_ess",
    "next_beta_cov",
    "next_beta_ess",
    "check_positive_int",
    "check_fraction",
]


def as_rng(rng) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` from a Generator, a seed or ``None``."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer, np.random.SeedSequence)):
        return np.random.default_rng(rng)
    raise ParameterError(f"parameter 'rng' must be a numpy Generator, an int seed or None, got {rng!r}")


def check_positive_int(name: str, value, minimum: int = 1) -> int:
    """``value`` as int >= ``minimum``, else :class:`ParameterError` naming ``name``."""
    try:
        iv = int(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter {name!r} must be an integer, got {value!r}") from exc
    if iv != value or iv < minimum:
        raise ParameterError(f"parameter {name!r} must be an integer >= {minimum}, got {value!r}")
    return iv


def check_fraction(name: str, value, lo: float = 0.0, hi: float = 1.0, *, open_lo=True, open_hi=False) -> float:
    """``value`` as float in (lo, hi] (by default), else :class:`ParameterError`."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter {name!r} must be a number, got {value!r}") from exc
    bad = (not math.isfinite(v) or (v <= lo if open_lo else v < lo) or (v >= hi if open_hi else v > hi))
    if bad:
        lb = "(" if open_lo else "["
        rb = ")" if open_hi else "]"
        raise ParameterError(f"parameter {name!r} must lie in {lb}{lo}, {hi}{rb}, got {value!r}")
    return v


class CountedLikelihood:
    """Wrap a population log-likelihood ``(n, d) -> (n,)``: check shapes, count rows evaluated.

    * Output of any other shape than ``(n,)`` raises :class:`ShapeError` naming the shape.
    * ``+inf`` raises :class:`ParameterError` (an improper likelihood).
    * ``NaN`` is treated as ``-inf`` (zero likelihood) with one :class:`RuntimeWarning`; the count is
      kept in :attr:`n_nan` and reported in the diagnostics.
    * Only rows passed in are counted: samplers never evaluate rows outside the prior support.
    """

    def __init__(self, fn: Callable, dim: int):
        if not callable(fn):
            raise ParameterError(f"parameter 'log_likelihood' must be callable, got {fn!r}")
        self.fn = fn
        self.dim = dim
        self.n_evaluations = 0
        self.n_calls = 0
        self.n_nan = 0
        self._warned = False

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        n = theta.shape[0]
        if n == 0:
            return np.empty(0)
        out = self.fn(theta)
        try:
            arr = np.asarray(out, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ShapeError(
                f"log_likelihood must return a float array of shape ({n},) for {n} parameter rows, "
                f"got {type(out).__name__} that does not convert to floats") from exc
        if arr.shape != (n,):
            hint = ""
            if arr.shape in ((n, 1), (1, n)):
                hint = " (flatten it, e.g. return values.ravel())"
            elif arr.ndim == 0:
                hint = " (a scalar: the function must evaluate the whole population, one value per row)"
            elif arr.ndim == 2 and arr.shape[0] == n:
                hint = " (one value per row is expected: sum over observations?)"
            raise ShapeError(
                f"log_likelihood returned shape {arr.shape} for {n} parameter rows of dimension "
                f"{theta.shape[1]}; expected ({n},){hint}")
        self.n_evaluations += n
        self.n_calls += 1
        if np.any(np.isposinf(arr)):
            raise ParameterError("log_likelihood returned +inf; the likelihood must be bounded")
        nan = np.isnan(arr)
        if nan.any():
            arr = arr.copy()
            arr[nan] = -np.inf
            self.n_nan += int(nan.sum())
            if not self._warned:
                warnings.warn("log_likelihood returned NaN; treated as -inf (zero likelihood)",
                              RuntimeWarning, stacklevel=3)
                self._warned = True
        return arr

    def where(self, theta: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Evaluate only the rows where ``mask`` is True; the others get ``-inf`` (not counted)."""
        out = np.full(theta.shape[0], -np.inf)
        if mask.any():
            out[mask] = self(theta[mask])
        return out


class Reporter:
    """Progress callback and cancellation flag, both optional, plus a wall clock."""

    def __init__(self, progress: Callable | None, cancel: Callable | None):
        if progress is not None and not callable(progress):
            raise ParameterError(f"parameter 'progress' must be callable or None, got {progress!r}")
        if cancel is not None and not callable(cancel):
            raise ParameterError(f"parameter 'cancel' must be callable or None, got {cancel!r}")
        self._progress = progress
        self._cancel = cancel
        self.t0 = time.perf_counter()
        self.cancelled = False

    def report(self, fraction: float, message: str) -> None:
        if self._progress is not None:
            self._progress(float(min(max(fraction, 0.0), 1.0)), message)

    def should_stop(self) -> bool:
        if self._cancel is not None and bool(self._cancel()):
            self.cancelled = True
        return self.cancelled

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


# --------------------------------------------------------------------------- weights
def proposal_scale_or_default(proposal_scale, d: int) -> float:
    """The random-walk scale: ``2.38 / sqrt(d)`` (Roberts et al.) unless given; must be > 0."""
    scale = 2.38 / math.sqrt(d) if proposal_scale is None else float(proposal_scale)
    if not (math.isfinite(scale) and scale > 0):
        raise ParameterError(f"parameter 'proposal_scale' must be positive, got {proposal_scale!r}")
    return scale


def prior_population(prior, n: int, rng: np.random.Generator, loglik):
    """``n`` prior draws with their log prior and log likelihood (evaluated inside the support only).

    Raises :class:`ParameterError` when every draw has zero likelihood.
    """
    theta = prior.sample(n, rng)
    lp = prior.logpdf(theta)
    ll = loglik.where(theta, np.isfinite(lp))
    if not np.any(np.isfinite(ll)):
        raise ParameterError(
            f"all {n} prior samples have log-likelihood -inf (zero likelihood everywhere sampled); "
            "check the likelihood, the data and the prior bounds")
    return theta, lp, ll


def normalise_log_weights(logw: np.ndarray) -> np.ndarray:
    """Normalised weights from log weights (``-inf`` allowed, at least one finite)."""
    logw = np.asarray(logw, dtype=float)
    m = np.max(logw)
    if not np.isfinite(m):
        raise ParameterError("all weights are zero (every log weight is -inf)")
    w = np.exp(logw - m)
    return w / w.sum()


def kish_ess(weights: np.ndarray) -> float:
    """Kish effective sample size ``(sum w)^2 / sum w^2``."""
    w = np.asarray(weights, dtype=float)
    s = w.sum()
    return float(s * s / np.sum(w * w)) if s > 0 else 0.0


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of a systematic resample of size ``n`` (one uniform, ``n`` evenly spaced points)."""
    w = np.asarray(weights, dtype=float)
    c = np.cumsum(w)
    c /= c[-1]
    u = (rng.random() + np.arange(n)) / n
    idx = np.searchsorted(c, u, side="right")
    return np.minimum(idx, w.size - 1)


def multinomial_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of a multinomial resample of size ``n``."""
    w = np.asarray(weights, dtype=float)
    return rng.choice(w.size, size=n, replace=True, p=w / w.sum())


def weighted_mean_cov(x: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and (reliability-weighted, unbiased) covariance of rows of ``x``."""
    x = np.asarray(x, dtype=float)
    n, d = x.shape
    if w is None:
        w = np.full(n, 1.0 / n)
    else:
        w = np.asarray(w, dtype=float) / np.sum(w)
    mu = w @ x
    xc = x - mu
    cov = (xc * w[:, None]).T @ xc
    denom = 1.0 - np.sum(w * w)
    if denom > 1e-12:
        cov /= denom
    return mu, cov


# --------------------------------------------------------------------------- tempering
def _cov_of_weights(loglik_finite: np.ndarray, n_total: int, dbeta: float) -> float:
    """COV (std/mean) of ``exp(dbeta * loglik)`` over ``n_total`` particles, zeros for the missing."""
    lw = dbeta * loglik_finite
    lw = lw - lw.max()
    w = np.exp(lw)
    mean = w.sum() / n_total
    var = (w * w).sum() / n_total - mean * mean
    return math.sqrt(max(var, 0.0)) / mean


def next_beta_cov(loglik: np.ndarray, beta: float, target_cov: float = 1.0,
                  n_bisect: int = 200) -> tuple[float, str]:
    """Next tempering exponent: the COV of the incremental weights ``L^(beta' - beta)`` equals ``target_cov``.

    Solved by bisection on ``dbeta = beta' - beta`` in ``(0, 1 - beta]``; the COV is computed in log
    space (weights rescaled by their maximum), so likelihoods of any magnitude are safe.  Particles
    with ``-inf`` log-likelihood carry zero weight.  If they are so many that even ``dbeta -> 0``
    exceeds the target, the target is applied to the particles with finite likelihood only (the
    zero weights are then removed by the resampling that follows); the returned note says so.
    """
    loglik = np.asarray(loglik, dtype=float)
    fin = loglik[np.isfinite(loglik)]
    if fin.size == 0:
        raise ParameterError("all log-likelihood values are -inf: the likelihood is zero on every sample")
    n_total = loglik.size
    note = ""
    cov0 = math.sqrt((n_total - fin.size) / fin.size)  # COV of the indicator weights as dbeta -> 0+
    if cov0 >= target_cov:
        n_total = fin.size
        note = f"{loglik.size - fin.size} of {loglik.size} particles have zero likelihood"
    hi = 1.0 - beta
    if _cov_of_weights(fin, n_total, hi) <= target_cov:
        return 1.0, note
    lo = 0.0
    for _ in range(n_bisect):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if _cov_of_weights(fin, n_total, mid) > target_cov:
            hi = mid
        else:
            lo = mid
    dbeta = lo if lo > 0 else hi
    return min(beta + dbeta, 1.0), note


def next_beta_ess(loglik: np.ndarray, weights: np.ndarray, beta: float, target: float,
                  n_bisect: int = 200) -> float:
    """Next tempering exponent by the conditional ESS (Zhou, Johansen & Aston 2016).

    ``CESS(dbeta) = N (sum W_i w_i)^2 / sum W_i w_i^2`` with ``w_i = L_i^dbeta`` and current
    normalised weights ``W_i``; the next exponent makes ``CESS / N`` equal to ``target``.
    """
    loglik = np.asarray(loglik, dtype=float)
    W = np.asarray(weights, dtype=float)
    ok = np.isfinite(loglik) & (W > 0)
    if not ok.any():
        raise ParameterError("all log-likelihood values are -inf: the likelihood is zero on every sample")
    l, W = loglik[ok], W[ok]
    Wsum = W.sum()

    def cess(db):
        lw = db * l
        lw = lw - lw.max()
        w = np.exp(lw)
        a = np.sum(W * w)
        b = np.sum(W * w * w)
        return a * a / (b * Wsum)

    hi = 1.0 - beta
    if cess(hi) >= target:
        return 1.0
    lo = 0.0
    for _ in range(n_bisect):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if cess(mid) < target:
            hi = mid
        else:
            lo = mid
    dbeta = lo if lo > 0 else hi
    return min(beta + dbeta, 1.0)


def log_mean_exp(x: np.ndarray) -> float:
    """``log(mean(exp(x)))`` computed stably (``-inf`` entries allowed)."""
    x = np.asarray(x, dtype=float)
    return float(logsumexp(x) - math.log(x.size))


# --------------------------------------------------------------------------- islands
def island_logsum(logw: np.ndarray, island: np.ndarray, n_islands: int) -> np.ndarray:
    """``log sum exp`` of ``logw`` within each island, shape ``(n_islands,)`` (``-inf`` for empty mass)."""
    out = np.full(n_islands, -np.inf)
    for b in range(n_islands):
        sel = logw[island == b]
        if sel.size and np.any(np.isfinite(sel)):
            m = np.max(sel)
            out[b] = m + math.log(np.sum(np.exp(sel - m)))
    return out


def island_normalise(logw: np.ndarray, island: np.ndarray, n_islands: int) -> np.ndarray:
    """Weights normalised to sum to one within each island (zero in islands with no mass)."""
    ls = island_logsum(logw, island, n_islands)
    with np.errstate(invalid="ignore"):
        w = np.exp(logw - ls[island])
    return np.where(np.isfinite(ls[island]), w, 0.0)


def island_resample(W: np.ndarray, island: np.ndarray, n_islands: int, rng: np.random.Generator,
                    resampler=systematic_resample, which=None) -> np.ndarray:
    """Resample within each island (sizes kept); ``which`` selects islands to resample (default all)."""
    idx = np.arange(W.size)
    for b in range(n_islands):
        if which is not None and not which[b]:
            continue
        members = np.nonzero(island == b)[0]
        wb = W[members]
        if members.size == 0 or wb.sum() <= 0:
            continue
        idx[members] = members[resampler(wb, members.size, rng)]
    return idx


def combine_islands(log_z_b: np.ndarray) -> tuple[float, float | None]:
    """``log mean_b Z_b`` and its standard error from the spread of the island estimates."""
    B = log_z_b.size
    m = np.max(log_z_b)
    if not np.isfinite(m):
        return -math.inf, None
    z = np.exp(log_z_b - m)
    mean = z.mean()
    lz = float(math.log(mean) + m)
    if B < 2:
        return lz, None
    return lz, float(z.std(ddof=1) / (mean * math.sqrt(B)))


def check_prior(prior) -> None:
    """Raise ParameterError unless ``prior`` has ``sample``, ``logpdf`` and ``dim`` (a Prior)."""
    for attr in ("sample", "logpdf", "dim"):
        if not hasattr(prior, attr):
            raise ParameterError(f"parameter 'prior' must be a prior (Uniform, Gaussian, SamplePrior, ...); "
                                 f"{prior!r} has no {attr!r}")


def check_importance(diagnostics: dict, lz, lz_err, lz_temp, err_temp) -> None:
    """Cross-check the importance estimate against the tempering one and note inefficiency.

    ``evidence_check`` is the z-score ``(lz_is - lz_temp) / sqrt(se_is^2 + se_temp^2)``; beyond 4 a
    note says the two disagree (e.g. the mixture missed a mode the tempering run saw, or the other
    way round).  An importance ESS below 10 % of the draws is noted too."""
    imp = diagnostics["importance"]
    if imp["ess"] < 0.1 * imp["n_draws"]:
        note = (f"importance stage inefficient: ESS {imp['ess']:.0f} of {imp['n_draws']} draws; the mixture "
                "fits the posterior poorly and the evidence error may be underestimated")
        diagnostics.setdefault("notes", []).append(note)
        diagnostics.setdefault("warnings", []).append(note)
    if lz_temp is not None and err_temp:
        z = (lz - lz_temp) / math.hypot(lz_err or 0.0, err_temp)
        diagnostics["evidence_check"] = float(z)
        if abs(z) > 4:
            note = (f"importance ({lz:.4f}) and tempering ({lz_temp:.4f}) evidence estimates differ by "
                    f"{abs(z):.1f} combined standard errors")
            diagnostics.setdefault("notes", []).append(note)
            diagnostics.setdefault("warnings", []).append(f"{note}: the evidence is not reliable")


def proposal_chol(cov: np.ndarray, scale: float) -> np.ndarray:
    """``scale`` times the Cholesky factor of the symmetrised ``cov``, with a growing ridge if needed."""
    d = cov.shape[0]
    c = 0.5 * (cov + cov.T)
    ridge = 1e-10 * max(float(np.max(np.diag(c))), 1e-300)
    for _ in range(20):
        try:
            return scale * np.linalg.cholesky(c + ridge * np.eye(d))
        except np.linalg.LinAlgError:
            ridge *= 100.0
    return scale * np.diag(np.sqrt(np.maximum(np.diag(c), 1e-300)))
