"""Probabilistic bifurcation diagrams with polymorphic (p-box) bands (thesis §5.2.3, Eqs 5.5-5.6).

Posterior draws ``theta_k`` (k = 1..M) run through the surrogate give, at every grid amplitude, a
mean speed ``y_k`` and the surrogate's epistemic std ``sigma_k``:

* the **aleatory** 95 % band is the 2.5 / 97.5 percentiles of ``y_k`` (parameter scatter only);
* the **polymorphic** 95 % band is the 2.5 percentile of ``y_k - c sigma_k`` (the lower CDF
  boundary of Eq 5.6) and the 97.5 percentile of ``y_k + c sigma_k`` (the upper boundary), with
  ``c = pbox_width`` (1 by default: Eq 5.6 as written);
* the **mean** is the mean of ``y_k`` (the polymorphic mean);
* the **stability probability** is the mean over draws of ``P(mu_max < 1)`` from the stability
  surrogate (its own epistemic std included; with a sharp model it is the fraction of draws that
  predict a stable LCO, the thesis' "likelihood of stability").

:func:`fraction_in_band` counts the observations whose speed lies inside the polymorphic band at
their amplitude.
"""

from __future__ import annotations

import numpy as np

from .model import interp_matrix

__all__ = ["pbox_bands", "fraction_in_band", "BAND_KEYS", "arclength_bands", "arclength_fraction_in_band",
           "ARCLENGTH_BAND_KEYS"]

BAND_KEYS = ("amplitude", "mean", "aleatory_lo", "aleatory_hi", "polymorphic_lo", "polymorphic_hi",
             "stability_probability")


def pbox_bands(surrogate, theta, level: float = 0.95, pbox_width: float = 1.0) -> dict:
    """Bands of the probabilistic bifurcation diagram from draws ``theta`` (M, d); see module doc."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    y, s = surrogate.predict_V(theta, return_std=True)
    a = 0.5 * (1.0 - level)
    q = [100 * a, 100 * (1 - a)]
    al_lo, al_hi = np.percentile(y, q, axis=0)
    pl = np.percentile(y - pbox_width * s, q[0], axis=0)
    pu = np.percentile(y + pbox_width * s, q[1], axis=0)
    ps = surrogate.probability_stable(theta)
    with np.errstate(invalid="ignore"):
        pstab = np.nanmean(ps, axis=0) if np.isfinite(ps).any() else np.full(surrogate.grid.size, np.nan)
    return {
        "amplitude": surrogate.grid.copy(),
        "mean": y.mean(axis=0),
        "aleatory_lo": al_lo,
        "aleatory_hi": al_hi,
        "polymorphic_lo": pl,
        "polymorphic_hi": pu,
        "stability_probability": pstab,
    }


def fraction_in_band(bands: dict, observations, kind: str = "polymorphic") -> tuple[float, np.ndarray]:
    """``(fraction, inside)``: observations whose V lies in the ``kind`` band at their amplitude."""
    W = interp_matrix(bands["amplitude"], observations.amplitude)
    lo = W @ np.asarray(bands[f"{kind}_lo"])
    hi = W @ np.asarray(bands[f"{kind}_hi"])
    inside = (observations.V >= lo) & (observations.V <= hi)
    return float(inside.mean()), inside


#: keys of the bands of an arclength identification (arrays (g,) along the normalised arclength)
ARCLENGTH_BAND_KEYS = ("s", "V_mean", "amp_mean", "V_aleatory_lo", "V_aleatory_hi", "amp_aleatory_lo",
                       "amp_aleatory_hi", "V_polymorphic_lo", "V_polymorphic_hi", "amp_polymorphic_lo",
                       "amp_polymorphic_hi", "ellipse_V", "ellipse_amp", "ellipse_V_half", "ellipse_amp_half",
                       "stability_probability")


def arclength_bands(surrogate, theta, level: float = 0.95, pbox_width: float = 1.0) -> dict:
    """Bands of a branch predicted on the normalised arclength ``s`` from posterior draws ``theta`` (M, d).

    At every grid ``s`` (key ``s``): ``V_mean``, ``amp_mean`` the mean predicted curve over the draws;
    ``V_aleatory_lo/hi``, ``amp_aleatory_lo/hi`` the 2.5 / 97.5 percentiles of the predicted means;
    ``V_polymorphic_lo/hi``, ``amp_polymorphic_lo/hi`` the p-box bounds (2.5 percentile of
    ``y - c sigma``, 97.5 percentile of ``y + c sigma``, ``c = pbox_width``, as :func:`pbox_bands`);
    ``ellipse_V``, ``ellipse_amp``, ``ellipse_V_half``, ``ellipse_amp_half`` the centre and semi-axes
    of the polymorphic envelope ellipse enclosing that p-box (thesis §6.4, cf.
    :meth:`~flutterlab.surrogate.arclength.ArclengthSurrogate.envelope`); ``stability_probability``
    the mean of ``P(mu_max < 1)`` over the draws.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    pr = surrogate.predict(theta)
    a = 0.5 * (1.0 - level)
    q = [100 * a, 100 * (1 - a)]
    out = {"s": pr.s.copy(), "V_mean": pr.V.mean(axis=0), "amp_mean": pr.amp.mean(axis=0)}
    for key, y, sd in (("V", pr.V, pr.V_std), ("amp", pr.amp, pr.amp_std)):
        lo, hi = np.percentile(y, q, axis=0)
        out[f"{key}_aleatory_lo"], out[f"{key}_aleatory_hi"] = lo, hi
        out[f"{key}_polymorphic_lo"] = np.percentile(y - pbox_width * sd, q[0], axis=0)
        out[f"{key}_polymorphic_hi"] = np.percentile(y + pbox_width * sd, q[1], axis=0)
    for key in ("V", "amp"):
        lo, hi = out[f"{key}_polymorphic_lo"], out[f"{key}_polymorphic_hi"]
        out[f"ellipse_{key}"] = 0.5 * (lo + hi)
        out[f"ellipse_{key}_half"] = 0.5 * (hi - lo)
    with np.errstate(invalid="ignore"):
        out["stability_probability"] = np.nanmean(pr.p_stable, axis=0)
    return {k: out[k] for k in ARCLENGTH_BAND_KEYS}


def arclength_fraction_in_band(bands: dict, observations, kind: str = "polymorphic", n_fine: int = 400):
    """``(fraction, inside)``: observations inside the union of the ``kind`` ellipses along the curve
    (centres and semi-axes interpolated linearly to ``n_fine`` values of s; ``kind="aleatory"`` uses
    the ellipses of the aleatory percentiles)."""
    s = np.asarray(bands["s"], dtype=float)
    t = np.linspace(0.0, 1.0, int(n_fine))
    res = {}
    for key in ("V", "amp"):
        lo = np.interp(t, s, np.asarray(bands[f"{key}_{kind}_lo"], dtype=float))
        hi = np.interp(t, s, np.asarray(bands[f"{key}_{kind}_hi"], dtype=float))
        res[key] = (0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 1e-300))
    (cV, hV), (cA, hA) = res["V"], res["amp"]
    dv = (observations.V[:, None] - cV[None, :]) / hV[None, :]
    da = (observations.amplitude[:, None] - cA[None, :]) / hA[None, :]
    inside = np.any(dv * dv + da * da <= 1.0, axis=1)
    return float(inside.mean()), inside
