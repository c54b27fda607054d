"""The identification's surrogate of the bifurcation diagram and the likelihood built on it.

:class:`LCOSurrogate` holds two multi-output Kriging models over the parameters (thesis §4.2.4):

* ``V_model`` predicts the speed ``V`` at each amplitude of a fixed grid (``V = f(h, theta)``,
  thesis §4.4), with its predictive (epistemic) standard deviation;
* ``mu_model`` predicts ``log mu_max`` (largest Floquet multiplier modulus, clipped to [-1, 1]) on
  the same grid; ``P(stable) = Phi(-mean / std)``.

:class:`LCOLikelihood` is the population log-likelihood of observations ``(V_i, a_i, stable_i)``::

    log L = sum_i [ -(V_i - V_hat(a_i))^2 / (2 sigma^2) - log(sigma sqrt(2 pi)) ]
            + w * sum_i log( eps + (1 - 2 eps) * P(observed stability at a_i) )

``V_hat(a_i)`` is the predicted grid interpolated linearly at the observed amplitude; the
stability term uses the ``mu_model``'s mean and std interpolated there.  ``eps``
(``stability_floor``) is the probability that a stability label is wrong, so a mislabelled point
costs at most ``-log(eps)``; ``w`` (``stability_weight``) scales the term (0 switches it off).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr

from ..errors import ParameterError
from ..surrogate import MultiOutputKriging, StabilitySurrogate

__all__ = ["LCOSurrogate", "LCOLikelihood", "interp_matrix", "ArclengthLCOSurrogate", "arclength_likelihood"]


def interp_matrix(grid, x) -> np.ndarray:
    """``(len(x), len(grid))`` matrix of linear interpolation weights (clamped at the ends)."""
    g = np.asarray(grid, dtype=float)
    x = np.clip(np.asarray(x, dtype=float), g[0], g[-1])
    W = np.zeros((x.size, g.size))
    j = np.clip(np.searchsorted(g, x, side="right") - 1, 0, g.size - 2)
    t = (x - g[j]) / (g[j + 1] - g[j])
    W[np.arange(x.size), j] = 1.0 - t
    W[np.arange(x.size), j + 1] = t
    return W


class LCOSurrogate:
    """Kriging surrogates of V and log mu_max on an amplitude grid (see the module docstring).

    Parameters
    ----------
    grid : (g,) amplitudes of the observed DoF (SI).
    lower, upper : (d,) the parameter box the models were trained on (inputs map to the unit box).
    v_cap : the censoring speed of branches that left the speed range (m/s).
    random_state : seed of the Kriging fits.
    """

    def __init__(self, grid, lower, upper, v_cap: float, random_state=0, nu: float = 2.5):
        self.grid = np.asarray(grid, dtype=float)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.v_cap = float(v_cap)
        self.random_state = random_state
        self.nu = nu
        self.V_model = None
        self.mu_model = None
        self.std_scale = 1.0

    def fit(self, X, V, logmu=None, V_model=None):
        """Fit on training inputs ``X`` (n, d), V features (n, g) and log mu features (n, g).

        ``V_model`` may be an already fitted V surrogate (the one Algorithm 1 converged with)."""
        b = np.vstack([self.lower, self.upper])
        if V_model is not None:
            self.V_model = V_model
        else:
            self.V_model = MultiOutputKriging(bounds=b, random_state=self.random_state, nu=self.nu).fit(X, V)
        if logmu is not None:
            ok = np.all(np.isfinite(logmu), axis=1)
            if ok.sum() >= 2:
                self.mu_model = StabilitySurrogate(bounds=b, random_state=self.random_state, nu=self.nu).fit(
                    X[ok], logmu[ok])
        return self

    def predict_V(self, theta, return_std: bool = True):
        """Mean (n, g) and, with ``return_std``, the std (n, g) of V on the grid (m/s).

        The std is the Kriging predictive std times :attr:`std_scale` (see :meth:`calibrate`)."""
        out = self.V_model.predict(np.atleast_2d(theta), return_std=return_std)
        if return_std:
            return out[0], out[1] * self.std_scale
        return out

    def calibrate(self, X_val, V_val) -> dict:
        """Scale the V std so that it matches the errors on comparison runs (never below 1).

        ``std_scale = max(1, sqrt(sum e^2 / sum s^2))`` over every finite validation entry, ``e`` the
        error of the mean and ``s`` the Kriging std.  Returns the raw and calibrated mean std and the
        validation RMS error."""
        m, s = self.V_model.predict(np.atleast_2d(X_val), return_std=True)
        ok = np.isfinite(V_val) & np.isfinite(m)
        e2 = float(np.sum((m[ok] - V_val[ok]) ** 2))
        s2 = float(np.sum(s[ok] ** 2))
        raw = float(np.mean(s[ok])) if ok.any() else float("nan")
        self.std_scale = max(1.0, math.sqrt(e2 / s2)) if s2 > 0 else 1.0
        rmse = math.sqrt(e2 / max(int(ok.sum()), 1))
        return {"raw_std": raw, "std": raw * self.std_scale, "std_scale": self.std_scale, "rmse": rmse}

    def predict_logmu(self, theta):
        """Mean and std of log mu_max on the grid, ``(n, g)`` each (None if no stability model)."""
        if self.mu_model is None:
            return None
        return self.mu_model.predict(np.atleast_2d(theta), return_std=True)

    def probability_stable(self, theta, amplitudes=None):
        """``P(mu_max < 1)`` on the grid (or at ``amplitudes``): ``(n, g)``; NaN without a model."""
        out = self.predict_logmu(theta)
        n = np.atleast_2d(theta).shape[0]
        if out is None:
            m = self.grid.size if amplitudes is None else np.size(amplitudes)
            return np.full((n, m), np.nan)
        mean, std = out
        if amplitudes is not None:
            W = interp_matrix(self.grid, amplitudes)
            mean, std = mean @ W.T, std @ W.T
        return _p_stable(mean, std)

    def at(self, amplitudes) -> np.ndarray:
        """Interpolation matrix from the grid to ``amplitudes``."""
        return interp_matrix(self.grid, amplitudes)


def _p_stable(mean, std):
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(std > 0, -mean / np.where(std > 0, std, 1.0), np.where(mean < 0, np.inf, -np.inf))
    return ndtr(z)


class LCOLikelihood:
    """Population log-likelihood ``(n, d) -> (n,)`` of LCO observations (see the module docstring).

    Parameters
    ----------
    surrogate : LCOSurrogate
    observations : Observations
    sigma : float
        Width parameter sigma_p (m/s), > 0.
    stability_weight : float
        Weight ``w`` of the stability term (>= 0; 0 leaves it out).
    stability_floor : float
        ``eps`` in (0, 0.5): probability that a stability label is wrong.
    """

    def __init__(self, surrogate: LCOSurrogate, observations, sigma: float, stability_weight: float = 1.0,
                 stability_floor: float = 0.05):
        sigma = float(sigma)
        if not (math.isfinite(sigma) and sigma > 0):
            raise ParameterError(f"parameter 'sigma' must be positive and finite, got {sigma!r}")
        if not (stability_weight >= 0):
            raise ParameterError(f"parameter 'stability_weight' must be >= 0, got {stability_weight!r}")
        if not (0 < stability_floor < 0.5):
            raise ParameterError(f"parameter 'stability_floor' must lie in (0, 0.5), got {stability_floor!r}")
        self.surrogate = surrogate
        self.obs = observations
        self.sigma = sigma
        self.w = float(stability_weight)
        self.eps = float(stability_floor)
        self.W = surrogate.at(observations.amplitude)
        self.V_obs = observations.V
        self.stable = observations.stable
        n = len(observations)
        self._const = -n * math.log(sigma * math.sqrt(2 * math.pi))

    def parts(self, theta):
        """``(speed term, stability term)`` per row, each ``(n,)``."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        Vg = self.surrogate.V_model.predict(theta)
        Vhat = Vg @ self.W.T
        r = (self.V_obs[None, :] - Vhat) / self.sigma
        speed = self._const - 0.5 * np.sum(r * r, axis=1)
        stab = np.zeros(theta.shape[0])
        if self.w > 0 and self.surrogate.mu_model is not None:
            mean, std = self.surrogate.mu_model.predict(theta, return_std=True)
            p = _p_stable(mean @ self.W.T, std @ self.W.T)
            p_obs = np.where(self.stable[None, :], p, 1.0 - p)
            stab = self.w * np.sum(np.log(self.eps + (1.0 - 2.0 * self.eps) * p_obs), axis=1)
        return speed, stab

    def pointwise(self, theta):
        """Log-likelihood per observation, ``(n, n_obs)`` (speed and stability terms; they sum to ``__call__``)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        Vhat = self.surrogate.V_model.predict(theta) @ self.W.T
        r = (self.V_obs[None, :] - Vhat) / self.sigma
        out = self._const / len(self.V_obs) - 0.5 * r * r
        if self.w > 0 and self.surrogate.mu_model is not None:
            mean, std = self.surrogate.mu_model.predict(theta, return_std=True)
            p = _p_stable(mean @ self.W.T, std @ self.W.T)
            p_obs = np.where(self.stable[None, :], p, 1.0 - p)
            out = out + self.w * np.log(self.eps + (1.0 - 2.0 * self.eps) * p_obs)
        return out

    def __call__(self, theta):
        speed, stab = self.parts(theta)
        out = speed + stab
        return np.where(np.isfinite(out), out, -np.inf)


class ArclengthLCOSurrogate:
    """The identification's surrogate of a complex branch on a normalised-arclength grid (issue #5).

    A thin layer over :class:`~flutterlab.surrogate.arclength.ArclengthSurrogate` (Kriging models of
    ``V``, the amplitude and ``log mu_max`` at ``n`` values of normalised arclength ``s``) that adds
    the calibration of the V and amplitude stds on the comparison runs (:meth:`calibrate`) and the
    interface of :class:`LCOSurrogate` that the scheme uses: :attr:`grid` is the arclength grid ``s``,
    :meth:`predict_V` gives V along ``s``.  :meth:`predict` returns the (calibrated)
    :class:`~flutterlab.surrogate.arclength.ArclengthPrediction`, the predictor of
    :class:`~flutterlab.surrogate.arclength.CurveLikelihood`.
    """

    features = "arclength"

    def __init__(self, n, lower, upper, v_cap: float, V_scale: float, amp_scale: float, random_state=0,
                 nu: float = 2.5):
        self.n = int(n)
        self.grid = np.linspace(0.0, 1.0, self.n)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.v_cap = float(v_cap)
        self.V_scale = float(V_scale)
        self.amp_scale = float(amp_scale)
        self.random_state = random_state
        self.nu = nu
        self.curves = None
        self.std_scale = 1.0
        self.amp_std_scale = 1.0

    def fit(self, X, V, amp, mu_max, V_model=None):
        """Fit on training inputs ``X`` (n, d) and arclength features ``(n, g)`` (rows with a NaN left out).

        ``V_model`` may be the V Kriging model Algorithm 1 converged with (same features)."""
        from ..surrogate.arclength import ArclengthSurrogate

        X = np.asarray(X, dtype=float)
        V, amp, mu_max = (np.asarray(a, dtype=float) for a in (V, amp, mu_max))
        ok = np.all(np.isfinite(V), axis=1) & np.all(np.isfinite(amp), axis=1) & np.all(np.isfinite(mu_max), axis=1)
        if ok.sum() < 2:
            raise ParameterError(f"only {int(ok.sum())} training runs have finite arclength features")
        self.curves = ArclengthSurrogate(self.n, V_scale=self.V_scale, amp_scale=self.amp_scale,
                                         bounds=np.vstack([self.lower, self.upper]),
                                         kriging={"random_state": self.random_state, "nu": self.nu})
        self.curves.fit_features(X[ok], V[ok], amp[ok], mu_max[ok], _scales=(self.V_scale, self.amp_scale))
        if V_model is not None:
            self.curves.models_["V"] = V_model
        return self

    def predict(self, theta):
        """Calibrated :class:`~flutterlab.surrogate.arclength.ArclengthPrediction` at ``theta`` (q, d)."""
        from ..surrogate.arclength import ArclengthPrediction

        pr = self.curves.predict(np.atleast_2d(np.asarray(theta, dtype=float)))
        return ArclengthPrediction(pr.s, pr.V, pr.amp, pr.mu_max, pr.V_std * self.std_scale,
                                   pr.amp_std * self.amp_std_scale, pr.mu_std, pr.p_stable)

    def predict_V(self, theta, return_std: bool = True):
        """Mean (q, g) and, with ``return_std``, the calibrated std of V along ``s`` (m/s)."""
        out = self.curves.models_["V"].predict(np.atleast_2d(theta), return_std=return_std)
        if return_std:
            return out[0], out[1] * self.std_scale
        return out

    def calibrate(self, X_val, V_val, amp_val=None) -> dict:
        """Scale the V (and amplitude) stds to the errors on comparison runs (never below 1), as
        :meth:`LCOSurrogate.calibrate`."""
        pr = self.curves.predict(np.atleast_2d(X_val))
        out = {}
        for key, m, s, y in (("V", pr.V, pr.V_std, V_val), ("amp", pr.amp, pr.amp_std, amp_val)):
            if y is None:
                continue
            y = np.asarray(y, dtype=float)
            ok = np.isfinite(y) & np.isfinite(m)
            e2 = float(np.sum((m[ok] - y[ok]) ** 2))
            s2 = float(np.sum(s[ok] ** 2))
            scale = max(1.0, math.sqrt(e2 / s2)) if s2 > 0 else 1.0
            out[key] = (float(np.mean(s[ok])) if ok.any() else float("nan"), scale,
                        math.sqrt(e2 / max(int(ok.sum()), 1)))
        raw, self.std_scale, rmse = out["V"]
        if "amp" in out:
            self.amp_std_scale = out["amp"][1]
        return {"raw_std": raw, "std": raw * self.std_scale, "std_scale": self.std_scale, "rmse": rmse,
                "amp_std_scale": self.amp_std_scale}

    def probability_stable(self, theta, amplitudes=None):
        """``P(mu_max < 1)`` along ``s``: ``(q, g)`` (``amplitudes`` is not supported here)."""
        if amplitudes is not None:
            raise ParameterError("an arclength surrogate gives P(stable) along the arclength, not at amplitudes")
        return self.curves.predict(np.atleast_2d(theta)).p_stable


def arclength_likelihood(surrogate: ArclengthLCOSurrogate, observations, sigma_V: float, sigma_amp,
                         stability_weight: float = 1.0, stability_floor: float = 0.05,
                         include_predictive_std: bool = True, n_fine: int | None = 200):
    """:class:`~flutterlab.surrogate.arclength.CurveLikelihood` of ``observations`` against the curve of
    ``surrogate``: V width ``sigma_V`` (m/s), amplitude width ``sigma_amp`` (scalar or per observation),
    stability labels with error probability ``stability_floor`` (left out when ``stability_weight`` is
    0), the surrogate's own stds added with ``include_predictive_std``."""
    from ..surrogate.arclength import CurveLikelihood

    sigma_V = float(sigma_V)
    if not (math.isfinite(sigma_V) and sigma_V > 0):
        raise ParameterError(f"parameter 'sigma' must be positive and finite, got {sigma_V!r}")
    if not (0 < stability_floor < 0.5):
        raise ParameterError(f"parameter 'stability_floor' must lie in (0, 0.5), got {stability_floor!r}")
    stable = observations.stable if stability_weight > 0 else None
    return CurveLikelihood(surrogate.predict, observations.V, observations.amplitude, stable, sigma_V=sigma_V,
                           sigma_amp=sigma_amp, label_error=float(stability_floor), n_fine=n_fine,
                           include_predictive_std=include_predictive_std)
