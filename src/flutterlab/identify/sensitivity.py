"""Sensitivity of the posterior to the width parameter (thesis §5.5, Figs 5.18-5.19).

:func:`sigma_sensitivity` re-runs the Bayesian updating of one iteration -- its surrogate, its prior
box, its observations -- for a list of width parameters ``sigma_p`` and returns the posterior mean and
95 % interval of every parameter against ``sigma_p``.  No HBM run is made.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..inference import Uniform
from .model import ArclengthLCOSurrogate, LCOLikelihood, LCOSurrogate, arclength_likelihood

__all__ = ["SigmaSensitivity", "sigma_sensitivity"]


@dataclass
class SigmaSensitivity:
    """Posterior summaries against sigma_p: ``sigmas`` (k,), ``mean``/``lower``/``upper``/``std`` (k, d)."""

    names: tuple
    sigmas: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    level: float
    prior_lower: np.ndarray
    prior_upper: np.ndarray

    def width_fraction(self) -> np.ndarray:
        """Interval width relative to the prior box width, (k, d) (1 - the thesis' "reduction")."""
        return (self.upper - self.lower) / (self.prior_upper - self.prior_lower)

    def to_rows(self) -> list[dict]:
        rows = []
        for i, s in enumerate(self.sigmas):
            r = {"sigma_p": float(s)}
            for j, nm in enumerate(self.names):
                r[f"{nm}_mean"] = float(self.mean[i, j])
                r[f"{nm}_std"] = float(self.std[i, j])
                r[f"{nm}_lower"] = float(self.lower[i, j])
                r[f"{nm}_upper"] = float(self.upper[i, j])
            rows.append(r)
        return rows

    def to_csv(self, path) -> None:
        rows = self.to_rows()
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


def sigma_sensitivity(source, sigmas, observations=None, prior=None, sampler: str = "tmcmc", n_samples: int = 500,
                      seed: int = 0, level: float = 0.95, stability_weight: float = 1.0,
                      stability_floor: float = 0.05, names=None, amp_per_sigma=None,
                      **sampler_options) -> SigmaSensitivity:
    """Posterior intervals of every parameter against the width parameter.

    Parameters
    ----------
    source : IterationRecord or LCOSurrogate
        An iteration record (its surrogate, prior box and observations are used) or a surrogate (then
        ``observations`` and ``prior`` are needed).
    sigmas : sequence of float
        Width parameters (m/s), each > 0.
    observations : Observations, optional
    prior : (lower, upper) or Uniform, optional
        Default: the record's box (or the surrogate's training box).
    sampler : "tmcmc" | "mcmc" | "smc"
    n_samples, seed, level
        Sampler population, seed (one stream per sigma) and interval level.
    amp_per_sigma : float or (k_obs,) array, optional
        Arclength surrogates (the curve-distance likelihood of thesis §6.4): the amplitude width of
        each observation per m/s of V width, so that a V width ``s`` goes with amplitude widths
        ``amp_per_sigma * s`` (the identification's own rule).  Default: from the record
        (``settings["sigma_amp_per_sigma"]``).
    """
    from ..inference.registry import get_sampler

    arcl = isinstance(source, ArclengthLCOSurrogate) or isinstance(getattr(source, "surrogate", None),
                                                                     ArclengthLCOSurrogate)
    if arcl and amp_per_sigma is None:
        amp_per_sigma = getattr(source, "settings", {}).get("sigma_amp_per_sigma")
        if amp_per_sigma is None:
            raise ParameterError("an arclength surrogate needs the amplitude width: pass amp_per_sigma "
                                 "(amplitude width per m/s of V width)")
    if isinstance(source, (LCOSurrogate, ArclengthLCOSurrogate)):
        surr = source
        lo, hi = surr.lower, surr.upper
        obs = observations
        nm = tuple(names) if names is not None else tuple(f"theta{i}" for i in range(lo.size))
    else:
        surr = getattr(source, "surrogate", None)
        if surr is None:
            raise ParameterError("the record holds no surrogate (records loaded from files do not); pass the surrogate")
        lo, hi = source.prior_lower, source.prior_upper
        obs = observations if observations is not None else source.observations
        nm = tuple(source.names)
    if obs is None:
        raise ParameterError("sigma_sensitivity needs the observations")
    if prior is not None:
        if isinstance(prior, Uniform):
            lo, hi = prior.lower, prior.upper
        else:
            lo, hi = np.asarray(prior[0], dtype=float), np.asarray(prior[1], dtype=float)
    sample = get_sampler(sampler).fn  # a registered name, a Sampler or a callable
    sig = np.atleast_1d(np.asarray(sigmas, dtype=float))
    if sig.size == 0 or not np.all(np.isfinite(sig) & (sig > 0)):
        raise ParameterError(f"parameter 'sigmas' must be positive numbers, got {sigmas!r}")
    pr = Uniform(lo, hi, nm)
    k, d = sig.size, lo.size
    mean, std, low, up = (np.empty((k, d)) for _ in range(4))
    if arcl:
        ratio = np.broadcast_to(np.asarray(amp_per_sigma, dtype=float), (len(obs),))
        if not np.all(np.isfinite(ratio) & (ratio > 0)):
            raise ParameterError(f"parameter 'amp_per_sigma' must be positive, got {amp_per_sigma!r}")
    for i, s in enumerate(sig):
        if arcl:
            ll = arclength_likelihood(surr, obs, float(s), ratio * float(s), stability_weight, stability_floor)
        else:
            ll = LCOLikelihood(surr, obs, float(s), stability_weight, stability_floor)
        post = sample(ll, pr, n_samples=int(n_samples), rng=np.random.default_rng([int(seed), i]), **sampler_options)
        mean[i], std[i] = post.mean(), post.std()
        low[i], up[i] = post.interval(level)
    return SigmaSensitivity(nm, sig, mean, std, low, up, float(level), np.asarray(lo, float), np.asarray(hi, float))
