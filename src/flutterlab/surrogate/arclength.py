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

The curve likelihood that compares observations with a predicted curve
(:class:`flutterlab.identify.model.CurveLikelihood`) and the pseudo data along a branch
(:mod:`flutterlab.identify.pseudo`) belong to the identification; this module depends on nothing
above :mod:`flutterlab.surrogate`.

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
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import ParameterError, ShapeError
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
    "branch_arrays",
]

#: name of the derived quantity "wing-tip vertical deflection" ``y_Tw * q1`` (m)
TIP_DEFLECTION = "tip_deflection"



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


def branch_arrays(branch, quantity, measure="amp", system=None):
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
    V, amp, mu = clip_branch(*branch_arrays(branch, quantity, measure, system), v_range=v_range, amp_max=amp_max)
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
    raw = [clip_branch(*branch_arrays(b, quantity, measure, system), v_range=v_range, amp_max=amp_max) for b in branches]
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


def interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.interp(x, xp, row)`` for every row of ``fp`` (q, len(xp)) at once, the same numbers bit for bit.

    ``xp`` increasing.  numpy's rule element by element: below ``xp[0]`` the first value, above ``xp[-1]``
    (and at it) the last, else ``slope * (x - xp[j]) + fp[j]`` on the interval ``xp[j] <= x < xp[j+1]``,
    with the other end point's form where that is NaN, and ``fp[j]`` where both are NaN and the two values
    are equal (infinite values).  One row at a time this was 720 000 calls of np.interp in a TR9 PIDB run."""
    x = np.asarray(x, dtype=float)
    xp = np.asarray(xp, dtype=float)
    fp = np.atleast_2d(np.asarray(fp, dtype=float))
    n = xp.size
    if n == 1:
        return np.repeat(fp[:, :1], x.size, axis=1)
    j = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, n - 2)  # xp[j] <= x < xp[j+1]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        slope = (fp[:, j + 1] - fp[:, j]) / (xp[j + 1] - xp[j])
        out = slope * (x - xp[j]) + fp[:, j]
        bad = np.isnan(out)
        if bad.any():
            other = slope * (x - xp[j + 1]) + fp[:, j + 1]
            out = np.where(bad, other, out)
            same = np.isnan(out) & (fp[:, j] == fp[:, j + 1])
            out = np.where(same, fp[:, j], out)
    out = np.where(x >= xp[-1], fp[:, -1:], out)
    out = np.where(x < xp[0], fp[:, :1], out)
    return out


_REFINEMENT_MAPS: dict = {}


def _refinement_maps(s: np.ndarray, n_fine: int) -> tuple[np.ndarray, np.ndarray]:
    """The not-a-knot cubic spline and the linear interpolation from the grid ``s`` (g,) to ``n_fine`` equally
    spaced points of [0, 1], as ``(g, n_fine)`` matrices: both are linear in the data, so the refinement of q
    curves is one product ``(q, g) @ (g, n_fine)`` (a TR9 PIDB run refined 290 000 curves; the spline
    and np.interp row by row cost 38 ms per 2000 curves, the products 3 ms; they agree to rounding, tested).
    The spline map is None below 4 grid points (the refinement interpolates linearly there).  Kept for the
    last few grids."""
    key = (s.tobytes(), n_fine)
    maps = _REFINEMENT_MAPS.get(key)
    if maps is None:
        t = np.linspace(0.0, 1.0, n_fine)
        eye = np.eye(s.size)
        W_cub = np.ascontiguousarray(CubicSpline(s, eye, axis=1, bc_type="not-a-knot")(t)) if s.size >= 4 else None
        maps = (W_cub, np.ascontiguousarray(interp_rows(t, s, eye)))
        if len(_REFINEMENT_MAPS) >= 8:
            _REFINEMENT_MAPS.pop(next(iter(_REFINEMENT_MAPS)))
        _REFINEMENT_MAPS[key] = maps
    return maps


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

    def refine(self, n_fine: int, mu: bool = True) -> "ArclengthPrediction":
        """The same curves on ``n_fine`` equally spaced s: cubic spline of the means, linear stds/probabilities.

        ``mu=False`` leaves ``mu_max`` and ``mu_std`` out (None): a likelihood that reads V, amplitude, their
        stds and P(stable) only saves a quarter of the work."""
        t = np.linspace(0.0, 1.0, int(n_fine))
        W_cub, W_lin = _refinement_maps(self.s, int(n_fine))

        def cub(y):
            if W_cub is None or not np.all(np.isfinite(y)):
                return interp_rows(t, self.s, y)
            return y @ W_cub

        def lin(y):
            return y @ W_lin if np.all(np.isfinite(y)) else interp_rows(t, self.s, y)

        mu_max = np.exp(cub(np.log(np.maximum(self.mu_max, 1e-300)))) if mu else None
        return ArclengthPrediction(t, cub(self.V), cub(self.amp), mu_max, lin(self.V_std), lin(self.amp_std),
                                   lin(self.mu_std) if mu else None, np.clip(lin(self.p_stable), 0.0, 1.0))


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
        self.n_raw_ = np.array([branch_arrays(b, self.quantity, self.measure, system)[0].size for b in branches])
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
