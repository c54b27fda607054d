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

__all__ = ["pbox_bands", "fraction_in_band", "BAND_KEYS"]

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
