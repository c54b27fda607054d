"""ArviZ ``InferenceData`` of an identification (``posterior.nc``; issue #14).

:func:`to_inference_data` builds the groups

* ``posterior``: the parameters with dims ``(chain, draw)``: the chains of an MCMC run (and their
  mirror images as further chains when a sign symmetry was mirrored with a symmetric prior); for
  TMCMC / SMC (weighted or population samples) ``n_draws`` equal-weight draws (systematic
  resampling) as one chain;
* ``log_likelihood``: the pointwise log-likelihood ``V`` (chain, draw, observation) of each draw
  under the final likelihood (speed and stability terms of every observation; for likelihoods
  without a pointwise form, the total as one column);
* ``prior``: draws of the (uniform box) prior;
* ``observed_data``: ``V`` (m/s), ``amplitude`` (observed unit), ``stable``;
* attributes: method, sampler, model, dof, sigma, status, flutterlab version, symmetries (JSON).

:func:`ess` and :func:`rhat` take ESS and R-hat from ArviZ (rank-normalised bulk ESS and R-hat,
Vehtari et al. 2021).  arviz is imported by this module and by :mod:`flutterlab.inference.arviz_io` only.
"""

from __future__ import annotations

import json

import numpy as np


__all__ = ["to_inference_data", "write_netcdf"]


def _posterior_chains(post, n_draws, rng):
    """(n_chains, n_draw, d) array of the posterior."""
    diag = post.diagnostics or {}
    layout = diag.get("chain_layout")
    m = int(diag.get("n_chains") or 0)
    if post.method == "mcmc" and layout and m > 0 and post.weights is None and len(post) % m == 0:
        x = post.samples
        k = x.shape[0] // m
        ch = x.reshape(m, k, -1) if layout == "chain-major" else x.reshape(k, m, -1).transpose(1, 0, 2)
        return ch
    if post.method == "mcmc" and "mirrored" in diag and post.weights is not None:
        w = post.weights
        if np.allclose(w, w[0]) and m > 0 and len(post) % (2 * m) == 0:  # chains + mirror chains
            x = post.samples
            half = x.shape[0] // 2
            parts = []
            for blk in (x[:half], x[half:]):
                k = blk.shape[0] // m
                lay = diag.get("chain_layout", "chain-major")
                parts.append(blk.reshape(m, k, -1) if lay == "chain-major" else blk.reshape(k, m, -1).transpose(1, 0, 2))
            return np.concatenate(parts, axis=0)
    return post.resample(int(n_draws), rng)[None, :, :]


def to_inference_data(result, n_draws: int = 2000, n_prior: int = 2000, seed: int = 0):
    """``arviz.InferenceData`` of an :class:`~flutterlab.identify.IdentificationResult` (see module docstring)."""
    import arviz as az

    from .. import __version__

    rec = result.last
    post = result.posterior
    if post is None or rec is None:
        raise ValueError("the identification has no finished iteration")
    gen = np.random.default_rng(seed)
    names = list(result.names)
    ch = _posterior_chains(post, n_draws, gen)
    posterior = {nm: ch[:, :, j] for j, nm in enumerate(names)}
    obs = result.observations
    groups = {"posterior": posterior}
    coords = {}
    if obs is not None:
        n_obs = len(obs)
        coords["observation"] = np.arange(n_obs)
        groups["observed_data"] = {"V": np.asarray(obs.V, dtype=float), "amplitude": np.asarray(obs.amplitude, dtype=float),
                                   "stable": np.asarray(obs.stable, dtype=int)}
        ll = _pointwise(rec, obs, ch.reshape(-1, ch.shape[2]), result.settings)
        if ll is not None and ll.shape[1] == n_obs:
            groups["log_likelihood"] = {"V": ll.reshape(ch.shape[0], ch.shape[1], n_obs)}
    lo, hi = np.asarray(result.prior_lower, dtype=float), np.asarray(result.prior_upper, dtype=float)
    pr = lo + (hi - lo) * gen.random((int(n_prior), len(names)))
    groups["prior"] = {nm: pr[None, :, j] for j, nm in enumerate(names)}
    attrs = {"method": result.method, "sampler": result.sampler, "model": result.model, "dof": result.dof,
             "sigma_p": float(result.sigma), "status": result.summary()["status"], "flutterlab_version": __version__,
             "symmetries": json.dumps(result.symmetries), "inference_library": "flutterlab",
             "posterior_draws": "mcmc chains" if ch.shape[0] > 1 or post.method == "mcmc" else
             "equal-weight resampled draws (one chain)"}
    idata = az.from_dict(posterior=groups["posterior"], log_likelihood=groups.get("log_likelihood"),
                         prior=groups["prior"], observed_data=groups.get("observed_data"), coords=coords,
                         dims={"V": ["observation"], "amplitude": ["observation"], "stable": ["observation"]},
                         attrs=attrs)
    idata.posterior.attrs.update(attrs)  # also on the group (az.from_netcdf keeps group attributes)
    return idata


def _pointwise(rec, obs, theta, settings):
    """(n, n_obs) pointwise log-likelihood of the amplitude-feature likelihood, (n, 1) total otherwise."""
    from .model import LCOLikelihood

    surr = rec.surrogate
    if surr is None:
        return None
    if getattr(surr, "features", "amplitude") == "arclength":
        return None
    try:
        ll = LCOLikelihood(surr, obs, rec.sigma_likelihood, float(settings.get("stability_weight", 1.0)),
                           float(settings.get("stability_floor", 0.05)))
        return ll.pointwise(theta)
    except Exception:  # noqa: BLE001 - the posterior file is still written without it
        return None


def write_netcdf(result, path, **kw) -> None:
    """Write :func:`to_inference_data` of ``result`` to ``path`` (netCDF4)."""
    to_inference_data(result, **kw).to_netcdf(str(path))
