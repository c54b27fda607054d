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

:class:`CurveLikelihood` compares observations with a predicted *curve* (arclength features, thesis
§6.4) through the normalised distance to the nearest curve point of matching stability, so it
works where V is not a function of the amplitude; :func:`arclength_likelihood` builds it from an
:class:`ArclengthLCOSurrogate`.  :class:`Tempered` is ``beta log L`` of either likelihood.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp, ndtr


from ..errors import ParameterError, ShapeError
from ..surrogate import MultiOutputKriging, StabilitySurrogate
from ..surrogate.arclength import ArclengthPrediction, ArclengthSurrogate

__all__ = ["LCOSurrogate", "LCOLikelihood", "interp_matrix", "ArclengthLCOSurrogate", "CurveLikelihood",
           "arclength_likelihood", "Tempered"]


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
            stab = self.w * np.sum(_log_label(self.eps, p_obs), axis=1)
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
            out = out + self.w * _log_label(self.eps, p_obs)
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
    :class:`CurveLikelihood`.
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
    """:class:`CurveLikelihood` of ``observations`` against the curve of
    ``surrogate``: V width ``sigma_V`` (m/s), amplitude width ``sigma_amp`` (scalar or per observation),
    stability labels with error probability ``stability_floor`` (left out when ``stability_weight`` is
    0), the surrogate's own stds added with ``include_predictive_std``."""
    sigma_V = float(sigma_V)
    if not (math.isfinite(sigma_V) and sigma_V > 0):
        raise ParameterError(f"parameter 'sigma' must be positive and finite, got {sigma_V!r}")
    if not (0 < stability_floor < 0.5):
        raise ParameterError(f"parameter 'stability_floor' must lie in (0, 0.5), got {stability_floor!r}")
    stable = observations.stable if stability_weight > 0 else None
    return CurveLikelihood(surrogate.predict, observations.V, observations.amplitude, stable, sigma_V=sigma_V,
                           sigma_amp=sigma_amp, label_error=float(stability_floor), n_fine=n_fine,
                           include_predictive_std=include_predictive_std)


def _log_label(eps: float, q):
    """``log(eps + (1 - 2 eps) q)``: the stability-label term of an observation whose label has model probability
    ``q``, ``eps`` the probability that a label is wrong (-inf where ``eps = 0`` and ``q = 0``)."""
    with np.errstate(divide="ignore"):
        return np.log(eps + (1.0 - 2.0 * eps) * q)


def _log_trapezoid_weights(s: np.ndarray) -> np.ndarray:
    """Log of the normalised trapezoid weights of the curve points at arclengths ``s`` (the mixture method)."""
    w = np.zeros(s.size)
    ds = np.diff(s)
    w[:-1] += 0.5 * ds
    w[1:] += 0.5 * ds
    w /= w.sum()
    return np.log(np.maximum(w, 1e-300))


class CurveLikelihood:
    """Population log-likelihood of observations against a predicted curve (V need not be a function of amp).

    For parameter row theta the predictor gives the curve ``(V(s), amp(s))`` with predictive stds and
    ``P_stable(s)`` (an :class:`ArclengthPrediction`, refined to ``n_fine`` points of s).  Observation
    ``i`` with noise stds ``(sigma_V_i, sigma_amp_i)`` and label ``stable_i`` contributes

        l_i = max_s [ -d_i(s)^2 / 2 - log(2 pi S_V S_A) + log q_i(s) ],
        d_i(s)^2 = (V_i - V(s))^2 / S_V^2 + (amp_i - amp(s))^2 / S_A^2,
        S^2 = sigma^2 + (surrogate std at s)^2   (the second term only with include_predictive_std),
        q_i(s) = eps + (1 - 2 eps) P_stable(s)  for a stable label  (1 - P_stable(s) for unstable),

    evaluated at the curve points and at the perpendicular foot on every segment between them
    (``method="nearest"``: the normalised distance to the nearest point of matching stability), or
    ``l_i = log sum_s w(s) exp(...)`` with the arclength weights of the points (``method="mixture"``).
    ``eps`` (``label_error``) is the probability that a stability label is wrong; ``stable=None``
    ignores stability.  ``log L = sum_i l_i``; NaN predictions give ``-inf``.

    ``predictor(theta (q, d))`` returns an :class:`ArclengthPrediction` (e.g.
    :meth:`ArclengthSurrogate.predict`) or a dict with keys ``s, V, amp`` and optionally
    ``V_std, amp_std, p_stable`` (arrays (q, g)).
    """

    def __init__(self, predictor, V, amp, stable=None, sigma_V=None, sigma_amp=None, *, rel_sigma: float = 0.05,
                 method: str = "nearest", label_error: float = 0.01, n_fine: int | None = 200,
                 include_predictive_std: bool = True):
        if not callable(predictor):
            raise ParameterError(f"parameter 'predictor' must be callable, got {predictor!r}")
        self.predictor = predictor
        self.V = np.asarray(V, dtype=float).ravel()
        self.amp = np.asarray(amp, dtype=float).ravel()
        if self.V.size != self.amp.size or self.V.size == 0:
            raise ShapeError(f"V and amp must be non-empty and of equal length, got {self.V.size}, {self.amp.size}")
        if not (np.all(np.isfinite(self.V)) and np.all(np.isfinite(self.amp))):
            raise ParameterError("observations V and amp must be finite")
        self.stable = None if stable is None else np.asarray(stable, dtype=bool).ravel()
        if self.stable is not None and self.stable.size != self.V.size:
            raise ShapeError(f"stable must have {self.V.size} entries, got {self.stable.size}")
        if not (0 < rel_sigma) and (sigma_V is None or sigma_amp is None):
            raise ParameterError("give sigma_V and sigma_amp, or rel_sigma > 0")
        self.sigma_V = self._sig(sigma_V, rel_sigma * np.abs(self.V), "sigma_V")
        self.sigma_amp = self._sig(sigma_amp, rel_sigma * np.abs(self.amp), "sigma_amp")
        if method not in ("nearest", "mixture"):
            raise ParameterError(f"parameter 'method' must be 'nearest' or 'mixture', got {method!r}")
        self.method = method
        if not (0 <= label_error < 0.5):
            raise ParameterError(f"parameter 'label_error' must be in [0, 0.5), got {label_error!r}")
        self.label_error = float(label_error)
        self.n_fine = n_fine
        self.include_predictive_std = bool(include_predictive_std)

    def _sig(self, given, default, name):
        s = default if given is None else np.broadcast_to(np.asarray(given, dtype=float), self.V.shape).copy()
        if not np.all(np.isfinite(s) & (s > 0)):
            raise ParameterError(f"parameter {name!r} must be positive and finite")
        return np.asarray(s, dtype=float)

    # ------------------------------------------------------------------ curves
    def _curves(self, theta):
        pr = self.predictor(theta)
        if isinstance(pr, dict):
            g = np.asarray(pr["s"], dtype=float)
            q = np.atleast_2d(pr["V"]).shape[0]
            zeros = np.zeros((q, g.size))
            pr = ArclengthPrediction(g, np.atleast_2d(pr["V"]), np.atleast_2d(pr["amp"]),
                                     np.atleast_2d(pr.get("mu_max", np.ones((q, g.size)))),
                                     np.atleast_2d(pr.get("V_std", zeros)), np.atleast_2d(pr.get("amp_std", zeros)),
                                     np.atleast_2d(pr.get("mu_std", zeros)),
                                     np.atleast_2d(pr.get("p_stable", np.full((q, g.size), 0.5))))
        if self.n_fine and pr.s.size < self.n_fine:
            pr = pr.refine(self.n_fine, mu=False)  # the terms read V, amplitude, their stds and P(stable)
        return pr

    #: parameter rows evaluated together by :meth:`terms`: arrays of rows x observations x g curve points, 32 x 6 x 200
    #: doubles = 300 kB each, which stay in the core's cache (2000 TR9 rows, bench: 112 ms at 32 rows a batch,
    #: 101 ms at 48, 271 ms at 64, 278 ms at 128; the numbers do not depend on the batch)
    BATCH = 32

    def terms(self, theta) -> np.ndarray:
        """Per-observation log-likelihood terms ``(q, n_obs)``.

        The rows are evaluated in batches of :attr:`BATCH`, element by element with the same operations
        in the same order as one row at a time, so the numbers do not depend on the batch (on TR9
        identifications this likelihood, one row per Python step, was 77 s of a 90 s PIDB run)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        pr = self._curves(theta)
        q = theta.shape[0]
        out = np.empty((q, self.V.size))
        for lo in range(0, q, self.BATCH):
            hi = min(q, lo + self.BATCH)
            out[lo:hi] = self._batch_terms(pr.s, pr.V[lo:hi], pr.amp[lo:hi], pr.V_std[lo:hi], pr.amp_std[lo:hi],
                                           pr.p_stable[lo:hi])
        return out

    def _batch_terms(self, s, V, A, sV, sA, P):
        """Terms of a batch of curves: V, A, sV, sA, P (r, g) -> (r, n_obs); ``-inf`` for a non-finite curve."""
        out = np.full((V.shape[0], self.V.size), -np.inf)
        ok = np.all(np.isfinite(V), axis=1) & np.all(np.isfinite(A), axis=1)
        if not ok.any():
            return out
        if self.method == "nearest":
            out[ok] = self._nearest_terms(V[ok], A[ok], sV[ok], sA[ok], P[ok])
            return out
        logn = self._candidates(s, V[ok], A[ok], sV[ok], sA[ok], P[ok])
        # mixture over the curve points only (feet excluded), trapezoid weights in s
        out[ok] = logsumexp(logn[:, :, :s.size] + _log_trapezoid_weights(s)[None, None, :], axis=2)
        return out

    #: relative margin of the pruning bound of :meth:`_nearest_terms` (covers the rounding of the bound)
    PRUNE_MARGIN = 1e-8

    @classmethod
    def _cut(cls, best):
        """The value a candidate's upper bound must reach to be evaluated: ``best`` less :attr:`PRUNE_MARGIN` of
        itself (``-inf`` where every candidate so far is impossible, so that all are kept)."""
        with np.errstate(invalid="ignore"):  # -inf - inf
            return best - cls.PRUNE_MARGIN * (1.0 + np.abs(best))

    def _widths(self, V, sV, sA):
        """The surrogate stds the terms use, as arrays of the curves' shape: zero without the predictive std."""
        if not self.include_predictive_std:
            return np.zeros_like(V), np.zeros_like(V)
        return np.broadcast_to(sV, V.shape), np.broadcast_to(sA, V.shape)

    @staticmethod
    def _log_normal(d2, SV2, SA2):
        """``-d^2/2 - log(2 pi S_V S_A)`` with ``S^2`` the widths squared: the one expression behind every
        candidate's term (the curve points, the feet, the pruned feet: bit-identical results rely on it)."""
        return -0.5 * d2 - np.log(2 * np.pi) - 0.5 * np.log(SV2 * SA2)

    #: curve points per block of :meth:`_nearest_terms` (a block is skipped when a bound on every candidate of its
    #: points and segments cannot reach a candidate already evaluated); curves of fewer than 2 blocks are not split
    BLOCK = 8

    def _nearest_terms(self, V, A, sV, sA, P):
        """``max`` over the candidates of :meth:`_candidates` for each curve and observation ``(r, n_obs)``, the
        same number bit for bit, evaluating only the blocks of :attr:`BLOCK` curve points (and their segments)
        that can hold the maximum.

        A block's points and segments lie in the box ``[V_lo, V_hi] x [A_lo, A_hi]`` of its points and the next
        block's first; its surrogate stds and label probabilities lie between their block extremes.  So every
        candidate term of the block is at most

            -rho D^2 / 2 - log(2 pi) - log(S_V,min S_A,min) + log q_max,   rho = min(sigma_V^2 / S_V,max^2, sigma_A^2 / S_A,max^2),

        ``D`` the distance of the observation to the box in its noise units.  The exact terms of each block's
        first point give a lower bound ``M0`` of the maximum; blocks whose bound is below ``M0`` are skipped,
        the points of the rest are evaluated, and the perpendicular feet of the blocks whose bound still reaches
        the best of those points (the arithmetic of :meth:`_candidates` element by element).  Curves with a non-finite surrogate std, or shorter than two blocks,
        go to :meth:`_nearest_terms_all`."""
        B = self.BLOCK
        r, g = V.shape
        sV, sA = self._widths(V, sV, sA)
        P = np.broadcast_to(P, V.shape)
        if g < 2 * B or not (np.all(np.isfinite(sV)) and np.all(np.isfinite(sA))):
            return self._nearest_terms_all(V, A, sV, sA, P)
        P = np.where(np.isfinite(P), P, 0.5)
        nb = -(-g // B)
        pad = np.minimum(np.arange(nb * B + 1), g - 1)
        pts = pad[:nb * B].reshape(nb, B)  # the points of each block (the last block padded with the last point)
        box = np.concatenate([pts, pad[B::B][:, None]], axis=1)  # and the next block's first point (nb, B + 1)
        real_pt = np.arange(nb * B).reshape(nb, B) < g  # padded points are not candidates
        real_seg = np.arange(nb * B).reshape(nb, B) < g - 1  # segment j joins points j and j + 1
        ov, oa = self.V[:, None], self.amp[:, None]
        gv, ga = self.sigma_V[:, None], self.sigma_amp[:, None]
        gv2, ga2 = gv ** 2, ga ** 2
        # ---- the bound of each block (r, n_obs, nb); its rounding is covered by PRUNE_MARGIN
        Vb, Ab = V[:, box], A[:, box]  # (r, nb, B + 1)
        dV = np.maximum(0.0, np.maximum(Vb.min(axis=2)[:, None, :] - ov, ov - Vb.max(axis=2)[:, None, :])) / gv
        dA = np.maximum(0.0, np.maximum(Ab.min(axis=2)[:, None, :] - oa, oa - Ab.max(axis=2)[:, None, :])) / ga
        sv2b, sa2b = (sV ** 2)[:, box], (sA ** 2)[:, box]
        rho = np.minimum(gv2 / (gv2 + sv2b.max(axis=2)[:, None, :]), ga2 / (ga2 + sa2b.max(axis=2)[:, None, :]))
        width = -0.5 * np.log((gv2 + sv2b.min(axis=2)[:, None, :]) * (ga2 + sa2b.min(axis=2)[:, None, :]))
        bound = -0.5 * rho * (dV * dV + dA * dA) - np.log(2 * np.pi) + width
        if self.stable is not None:
            Pb = P[:, box]
            q_max = np.where(self.stable[None, :, None], Pb.max(axis=2)[:, None, :], 1.0 - Pb.min(axis=2)[:, None, :])
            bound = bound + _log_label(self.label_error, q_max)
        # ---- a lower bound of the maximum: the exact terms of each block's first point
        first = self._point_terms(np.arange(r)[:, None, None], np.arange(self.V.size)[None, :, None],
                                  pts[None, None, :, 0], V, A, sV, sA, P)  # (r, n_obs, nb)
        best = np.max(first, axis=2)
        cut = self._cut(best)
        ri, oi, bi = np.nonzero(~(bound < cut[:, :, None]))
        if ri.size == 0:
            return best
        # ---- every point of the surviving blocks, with the arithmetic of _candidates
        jk = pts[bi]  # (k, B)
        tp = np.where(real_pt[bi], self._point_terms(ri[:, None], oi[:, None], jk, V, A, sV, sA, P), -np.inf)
        np.maximum.at(best, (ri, oi), tp.max(axis=1))
        # ---- then the feet of the blocks whose bound still reaches the best point
        cut = self._cut(best)
        still = ~(bound[ri, oi, bi] < cut[ri, oi])
        if not still.any():
            return best
        ri, oi, bi, jk = ri[still], oi[still], bi[still], jk[still]
        tf = np.where(real_seg[bi], self._foot_terms(ri[:, None], oi[:, None], jk, np.minimum(jk + 1, g - 1), V, A, sV,
                                                     sA, P), -np.inf)
        np.maximum.at(best, (ri, oi), tf.max(axis=1))
        return best

    def _point_terms(self, ri, oi, j, V, A, sV, sA, P):
        """The terms of curve points ``j`` of rows ``ri`` for observations ``oi`` (broadcast index arrays), with
        the arithmetic of :meth:`_candidates` and :meth:`_nearest_terms_all`."""
        gv, ga = self.sigma_V[oi], self.sigma_amp[oi]
        SV2 = gv ** 2 + sV[ri, j] ** 2
        SA2 = ga ** 2 + sA[ri, j] ** 2
        logn = self._log_normal((self.V[oi] - V[ri, j]) ** 2 / SV2 + (self.amp[oi] - A[ri, j]) ** 2 / SA2, SV2, SA2)
        if self.stable is not None:
            q = P[ri, j]
            logn = logn + _log_label(self.label_error, np.where(self.stable[oi], q, 1.0 - q))
        return logn

    def _foot_terms(self, ri, oi, ja, jb, V, A, sV, sA, P):
        """The terms of the perpendicular feet on the segments ``(ja, jb)`` of rows ``ri`` for observations ``oi``
        (broadcast index arrays), with the arithmetic of :meth:`_candidates`."""
        ovk, oak, gvk, gak = self.V[oi], self.amp[oi], self.sigma_V[oi], self.sigma_amp[oi]
        xa, ya = V[ri, ja] / gvk, A[ri, ja] / gak  # the noise-unit coordinates of _candidates
        dxk, dyk = V[ri, jb] / gvk - xa, A[ri, jb] / gak - ya
        L2k = dxk * dxk + dyk * dyk
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(L2k > 0, ((ovk / gvk - xa) * dxk + (oak / gak - ya) * dyk) / L2k, 0.0)
        t = np.clip(t, 0.0, 1.0)

        def foot(arr):
            a = arr[ri, ja]
            return a + t * (arr[ri, jb] - a)

        cV, cA = foot(V), foot(A)
        fSV2 = gvk ** 2 + foot(sV) ** 2
        fSA2 = gak ** 2 + foot(sA) ** 2
        fl = self._log_normal((ovk - cV) ** 2 / fSV2 + (oak - cA) ** 2 / fSA2, fSV2, fSA2)
        if self.stable is not None:
            cP = foot(P)
            fl = fl + _log_label(self.label_error, np.where(self.stable[oi], cP, 1.0 - cP))
        return fl

    def _nearest_terms_all(self, V, A, sV, sA, P):
        """``max`` over the candidates of :meth:`_candidates` for each curve and observation ``(r, n_obs)``, the
        same number bit for bit, with every curve point but without evaluating every perpendicular foot.

        The g curve points are evaluated with the arithmetic of :meth:`_candidates` (the two logarithms once
        per curve point when all observations share their noise widths).  A foot on the segment (a, b) can only
        beat the best point M0 if its upper bound

            -rho D^2 / 2 - log(2 pi) - log(S_V,min S_A,min) + max(log q_a, log q_b)  >=  M0,
            D = max(0, min(d_a, d_b) - L_ab / 2),   rho = min(sigma_V^2 / S_V,max^2, sigma_A^2 / S_A,max^2),

        does (``d`` the distances of the observation to the end points and ``L_ab`` the segment length, all in
        the observation's noise units: the foot lies within L_ab / 2 of an end point; the surrogate stds and
        the label probability interpolate between the end points, so ``S^2 <= sigma^2 + max(std_a, std_b)^2``,
        ``S^2 >= S_min^2 = sigma^2 + min(std_a, std_b)^2`` and ``q <= max(q_a, q_b)``).  Only those feet are
        computed, exactly as in :meth:`_candidates`.  On the TR9 IDB of dataset 1, 5.7 % of the segments survive
        (18.5 % when the width term was bounded by sigma alone).  Curves with a non-finite surrogate std go through :meth:`_candidates` unchanged."""
        sV, sA = self._widths(V, sV, sA)
        P = np.broadcast_to(P, V.shape)
        if not (np.all(np.isfinite(sV)) and np.all(np.isfinite(sA))):
            s = np.arange(V.shape[1], dtype=float)  # the arclengths do not enter the terms
            return np.max(self._candidates(s, V, A, sV, sA, P), axis=2)
        P = np.where(np.isfinite(P), P, 0.5)
        ov, oa = self.V[:, None], self.amp[:, None]
        gv, ga = self.sigma_V[:, None], self.sigma_amp[:, None]
        shared = bool(np.all(self.sigma_V == self.sigma_V[0]) and np.all(self.sigma_amp == self.sigma_amp[0]))
        gvp, gap = (gv[:1], ga[:1]) if shared else (gv, ga)  # (1 or n_obs, 1)
        # ---- the curve points, as in _candidates
        SV2 = gvp ** 2 + (sV ** 2)[:, None, :]  # (r, 1 or n_obs, g)
        SA2 = gap ** 2 + (sA ** 2)[:, None, :]
        eV2, eA2 = (ov - V[:, None, :]) ** 2, (oa - A[:, None, :]) ** 2  # (r, n_obs, g)
        logn = self._log_normal(eV2 / SV2 + eA2 / SA2, SV2, SA2)
        lq = None
        if self.stable is not None:  # the label term once per curve point for each label value
            lq = np.where(self.stable[None, :, None], _log_label(self.label_error, P)[:, None, :],
                          _log_label(self.label_error, 1.0 - P)[:, None, :])  # (r, n_obs, g)
            logn = logn + lq
        best = np.max(logn, axis=2)  # (r, n_obs)
        if V.shape[1] < 2:
            return best
        # ---- bound of the feet (its own rounding is covered by PRUNE_MARGIN)
        gv2p, ga2p = gvp ** 2, gap ** 2
        dist = np.sqrt(eV2 / gv ** 2 + eA2 / ga ** 2)  # distance to each curve point in noise units
        dV, dA = np.diff(V, axis=1)[:, None, :], np.diff(A, axis=1)[:, None, :]
        half = 0.5 * np.sqrt(dV * dV / gv2p + dA * dA / ga2p)  # half the segment lengths (r, 1 or n_obs, g - 1)
        D = np.maximum(0.0, np.minimum(dist[:, :, :-1], dist[:, :, 1:]) - half)
        if self.include_predictive_std:
            sv2, sa2 = sV ** 2, sA ** 2
            SVmax = gv2p + np.maximum(sv2[:, :-1], sv2[:, 1:])[:, None, :]
            SAmax = ga2p + np.maximum(sa2[:, :-1], sa2[:, 1:])[:, None, :]
            nrho = -0.5 * np.minimum(gv2p / SVmax, ga2p / SAmax)
            SVmin = gv2p + np.minimum(sv2[:, :-1], sv2[:, 1:])[:, None, :]
            SAmin = ga2p + np.minimum(sa2[:, :-1], sa2[:, 1:])[:, None, :]
            width = -0.5 * np.log(SVmin * SAmin)
        else:
            nrho = -0.5
            width = -np.log(gv * ga)
        bound = D * D * nrho + (-np.log(2 * np.pi) + width)
        if lq is not None:
            bound = bound + np.maximum(lq[:, :, :-1], lq[:, :, 1:])
        cut = self._cut(best)
        keep = ~(bound < cut[:, :, None])
        ri, oi, ja = np.nonzero(keep)
        if ri.size == 0:
            return best
        # ---- the surviving feet, with the arithmetic of _candidates
        fl = self._foot_terms(ri, oi, ja, ja + 1, V, A, sV, sA, P)
        np.maximum.at(best, (ri, oi), fl)
        return best

    def _candidates(self, s, V, A, sV, sA, P, details: bool = False):
        """Log terms of every observation at every candidate point of each curve ``(r, n_obs, 2g - 1)``.

        ``V, A, sV, sA, P`` are (r, g), one curve a row.  Candidates: the g curve points, then the
        perpendicular foot (in each observation's noise units) on each of the g - 1 segments.  With
        ``details`` returns ``(logn, cand)``, ``cand`` the candidates' ``s, V, A, P`` and normalised
        distance ``d``.
        """
        sV, sA = self._widths(V, sV, sA)
        P = np.where(np.isfinite(P), P, 0.5)
        ov, oa = self.V[:, None], self.amp[:, None]
        gv, ga = self.sigma_V[:, None], self.sigma_amp[:, None]
        x, y = V[:, None, :] / gv, A[:, None, :] / ga  # each curve in each observation's noise units (r, n_obs, g)
        dx, dy = np.diff(x, axis=2), np.diff(y, axis=2)
        L2 = dx * dx + dy * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(L2 > 0, ((ov / gv - x[:, :, :-1]) * dx + (oa / ga - y[:, :, :-1]) * dy) / L2, 0.0)
        t = np.clip(t, 0.0, 1.0)
        shape = x.shape

        def both(arr):  # (r, g) or (g,) -> values at the points and at the feet (r, n_obs, 2g - 1)
            arr = np.broadcast_to(arr, (shape[0], shape[2]))[:, None, :]
            return np.concatenate([np.broadcast_to(arr, shape), arr[:, :, :-1] + t * np.diff(arr, axis=2)], axis=2)

        cV, cA, cP = both(V), both(A), both(P)
        SV2 = gv ** 2 + both(sV) ** 2
        SA2 = ga ** 2 + both(sA) ** 2
        d2 = (ov - cV) ** 2 / SV2 + (oa - cA) ** 2 / SA2
        logn = self._log_normal(d2, SV2, SA2)
        if self.stable is not None:
            logn = logn + _log_label(self.label_error, np.where(self.stable[:, None], cP, 1.0 - cP))
        if not details:
            return logn
        return logn, {"s": both(s), "V": cV, "A": cA, "P": cP, "d": np.sqrt(d2)}

    def __call__(self, theta) -> np.ndarray:
        """``(q, d) -> (q,)`` log-likelihood (the samplers' population interface)."""
        tot = np.sum(self.terms(theta), axis=1)
        return np.where(np.isfinite(tot), tot, -np.inf)

    def nearest(self, theta) -> dict:
        """For one parameter vector: the best-matching curve point of each observation (the arg max of
        its term): arclength ``s``, predicted ``V``, ``amp``, ``p_stable``, normalised ``distance``."""
        pr = self._curves(np.atleast_2d(np.asarray(theta, dtype=float))[:1])
        logn, cand = self._candidates(pr.s, pr.V[:1], pr.amp[:1], pr.V_std[:1], pr.amp_std[:1], pr.p_stable[:1],
                                      details=True)
        j = np.argmax(logn[0], axis=1)
        i = np.arange(self.V.size)
        return {"s": cand["s"][0, i, j], "V": cand["V"][0, i, j], "amp": cand["A"][0, i, j],
                "p_stable": cand["P"][0, i, j], "distance": cand["d"][0, i, j]}


class Tempered:
    """``beta * log L`` (a log-likelihood callable on ``(n, d)``), for the widened posterior."""

    def __init__(self, ll, beta):
        self.ll, self.beta = ll, float(beta)

    def __call__(self, theta):
        return self.beta * np.asarray(self.ll(theta), dtype=float)
