"""The feature modes of an identification: how a run becomes features, and what is fitted,
compared with the data and banded on them (thesis §4.4 and §6.4; issue #5).

- :class:`AmplitudeGrid`: V (and log mu_max) on a fixed amplitude grid (``V = f(h, theta)``),
  surrogate :class:`~flutterlab.identify.model.LCOSurrogate`, likelihood
  :class:`~flutterlab.identify.model.LCOLikelihood`, bands :func:`~flutterlab.identify.pbox.pbox_bands`.
- :class:`Arclength`: V, amplitude and mu_max at ``n`` values of normalised arclength (branches on
  which V is not a function of the amplitude), surrogate
  :class:`~flutterlab.identify.model.ArclengthLCOSurrogate`, likelihood
  :class:`~flutterlab.identify.model.CurveLikelihood` (amplitude width ``sigma_amp`` scaled with
  ``sigma_p^n / sigma_p``), bands :func:`~flutterlab.identify.pbox.arclength_bands`.

Both modes read the same pooled run (:class:`~flutterlab.identify.pool.RunPool` keeps both feature
sets of every run), so ``features="auto"`` can choose after the first batch.
"""

from __future__ import annotations

import numpy as np

from .model import ArclengthLCOSurrogate, LCOLikelihood, LCOSurrogate, arclength_likelihood
from .pbox import arclength_bands, arclength_fraction_in_band, fraction_in_band, pbox_bands

__all__ = ["FeatureMode", "AmplitudeGrid", "Arclength"]


class FeatureMode:
    """Interface of a feature mode (see the module docstring)."""

    #: "amplitude" or "arclength" (records' ``settings["features"]``)
    name: str = ""
    #: outputs of the V surrogate (grid size)
    n_features: int = 0
    #: feature arrays per run ((V, logmu) or (V, amp, mu_max))
    n_arrays: int = 2

    def select(self, entry) -> tuple:
        """This mode's feature arrays of a pooled run ``(theta, amplitude_features, arclength_features)``."""
        raise NotImplementedError

    def missing(self) -> tuple:
        """NaN feature arrays (a run not in the pool)."""
        return tuple(np.full(self.n_features, np.nan) for _ in range(self.n_arrays))

    def fit(self, tres, feat, lo, hi, v_max, random_state, nu, calibrate):
        """The surrogate of this mode on the training runs of Algorithm 1 (``tres``; ``feat(theta)`` the
        run's feature arrays) and its calibration dict on the comparison runs."""
        raise NotImplementedError

    @staticmethod
    def _uncalibrated(tres) -> dict:
        return {"raw_std": float(np.nanmean(tres.mean_std)), "std_scale": 1.0, "rmse": float("nan")}

    def likelihood(self, surrogate, observations, sigma_n, sigma_l, sigma_p, settings, add_std):
        """The log-likelihood at width parameter ``sigma_n`` (``sigma_l`` with the surrogate std added)."""
        raise NotImplementedError

    def bands(self, surrogate, draws, pbox_width):
        raise NotImplementedError

    #: ``fraction(bands, observations, kind) -> (fraction, inside per observation)`` of the mode's bands
    fraction_in_band = None

    def in_band(self, bands, observations):
        """``(fraction in the polymorphic band, inside per observation, fraction in the aleatory band)``."""
        frac, inside = self.fraction_in_band(bands, observations, "polymorphic")
        frac_a, _ = self.fraction_in_band(bands, observations, "aleatory")
        return frac, inside, frac_a

    def record_settings(self, sigma_p) -> dict:
        """Extra entries of a record's ``settings``."""
        return {}


class AmplitudeGrid(FeatureMode):
    """V on a fixed amplitude grid ``grid`` (observed units)."""

    name = "amplitude"

    def __init__(self, grid):
        self.grid = np.asarray(grid, dtype=float)
        self.n_features = int(self.grid.size)

    def select(self, entry):
        return entry[1]

    def fit(self, tres, feat, lo, hi, v_max, random_state, nu, calibrate):
        Mt = np.array([feat(x)[1] for x in tres.X_train])
        surr = LCOSurrogate(self.grid, lo, hi, v_max, random_state=random_state,
                            nu=nu).fit(tres.X_train, tres.Y_train, Mt, V_model=tres.surrogate)
        cal = surr.calibrate(tres.X_val, tres.Y_val) if calibrate else self._uncalibrated(tres)
        return surr, cal

    def likelihood(self, surrogate, observations, sigma_n, sigma_l, sigma_p, settings, add_std):
        return LCOLikelihood(surrogate, observations, sigma_l, settings.stability_weight, settings.stability_floor)

    fraction_in_band = staticmethod(fraction_in_band)

    def bands(self, surrogate, draws, pbox_width):
        return pbox_bands(surrogate, draws, pbox_width=pbox_width)


class Arclength(FeatureMode):
    """V, amplitude and mu_max at ``n`` values of normalised arclength; ``arc`` the metric and cut of
    every run (``n, V_scale, amp_scale, v_range, amp_max``); ``sigma_amp`` the amplitude width at
    sigma_p (None: 5 % of each observed amplitude)."""

    name = "arclength"
    n_arrays = 3

    def __init__(self, arc: dict, observations, sigma_amp=None):
        self.arc = dict(arc)
        self.n_features = int(self.arc["n"])
        self.sigma_amp0 = (0.05 * observations.amplitude if sigma_amp is None
                           else np.full(len(observations), float(sigma_amp)))

    def select(self, entry):
        return entry[2]

    def fit(self, tres, feat, lo, hi, v_max, random_state, nu, calibrate):
        F = [feat(x) for x in tres.X_train]
        At = np.array([f[1] for f in F])
        Mt = np.array([f[2] for f in F])
        a = self.arc
        surr = ArclengthLCOSurrogate(a["n"], lo, hi, v_max, a["V_scale"], a["amp_scale"], random_state=random_state,
                                     nu=nu).fit(tres.X_train, tres.Y_train, At, Mt, V_model=tres.surrogate)
        Av = np.array([feat(x)[1] for x in tres.X_val])
        cal = surr.calibrate(tres.X_val, tres.Y_val, Av) if calibrate else self._uncalibrated(tres)
        return surr, cal

    def likelihood(self, surrogate, observations, sigma_n, sigma_l, sigma_p, settings, add_std):
        # the curve distance adds the surrogate's own std at each curve point (add_std), so the V width
        # passed is sigma_p^n; sigma_likelihood records the mean total width
        return arclength_likelihood(surrogate, observations, sigma_n, self.sigma_amp0 * (sigma_n / sigma_p),
                                    settings.stability_weight, settings.stability_floor,
                                    include_predictive_std=add_std)

    fraction_in_band = staticmethod(arclength_fraction_in_band)

    def bands(self, surrogate, draws, pbox_width):
        return arclength_bands(surrogate, draws, pbox_width=pbox_width)

    def record_settings(self, sigma_p):
        # arclength likelihood: amplitude width per m/s of V width (sigma_sensitivity)
        return {"sigma_amp_per_sigma": (self.sigma_amp0 / sigma_p).tolist()}
