"""Arclength-normalised surrogates of complex branches (thesis §6.4-6.5).

When a bifurcation curve folds back on itself (several LCO amplitudes at one speed, several
speeds at one amplitude, self-intersections), neither ``V = f(amp, theta)`` nor
``amp = f(V, theta)`` is a function.  The branch is then described by its normalised arclength
``s`` in [0, 1] (0 at the Hopf point, 1 at the last point): every run is resampled at ``n``
equally spaced values of ``s`` by spline interpolation (:func:`resample_branch`, which reuses
:func:`~flutterlab.surrogate.arclength_features`), so runs with different step sizes, raw point
counts or start amplitudes line up (thesis Fig. 6.11), and three multi-output Kriging models over
``theta`` predict, at every grid value of ``s``, the speed ``V``, the amplitude and the largest
Floquet multiplier modulus ``mu_max`` (:class:`ArclengthSurrogate`).

Uncertainty of a predicted point: an axis-aligned ellipse centred at the predicted (V, amp) with
the two predictive standard deviations as semi-axes, coloured by the probability of stability
``P(mu_max < 1)`` (:class:`Ellipse`); over posterior samples of theta the ellipses of the samples
are enclosed p-box style (:meth:`ArclengthSurrogate.envelope`).

Likelihood (:class:`CurveLikelihood`): each observation ``(V_i, amp_i, stable_i)`` is compared with
the predicted curve through its normalised distance to the nearest curve point of matching
stability, so it works where V is not a function of the amplitude.

Pseudo data (§6.5, :func:`arclength_pseudo_data`, :func:`tr9_pseudo_data`): ``k = 6`` points at
random (stratified) arclengths of a branch, 5 % Gaussian noise on V and on the amplitude,
stability labels; dataset 1 observes the beta_1C amplitude, dataset 2 the wing-tip vertical
deflection.

Tip deflection (thesis Eq. 6.1 with the reconstruction's coordinates, spec §2.1): the wing's
beamwise (vertical, x up) displacement at span y is ``x_w(y) = y_Tw (y / y_Tw)^2 q1`` (q1 is the
tip displacement divided by the semispan), so at the tip on the flexural axis ``w_tip = y_Tw q1``
(torsion ``p`` does not move the flexural axis); its amplitude is ``y_Tw * amp(q1)`` in m.

Units: V in m/s, amplitudes in the observed quantity's unit (rad, m), ``mu_max`` dimensionless.
Internally the mu_max surrogate works on ``log(mu_max)`` (``log_mu=True``), so that the stability
boundary is ``log mu = 0`` and ``P(stable) = Phi(-m / sigma)``; predictions are returned as
``mu_max = exp(m)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.special import logsumexp

from ..errors import ParameterError, ShapeError
from ..sampling import as_generator
from .features import arclength_features
from .kriging import MultiOutputKriging, probability_stable

__all__ = [
    "TIP_DEFLECTION",
    "ResampledBranch",
    "branch_quantity",
    "clip_branch",
    "resample_branch",
    "resample_branches",
    "ArclengthPrediction",
    "Ellipse",
    "ArclengthSurrogate",
    "CurveLikelihood",
    "PseudoData",
    "arclength_pseudo_data",
    "tr9_pseudo_data",
    "TR9_DATASETS",
]

#: name of the derived quantity "wing-tip vertical deflection" ``y_Tw * q1`` (m)
TIP_DEFLECTION = "tip_deflection"

#: thesis Table 6.2: dataset -> (observed quantity, Kb2, Kb3)
TR9_DATASETS = {1: ("beta_1C", -31.32, 590.6), 2: (TIP_DEFLECTION, -20.04, 379.0)}


# --------------------------------------------------------------------------- branch quantities
def _param(branch, system, name):
    for src in (getattr(system, "physical", None), getattr(system, "parameters", None),
                getattr(branch, "parameters", None)):
        if src and name in src:
            return float(src[name])
    raise ParameterError(f"quantity {TIP_DEFLECTION!r} needs the wing semispan {name!r}: pass system= "
                         "or a branch of the tr9 model")


def branch_quantity(branch, quantity: str, measure: str = "amp", system=None) -> np.ndarray:
    """Amplitude of ``quantity`` along a :class:`~flutterlab.continuation.Branch`.

    ``quantity`` is a DoF name (``"beta_1C"``, ``"q1"``, ...) or :data:`TIP_DEFLECTION`
    (``y_Tw * measure(q1)``, m; y_Tw from ``system`` or the branch's parameters).
    ``measure``: ``"amp"`` (half peak-to-peak, default) or ``"a1"`` (first harmonic).
    """
    if measure not in ("amp", "a1"):
        raise ParameterError(f"parameter 'measure' must be 'amp' or 'a1', got {measure!r}")
    if quantity == TIP_DEFLECTION:
        if "q1" not in branch.dofs:
            raise ParameterError(f"{TIP_DEFLECTION!r} needs a DoF 'q1' (wing beamwise bending); "
                                 f"the branch has {', '.join(branch.dofs)}")
        return _param(branch, system, "y_Tw") * branch.measure(measure, "q1")
    if quantity not in branch.dofs:
        raise ParameterError(f"unknown quantity {quantity!r}: use one of {', '.join(branch.dofs)} or {TIP_DEFLECTION!r}")
    return branch.measure(measure, quantity)


# --------------------------------------------------------------------------- resampling
@dataclass
class ResampledBranch:
    """A branch resampled at ``n`` equally spaced values of normalised arclength.

    ``s`` (n,) in [0, 1]; ``V`` (n,) m/s; ``amp`` (n,) amplitude of the quantity; ``mu_max`` (n,)
    (NaN where the branch had no stability); ``n_raw`` the raw point count; ``V_scale``,
    ``amp_scale`` the scales of the arclength metric (``(dV / V_scale, d amp / amp_scale)``).
    """

    s: np.ndarray
    V: np.ndarray
    amp: np.ndarray
    mu_max: np.ndarray
    n_raw: int
    V_scale: float
    amp_scale: float
    quantity: str = ""

    @property
    def stable(self) -> np.ndarray:
        """Stability at each arclength sample (``mu_max < 1``)."""
        return self.mu_max < 1.0

    def __len__(self) -> int:
        return int(self.s.size)


def _raw_arrays(branch, quantity, measure, system):
    """(V, amp, mu_max) raw arrays from a Branch, a ResampledBranch or a (V, amp, mu) triple."""
    if hasattr(branch, "points") and hasattr(branch, "measure"):
        if quantity is None:
            raise ParameterError("parameter 'quantity' is needed with a Branch (a DoF name or 'tip_deflection')")
        return np.asarray(branch.V, float), branch_quantity(branch, quantity, measure, system), np.asarray(branch.mu_max, float)
    if isinstance(branch, ResampledBranch):
        return branch.V, branch.amp, branch.mu_max
    try:
        V, amp, mu = branch
    except (TypeError, ValueError):
        raise ParameterError("a branch must be a Branch, a ResampledBranch or a (V, amp, mu_max) triple") from None
    return np.asarray(V, float), np.asarray(amp, float), np.asarray(mu, float)


def clip_branch(V, amp, mu_max, v_range=None, amp_max=None):
    """Truncate raw branch arrays where the branch first leaves ``v_range`` (or exceeds ``amp_max``).

    The continuation stops at the first point *beyond* its limit, by however much the last step
    overshoots; cutting every run exactly at the limit (the crossing point linearly interpolated
    between the last point inside and the first outside) makes the total arclength, and so the
    normalised arclength of every feature, independent of the step sizes.
    """
    V, amp, mu = (np.asarray(a, dtype=float).copy() for a in (V, amp, mu_max))
    if v_range is None and amp_max is None:
        return V, amp, mu
    lo, hi = (-np.inf, np.inf) if v_range is None else (float(v_range[0]), float(v_range[1]))
    amax = np.inf if amp_max is None else float(amp_max)
    out = (V < lo) | (V > hi) | (amp > amax)
    bad = np.flatnonzero(out)
    if bad.size == 0 or bad[0] == 0:
        return V, amp, mu
    k = int(bad[0])
    # fraction of the last step at which the first limit is reached
    fr = []
    for x0, x1, lim in ((V[k - 1], V[k], hi), (V[k - 1], V[k], lo), (amp[k - 1], amp[k], amax)):
        if np.isfinite(lim) and (x1 - lim) * (x0 - lim) < 0:
            fr.append((lim - x0) / (x1 - x0))
    f = min(fr) if fr else 0.0

    def cut(a):
        end = a[k - 1] + f * (a[k] - a[k - 1]) if np.isfinite(a[k - 1]) and np.isfinite(a[k]) else a[k - 1]
        return np.concatenate([a[:k], [end]])

    return cut(V), cut(amp), cut(mu)


def _scale(x, given, name):
    if given is None:
        r = float(np.ptp(x)) if np.size(x) else 0.0
        return r if r > 0 else 1.0
    v = float(given)
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"parameter {name!r} must be positive and finite, got {given!r}")
    return v


def resample_branch(branch, n: int = 50, quantity: str | None = None, *, measure: str = "amp", V_scale=None,
                    amp_scale=None, kind: str = "cubic", system=None, v_range=None, amp_max=None) -> ResampledBranch:
    """Resample a branch at ``n`` equally spaced values of its normalised arclength.

    ``branch``: a continued :class:`~flutterlab.continuation.Branch` (then ``quantity`` names the
    observed amplitude, see :func:`branch_quantity`) or a ``(V, amp, mu_max)`` triple of raw
    arrays.  The arclength is the chord length of ``(V / V_scale, amp / amp_scale)`` over the raw
    points divided by its total (scales default to the branch's own ranges; give fixed scales to
    compare branches of different parameters on one metric).  V, amp and mu_max are interpolated
    over it by not-a-knot cubic splines (``kind="linear"`` for linear) -- see
    :func:`~flutterlab.surrogate.arclength_features`.  ``v_range = (v_min, v_max)`` and ``amp_max``
    cut the branch exactly where it first leaves the range (:func:`clip_branch`): pass the
    continuation's own limits so that runs line up at their far end too.
    """
    V, amp, mu = clip_branch(*_raw_arrays(branch, quantity, measure, system), v_range=v_range, amp_max=amp_max)
    sv = _scale(V[np.isfinite(V)], V_scale, "V_scale")
    sa = _scale(amp[np.isfinite(amp)], amp_scale, "amp_scale")
    Vs, As, Ms = arclength_features(V, amp, mu, n, V_scale=sv, amp_scale=sa, kind=kind)
    return ResampledBranch(np.linspace(0.0, 1.0, int(n)), Vs, As, Ms, int(np.size(V)), sv, sa, quantity or "")


def resample_branches(branches, n: int = 50, quantity: str | None = None, *, measure: str = "amp", V_scale=None,
                      amp_scale=None, kind: str = "cubic", system=None, v_range=None, amp_max=None):
    """Resample several branches on one metric; returns ``(V, amp, mu_max)`` arrays ``(r, n)`` and the scales.

    Missing scales are the median over the branches of their own ranges, so that every run is
    resampled with the same ``(V_scale, amp_scale)``.
    """
    raw = [clip_branch(*_raw_arrays(b, quantity, measure, system), v_range=v_range, amp_max=amp_max) for b in branches]
    if not raw:
        raise ParameterError("need at least one branch")
    if V_scale is None:
        V_scale = float(np.median([_scale(r[0][np.isfinite(r[0])], None, "V_scale") for r in raw]))
    if amp_scale is None:
        amp_scale = float(np.median([_scale(r[1][np.isfinite(r[1])], None, "amp_scale") for r in raw]))
    out = [resample_branch(r, n, V_scale=V_scale, amp_scale=amp_scale, kind=kind) for r in raw]
    return (np.array([o.V for o in out]), np.array([o.amp for o in out]), np.array([o.mu_max for o in out]),
            (float(V_scale), float(amp_scale)))


# --------------------------------------------------------------------------- predictions and ellipses
@dataclass
class Ellipse:
    """Uncertainty of one predicted point: centre (V, amp), semi-axes (V_std, amp_std), P(stable)."""

    s: float
    V: float
    amp: float
    V_std: float
    amp_std: float
    mu_max: float
    p_stable: float

    def polygon(self, k: float = 1.0, n: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """Closed outline ``(V, amp)`` of the ``k``-std ellipse with ``n`` vertices (for plotting)."""
        t = np.linspace(0.0, 2 * np.pi, int(n) + 1)
        return self.V + k * self.V_std * np.cos(t), self.amp + k * self.amp_std * np.sin(t)

    def contains(self, V: float, amp: float, k: float = 1.0) -> bool:
        """Whether the point (V in m/s, amplitude) lies inside the ``k``-sigma ellipse."""
        dv = (V - self.V) / max(k * self.V_std, 1e-300)
        da = (amp - self.amp) / max(k * self.amp_std, 1e-300)
        return bool(dv * dv + da * da <= 1.0)


@dataclass
class ArclengthPrediction:
    """Predicted curves for ``q`` parameter vectors on the arclength grid ``s`` (g,).

    Arrays ``(q, g)``: ``V``, ``amp``, ``mu_max`` (``exp`` of the log-mean with ``log_mu``),
    ``V_std``, ``amp_std``, ``mu_std`` (std of log mu_max with ``log_mu``, else of mu_max) and
    ``p_stable`` (probability that mu_max < 1).
    """

    s: np.ndarray
    V: np.ndarray
    amp: np.ndarray
    mu_max: np.ndarray
    V_std: np.ndarray
    amp_std: np.ndarray
    mu_std: np.ndarray
    p_stable: np.ndarray

    def ellipses(self, i: int = 0) -> list[Ellipse]:
        """The ellipses of parameter row ``i`` at every grid value of s."""
        return [Ellipse(float(self.s[j]), float(self.V[i, j]), float(self.amp[i, j]), float(self.V_std[i, j]),
                        float(self.amp_std[i, j]), float(self.mu_max[i, j]), float(self.p_stable[i, j]))
                for j in range(self.s.size)]

    def refine(self, n_fine: int) -> "ArclengthPrediction":
        """The same curves on ``n_fine`` equally spaced s: cubic spline of the means, linear stds/probabilities."""
        t = np.linspace(0.0, 1.0, int(n_fine))

        def cub(y):
            if self.s.size < 4 or not np.all(np.isfinite(y)):
                return np.array([np.interp(t, self.s, r) for r in y])
            return CubicSpline(self.s, y, axis=1, bc_type="not-a-knot")(t)

        def lin(y):
            return np.array([np.interp(t, self.s, r) for r in y])

        return ArclengthPrediction(t, cub(self.V), cub(self.amp), np.exp(cub(np.log(np.maximum(self.mu_max, 1e-300)))),
                                   lin(self.V_std), lin(self.amp_std), lin(self.mu_std),
                                   np.clip(lin(self.p_stable), 0.0, 1.0))


class ArclengthSurrogate:
    """Three multi-output Kriging models over theta for V, amplitude and mu_max on an arclength grid.

    ``fit(theta (r, d), branches)``: every branch (a Branch with ``quantity``, or a raw
    ``(V, amp, mu_max)`` triple) is resampled at ``n`` normalised-arclength points on one metric
    (:func:`resample_branches`), and one :class:`MultiOutputKriging` per output is fitted with the
    ``n`` grid values as its outputs.  ``fit_features`` takes already resampled ``(r, n)`` arrays.
    ``predict(theta)`` returns an :class:`ArclengthPrediction` (means, stds, P(stable) along s).

    Parameters
    ----------
    n : int
        Arclength grid points (thesis: 50).
    quantity, measure : observed amplitude when fitting Branch objects (see :func:`branch_quantity`).
    V_scale, amp_scale : arclength metric (default: median ranges of the training branches).
    log_mu : bool
        Model ``log(mu_max)`` (default) rather than mu_max.
    kind : "cubic" or "linear" resampling.
    bounds : (2, d) input box of the Kriging models (default: training min/max).
    v_range, amp_max : cut every training branch exactly at these limits (:func:`clip_branch`);
        pass the continuation's ``(v_min, v_max)`` so that all runs end at the same place.
    kriging : dict
        Further :class:`MultiOutputKriging` parameters (``nu``, ``n_restarts``, ``random_state`` ...).
    """

    outputs = ("V", "amp", "mu")

    def __init__(self, n: int = 50, quantity: str | None = None, measure: str = "amp", V_scale=None, amp_scale=None,
                 log_mu: bool = True, kind: str = "cubic", bounds=None, kriging: dict | None = None,
                 v_range=None, amp_max=None):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 4:
            raise ParameterError(f"parameter 'n' must be an integer >= 4, got {n!r}")
        self.n = int(n)
        self.quantity = quantity
        self.measure = measure
        self.V_scale = V_scale
        self.amp_scale = amp_scale
        self.log_mu = bool(log_mu)
        self.kind = kind
        self.bounds = bounds
        self.kriging = dict(kriging or {})
        self.v_range = v_range
        self.amp_max = amp_max

    # ------------------------------------------------------------------ fit
    def fit(self, theta, branches, system=None) -> "ArclengthSurrogate":
        """Fit the surrogates to parameter vectors ``theta`` (n, d) and their continued ``branches``; returns self."""
        branches = list(branches)
        theta = np.asarray(theta, dtype=float)
        if theta.ndim == 1:
            theta = theta[:, None]
        if theta.shape[0] != len(branches):
            raise ShapeError(f"theta has {theta.shape[0]} rows but {len(branches)} branches were given")
        V, A, M, (sv, sa) = resample_branches(branches, self.n, self.quantity, measure=self.measure,
                                              V_scale=self.V_scale, amp_scale=self.amp_scale, kind=self.kind,
                                              system=system, v_range=self.v_range, amp_max=self.amp_max)
        self.V_scale_, self.amp_scale_ = sv, sa
        self.n_raw_ = np.array([_raw_arrays(b, self.quantity, self.measure, system)[0].size for b in branches])
        return self.fit_features(theta, V, A, M, _scales=(sv, sa))

    def fit_features(self, theta, V, amp, mu_max, _scales=None) -> "ArclengthSurrogate":
        """Fit on resampled arrays ``(r, n)`` (rows: runs, columns: the arclength grid)."""
        theta = np.asarray(theta, dtype=float)
        if theta.ndim == 1:
            theta = theta[:, None]
        arrays = [np.asarray(a, dtype=float) for a in (V, amp, mu_max)]
        for name, a in zip(self.outputs, arrays):
            if a.shape != (theta.shape[0], self.n):
                raise ShapeError(f"{name} must have shape ({theta.shape[0]}, {self.n}), got {a.shape}")
        if _scales is not None:
            self.V_scale_, self.amp_scale_ = _scales
        mu = arrays[2]
        if self.log_mu:
            with np.errstate(divide="ignore", invalid="ignore"):
                mu = np.where(mu > 0, np.log(mu), np.nan)
        self.s_ = np.linspace(0.0, 1.0, self.n)
        self.models_ = {}
        for name, Y in zip(self.outputs, (arrays[0], arrays[1], mu)):
            model = MultiOutputKriging(bounds=self.bounds, **self.kriging)
            self.models_[name] = model.fit(theta, Y)
        self.n_features_in_ = theta.shape[1]
        self.n_train_ = theta.shape[0]
        return self

    def _check(self):
        if not hasattr(self, "models_"):
            raise ParameterError("this ArclengthSurrogate is not fitted yet; call fit() first")

    # ------------------------------------------------------------------ predict
    def predict(self, theta) -> ArclengthPrediction:
        """Curves at parameter rows ``theta`` (q, d) (or one vector (d,))."""
        self._check()
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if theta.shape[1] != self.n_features_in_:
            raise ShapeError(f"theta must have {self.n_features_in_} columns, got {theta.shape[1]}")
        mV, sV = self.models_["V"].predict(theta, return_std=True)
        mA, sA = self.models_["amp"].predict(theta, return_std=True)
        mM, sM = self.models_["mu"].predict(theta, return_std=True)
        thr = 0.0 if self.log_mu else 1.0
        p = probability_stable(mM, sM, threshold=thr)
        mu = np.exp(mM) if self.log_mu else mM
        return ArclengthPrediction(self.s_.copy(), mV, mA, mu, sV, sA, sM, np.asarray(p, dtype=float))

    def predict_point(self, theta, s) -> list[Ellipse]:
        """Ellipses at arbitrary arclengths ``s`` (scalar or (k,)) for one parameter vector."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if np.any((s < 0) | (s > 1)) or not np.all(np.isfinite(s)):
            raise ParameterError("arclengths s must lie in [0, 1]")
        pr = self.predict(np.asarray(theta, dtype=float).reshape(1, -1))
        g = pr.s

        def cub(y):
            return CubicSpline(g, y[0], bc_type="not-a-knot")(s) if np.all(np.isfinite(y)) else np.interp(s, g, y[0])

        V, A = cub(pr.V), cub(pr.amp)
        logmu = cub(np.log(np.maximum(pr.mu_max, 1e-300)))
        sV, sA, sM = (np.interp(s, g, y[0]) for y in (pr.V_std, pr.amp_std, pr.mu_std))
        m = logmu if self.log_mu else np.exp(logmu)
        p = probability_stable(m, sM, threshold=0.0 if self.log_mu else 1.0)
        p = np.atleast_1d(p)
        return [Ellipse(float(s[i]), float(V[i]), float(A[i]), float(sV[i]), float(sA[i]), float(np.exp(logmu[i])),
                        float(p[i])) for i in range(s.size)]

    def envelope(self, theta_samples, k: float = 1.0) -> list[Ellipse]:
        """Polymorphic (p-box) ellipses over parameter samples (thesis §6.4), one per grid s.

        At each s the interval of V is ``[min_j (V_j - k V_std_j), max_j (V_j + k V_std_j)]`` over
        the samples ``j`` (likewise the amplitude); the ellipse is centred in the box with the
        half-widths as semi-axes, and ``p_stable`` is the mean probability of stability over the
        samples (the proportion of the mu_max output indicating stability).
        """
        pr = self.predict(theta_samples)
        Vlo, Vhi = np.min(pr.V - k * pr.V_std, axis=0), np.max(pr.V + k * pr.V_std, axis=0)
        Alo, Ahi = np.min(pr.amp - k * pr.amp_std, axis=0), np.max(pr.amp + k * pr.amp_std, axis=0)
        mu = np.exp(np.mean(np.log(np.maximum(pr.mu_max, 1e-300)), axis=0))
        p = np.mean(pr.p_stable, axis=0)
        return [Ellipse(float(pr.s[j]), 0.5 * (Vlo[j] + Vhi[j]), 0.5 * (Alo[j] + Ahi[j]), 0.5 * (Vhi[j] - Vlo[j]) / k,
                        0.5 * (Ahi[j] - Alo[j]) / k, float(mu[j]), float(p[j])) for j in range(pr.s.size)]

    def curve_predictor(self):
        """``theta (q, d) -> ArclengthPrediction``: the predictor :class:`CurveLikelihood` expects."""
        self._check()
        return self.predict


# --------------------------------------------------------------------------- likelihood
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
            pr = pr.refine(self.n_fine)
        return pr

    def terms(self, theta) -> np.ndarray:
        """Per-observation log-likelihood terms ``(q, n_obs)``."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        pr = self._curves(theta)
        out = np.empty((theta.shape[0], self.V.size))
        for r in range(theta.shape[0]):
            out[r] = self._row_terms(pr.s, pr.V[r], pr.amp[r], pr.V_std[r], pr.amp_std[r], pr.p_stable[r])
        return out

    def _candidates(self, s, V, A, sV, sA, P):
        """Log terms of every observation at every candidate curve point ``(n_obs, 2g - 1)``.

        Candidates: the g curve points, then the perpendicular foot (in each observation's noise
        units) on each of the g - 1 segments.  Returns ``(logn, cand)`` with ``cand`` the candidates'
        ``s, V, A, P`` and normalised distance ``d``.
        """
        if not self.include_predictive_std:
            sV, sA = np.zeros_like(V), np.zeros_like(A)
        P = np.where(np.isfinite(P), P, 0.5)
        ov, oa = self.V[:, None], self.amp[:, None]
        gv, ga = self.sigma_V[:, None], self.sigma_amp[:, None]
        x, y = V[None, :] / gv, A[None, :] / ga  # the curve in each observation's noise units (n_obs, g)
        dx, dy = np.diff(x, axis=1), np.diff(y, axis=1)
        L2 = dx * dx + dy * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(L2 > 0, ((ov / gv - x[:, :-1]) * dx + (oa / ga - y[:, :-1]) * dy) / L2, 0.0)
        t = np.clip(t, 0.0, 1.0)
        shape = x.shape

        def both(arr):  # values at the points and at the feet
            return np.concatenate([np.broadcast_to(arr, shape), arr[None, :-1] + t * np.diff(arr)[None, :]], axis=1)

        cand = {"s": both(s), "V": both(V), "A": both(A), "sV": both(sV), "sA": both(sA), "P": both(P)}
        SV2 = gv ** 2 + cand["sV"] ** 2
        SA2 = ga ** 2 + cand["sA"] ** 2
        d2 = (ov - cand["V"]) ** 2 / SV2 + (oa - cand["A"]) ** 2 / SA2
        cand["d"] = np.sqrt(d2)
        logn = -0.5 * d2 - np.log(2 * np.pi) - 0.5 * np.log(SV2 * SA2)
        if self.stable is not None:
            eps = self.label_error
            q = np.where(self.stable[:, None], cand["P"], 1.0 - cand["P"])
            with np.errstate(divide="ignore"):
                logn = logn + np.log(eps + (1.0 - 2.0 * eps) * q)
        return logn, cand

    def _row_terms(self, s, V, A, sV, sA, P):
        if not (np.all(np.isfinite(V)) and np.all(np.isfinite(A))):
            return np.full(self.V.size, -np.inf)
        logn, _ = self._candidates(s, V, A, sV, sA, P)
        if self.method == "nearest":
            return np.max(logn, axis=1)
        # mixture over the curve points only (feet excluded), trapezoid weights in s
        g = s.size
        w = np.zeros(g)
        ds = np.diff(s)
        w[:-1] += 0.5 * ds
        w[1:] += 0.5 * ds
        w /= w.sum()
        return logsumexp(logn[:, :g] + np.log(np.maximum(w, 1e-300))[None, :], axis=1)

    def __call__(self, theta) -> np.ndarray:
        """``(q, d) -> (q,)`` log-likelihood (the samplers' population interface)."""
        tot = np.sum(self.terms(theta), axis=1)
        return np.where(np.isfinite(tot), tot, -np.inf)

    def nearest(self, theta) -> dict:
        """For one parameter vector: the best-matching curve point of each observation (the arg max of
        its term): arclength ``s``, predicted ``V``, ``amp``, ``p_stable``, normalised ``distance``."""
        pr = self._curves(np.atleast_2d(np.asarray(theta, dtype=float))[:1])
        logn, cand = self._candidates(pr.s, pr.V[0], pr.amp[0], pr.V_std[0], pr.amp_std[0], pr.p_stable[0])
        j = np.argmax(logn, axis=1)
        i = np.arange(self.V.size)
        return {"s": cand["s"][i, j], "V": cand["V"][i, j], "amp": cand["A"][i, j], "p_stable": cand["P"][i, j],
                "distance": cand["d"][i, j]}


# --------------------------------------------------------------------------- pseudo data
@dataclass
class PseudoData:
    """Pseudo LCO observations along a branch (thesis §6.5).

    ``V`` (k,) m/s and ``amplitude`` (k,) with noise; ``stable`` (k,) labels; ``s`` the normalised
    arclengths they were taken at; ``V_true``, ``amplitude_true`` the noise-free values;
    ``frequency_hz`` (k,) the LCO frequencies (noise-free); ``dof`` the observed quantity.
    The fields ``V, amplitude, stable, frequency_hz, dof, source, meta`` are those of
    :class:`flutterlab.identify.Observations` (``Observations(**pd.observation_fields())``).
    """

    V: np.ndarray
    amplitude: np.ndarray
    stable: np.ndarray
    s: np.ndarray
    V_true: np.ndarray
    amplitude_true: np.ndarray
    frequency_hz: np.ndarray
    dof: str
    noise: float
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.V.size)

    def observation_fields(self) -> dict:
        """The fields of :class:`flutterlab.identify.observations.Observations` (copies)."""
        return {"V": self.V.copy(), "amplitude": self.amplitude.copy(), "stable": self.stable.copy(),
                "frequency_hz": self.frequency_hz.copy(), "dof": self.dof, "source": self.source, "meta": dict(self.meta)}

    def to_dict(self) -> dict:
        """JSON-able dict of every field (arrays as lists)."""
        d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return d


def arclength_pseudo_data(branch, k: int = 6, noise: float = 0.05, rng=None, quantity: str = "beta_1C", *,
                          measure: str = "amp", s_range=(0.05, 0.95), v_range=None, system=None,
                          n_dense: int = 2001) -> PseudoData:
    """``k`` noisy observations at stratified random arclengths of a continued branch (thesis §6.5).

    The branch (with stability) is resampled densely on its normalised arclength (``n_dense``
    points, :func:`resample_branch`); ``[s_range[0], s_range[1]]`` (restricted to the part inside
    ``v_range`` when given) is cut into ``k`` equal strata and one arclength is drawn uniformly in
    each (seeded by ``rng``), so the points spread along the whole curve, folds included.  V and the
    amplitude of ``quantity`` are read there, the label is ``mu_max < 1``, and Gaussian noise of
    standard deviation ``noise`` times the value is added to V and to the amplitude independently.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ParameterError(f"parameter 'k' must be a positive integer, got {k!r}")
    if not (math.isfinite(noise) and noise >= 0):
        raise ParameterError(f"parameter 'noise' must be >= 0, got {noise!r}")
    lo, hi = (float(x) for x in s_range)
    if not (0.0 <= lo < hi <= 1.0):
        raise ParameterError(f"parameter 's_range' must satisfy 0 <= low < high <= 1, got {s_range!r}")
    gen = as_generator(rng)
    rb = resample_branch(branch, n_dense, quantity, measure=measure, kind="linear", system=system)
    if not np.all(np.isfinite(rb.mu_max)):
        raise ParameterError("pseudo data need stability labels: continue the branch with stability")
    grid = rb.s
    ok = (grid >= lo) & (grid <= hi)
    if v_range is not None:
        ok &= (rb.V >= v_range[0]) & (rb.V <= v_range[1])
    if not ok.any():
        raise ParameterError("no part of the branch lies inside s_range/v_range")
    a, b = grid[ok][0], grid[ok][-1]
    edges = np.linspace(a, b, int(k) + 1)
    s = edges[:-1] + gen.random(int(k)) * np.diff(edges)
    Vt = np.interp(s, grid, rb.V)
    At = np.interp(s, grid, rb.amp)
    mu = np.interp(s, grid, rb.mu_max)
    # frequency along the same arclength (from the raw branch when it has omega)
    if hasattr(branch, "omega"):
        Vr, Ar, _ = _raw_arrays(branch, quantity, measure, system)
        fr = arclength_features(Vr, Ar, np.asarray(branch.omega, float) / (2 * np.pi), n_dense,
                                V_scale=rb.V_scale, amp_scale=rb.amp_scale, kind="linear")[2]
        f = np.interp(s, grid, fr)
    else:
        f = np.full(s.size, np.nan)
    eV, eA = gen.standard_normal(int(k)), gen.standard_normal(int(k))
    V = Vt * (1.0 + noise * eV)
    A = At * (1.0 + noise * eA)
    params = dict(getattr(branch, "parameters", {}) or {})
    meta = {"noise": noise, "k": int(k), "s_range": [lo, hi], "quantity": quantity, "measure": measure,
            "truth": {key: params[key] for key in ("Kb2", "Kb3") if key in params}}
    src = f"pseudo data: {k} points on {getattr(branch, 'model', 'branch')} ({quantity}), {100 * noise:g} % noise"
    return PseudoData(V, np.abs(A), mu < 1.0, s, Vt, At, f, quantity, float(noise), src, meta)


def tr9_pseudo_data(dataset: int = 1, rng=None, *, k: int = 6, noise: float = 0.05, Kb2=None, Kb3=None,
                    harmonics: int = 12, hopf: int = 1, v_min: float = 150.0, v_max: float = 350.0,
                    stability: str = "hill", return_branch: bool = False, **continuation_options):
    """Thesis §6.5 pseudo data for the TR9 model: dataset 1 on the beta_1C amplitude, 2 on the tip deflection.

    Parameters default to thesis Table 6.2 (dataset 1: Kb2 = -31.32, Kb3 = 590.6; dataset 2:
    -20.04, 379.0); the branch is continued at ``harmonics`` from flutter onset number ``hopf``
    (0: the collective-flap onset at 273.8 m/s, 1 (default): the wing-chord whirl onset at
    296.2 m/s, whose subcritical branch carries the wide stable part; onsets are counted in
    ``[v_min, 450]`` m/s) over ``[v_min, v_max]``.  ``harmonics = 12`` by default: at H = 8 Hill's
    multipliers on the whirl branch are off near its Neimark-Sacker point (set 2: 335.1 m/s at
    H = 8 against 345.8 at H = 12 and ~346.6 m/s from time-domain monodromy), which would mislabel
    the stability of points there.
    Returns a :class:`PseudoData` (and the Branch with ``return_branch``).
    """
    from ..continuation import Continuation
    from ..linear import linear_analysis
    from ..models import get_model

    if dataset not in TR9_DATASETS:
        raise ParameterError(f"parameter 'dataset' must be 1 or 2, got {dataset!r}")
    quantity, kb2, kb3 = TR9_DATASETS[dataset]
    kb2 = kb2 if Kb2 is None else float(Kb2)
    kb3 = kb3 if Kb3 is None else float(Kb3)
    system = get_model("tr9", Kb2=kb2, Kb3=kb3)
    onsets = [c for c in linear_analysis(system, v_min, max(v_max, 450.0)).flutter if c.direction > 0]
    if not 0 <= hopf < len(onsets):
        raise ParameterError(f"flutter onset {hopf} does not exist ({len(onsets)} onsets in range)")
    opts = dict(v_min=v_min, v_max=v_max, amplitude_max=1.0)
    opts.update(continuation_options)
    br = Continuation(system, harmonics, stability, hopf=onsets[hopf], **opts).run()
    pd = arclength_pseudo_data(br, k=k, noise=noise, rng=rng, quantity=quantity, system=system)
    pd.meta.update({"dataset": dataset, "harmonics": harmonics, "hopf_V": onsets[hopf].V})
    return (pd, br) if return_branch else pd
