"""ArviZ ``InferenceData`` of an identification (``posterior.nc``; issue #14).

:func:`inference_groups` builds the groups (:func:`to_inference_data` wraps them in an ``arviz.InferenceData``)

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
Vehtari et al. 2021).  The file is written with xarray and h5netcdf (arviz's own dependencies) in
ArviZ's layout, so that writing it does not import arviz; :func:`to_inference_data` imports arviz.
"""

from __future__ import annotations

import json
from datetime import datetime, timezone

import numpy as np


__all__ = ["inference_groups", "to_inference_data", "write_netcdf"]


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


def inference_groups(result, n_draws: int = 2000, n_prior: int = 2000, seed: int = 0):
    """The groups of ``posterior.nc`` as ``xarray.Dataset`` objects in ArviZ's layout, and the file's attributes.

    Returns ``(groups, attrs)``: ``groups`` maps ``posterior``, ``log_likelihood`` (when the likelihood
    has a pointwise form), ``prior`` and ``observed_data`` to datasets with ArviZ's dims and coordinates
    (``chain``, ``draw``; ``observation`` for the observations); see the module docstring.  Built with
    xarray only, so writing the file does not import arviz (2.5 s of an identification's process)."""
    import xarray as xr

    from .. import __version__

    rec = result.last
    post = result.posterior
    if post is None or rec is None:
        raise ValueError("the identification has no finished iteration")
    gen = np.random.default_rng(seed)
    names = list(result.names)
    ch = _posterior_chains(post, n_draws, gen)
    attrs = {"method": result.method, "sampler": result.sampler, "model": result.model, "dof": result.dof,
             "sigma_p": float(result.sigma), "status": result.summary()["status"], "flutterlab_version": __version__,
             "symmetries": json.dumps(result.symmetries), "inference_library": "flutterlab",
             "posterior_draws": "mcmc chains" if ch.shape[0] > 1 or post.method == "mcmc" else
             "equal-weight resampled draws (one chain)"}
    created = {"created_at": datetime.now(timezone.utc).isoformat()}

    def sampled(arrays, n_chain, n_draw, extra=None, group_attrs=None):
        coords = {"chain": np.arange(n_chain), "draw": np.arange(n_draw)}
        coords.update(extra or {})
        data = {nm: ((("chain", "draw") + tuple(extra or ())), a) for nm, a in arrays.items()}
        return xr.Dataset(data, coords=coords, attrs={**created, **(group_attrs or {})})

    groups = {"posterior": sampled({nm: ch[:, :, j] for j, nm in enumerate(names)}, ch.shape[0], ch.shape[1],
                                   group_attrs=attrs)}
    obs = result.observations
    observed = None
    if obs is not None:
        n_obs = len(obs)
        ll = _pointwise(rec, obs, ch.reshape(-1, ch.shape[2]), result.settings)
        if ll is not None and ll.shape[1] == n_obs:
            groups["log_likelihood"] = sampled({"V": ll.reshape(ch.shape[0], ch.shape[1], n_obs)}, ch.shape[0],
                                               ch.shape[1], extra={"observation": np.arange(n_obs)})
        observed = xr.Dataset({"V": ("observation", np.asarray(obs.V, dtype=float)),
                               "amplitude": ("observation", np.asarray(obs.amplitude, dtype=float)),
                               "stable": ("observation", np.asarray(obs.stable, dtype=int))},
                              coords={"observation": np.arange(n_obs)}, attrs={**created, **attrs})
    lo, hi = np.asarray(result.prior_lower, dtype=float), np.asarray(result.prior_upper, dtype=float)
    pr = lo + (hi - lo) * gen.random((int(n_prior), len(names)))
    groups["prior"] = sampled({nm: pr[None, :, j] for j, nm in enumerate(names)}, 1, pr.shape[0])
    if observed is not None:
        groups["observed_data"] = observed
    return groups, attrs


def to_inference_data(result, n_draws: int = 2000, n_prior: int = 2000, seed: int = 0):
    """``arviz.InferenceData`` of an :class:`~flutterlab.identify.IdentificationResult` (see module docstring)."""
    import arviz as az

    groups, attrs = inference_groups(result, n_draws=n_draws, n_prior=n_prior, seed=seed)
    return az.InferenceData(attrs=attrs, **groups)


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
    """Write the groups of :func:`inference_groups` to ``path`` (netCDF4/HDF5 by h5netcdf, zlib-compressed),
    the file ``arviz.from_netcdf`` reads; keyword arguments go to :func:`inference_groups`."""
    import xarray as xr

    groups, attrs = inference_groups(result, **kw)
    path = str(path)
    xr.Dataset(attrs=attrs).to_netcdf(path, mode="w", engine="h5netcdf")
    for name, data in groups.items():
        enc = {v: {"zlib": True} for v in data.variables if data[v].dtype.kind in "biuf"}
        data.to_netcdf(path, mode="a", group=name, engine="h5netcdf", encoding=enc)
