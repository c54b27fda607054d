"""Multi-output Kriging (thesis §4.2.4, Eqs. 4.8-4.11).

:class:`MultiOutputKriging` is a Gaussian-process regressor with a constant
(zero after standardisation) mean and ONE anisotropic Matérn covariance shared by
every output column:

* inputs are mapped to the unit box ``[0, 1]^d`` (from ``bounds`` if given,
  otherwise from the training minimum/maximum);
* each output column is standardised, ``z_j = (y_j - mean_j) / scale_j``;
* the kernel ``ConstantKernel * Matern(length_scale=(l_1..l_d), nu) + WhiteKernel``
  is fitted by :class:`sklearn.gaussian_process.GaussianProcessRegressor` on
  the standardised ``(n, p)`` target (sklearn sums the log marginal likelihood
  over the columns, so the hyperparameters are a compromise over all outputs);
* prediction uses a cached Cholesky factor: the mean is ``K_* alpha`` and the
  latent standard deviation ``sqrt(k_** - |L^-1 k_*|^2)`` is the same for all
  standardised outputs, so output ``j``'s std is that value times ``scale_j``.

The returned std is the *latent* (noise-free) standard deviation of the
surrogate, i.e. the epistemic uncertainty ``sigma_y`` of Eq. 4.8; it is close
to zero at the training inputs and grows away from them.  ``include_noise=True``
adds the fitted white-noise variance.

Missing outputs (NaN/inf, e.g. an amplitude a branch never reached) are handled
by ``nan_policy`` (output columns with fewer than two finite values are always
left out, and predicted as NaN):

``"drop"`` (default)
    rows with any non-finite output are left out of the fit (``n_dropped_``
    counts them).  Predictions are those of a GP trained on complete runs only.
``"impute"``
    hyperparameters are fitted on the largest complete block (complete rows, or
    the columns complete in every row, whichever holds more values); every
    missing entry is then replaced by the GP conditional mean given the rows
    where that column *is* observed, and the final GP is trained on the filled
    matrix.  The predictive std does not account for the imputation.
``"raise"``
    non-finite outputs raise :class:`~flutterlab.errors.ParameterError`.

Non-finite *inputs* always raise.
"""

from __future__ import annotations

import contextlib
import functools
import math
import warnings

import numpy as np
import scipy.sparse
from scipy import optimize
from scipy.linalg import cho_solve, cholesky, solve_triangular
from scipy.special import ndtr
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

from ..errors import ParameterError, ShapeError

__all__ = ["MultiOutputKriging", "StabilitySurrogate", "probability_stable", "rrms"]

_NAN_POLICIES = ("drop", "impute", "raise")
_CONTROLLER = None


def _blas_limit(n_threads):
    """Context limiting BLAS threads (process-wide) to ``n_threads``; None: no change.

    The matrices here (a few hundred rows) gain little from threading, while a
    multi-threaded BLAS on a busy machine loses an order of magnitude.
    """
    global _CONTROLLER
    if n_threads is None:
        return contextlib.nullcontext()
    try:
        if _CONTROLLER is None:
            from threadpoolctl import ThreadpoolController

            _CONTROLLER = ThreadpoolController()
        return _CONTROLLER.limit(limits=int(n_threads), user_api="blas")
    except Exception:  # pragma: no cover - threadpoolctl missing or failing
        return contextlib.nullcontext()


def _lbfgs(obj_func, initial_theta, bounds, maxiter=200):
    """Optimizer handed to sklearn: bounded L-BFGS-B with an iteration cap."""
    res = optimize.minimize(
        obj_func,
        initial_theta,
        method="L-BFGS-B",
        jac=True,
        bounds=bounds,
        options={"maxiter": int(maxiter), "ftol": 1e-9, "gtol": 1e-6},
    )
    return res.x, res.fun


def _matern_shape(d2, nu):
    """Matérn correlation f(r) and the factor g with dk/dlog(l_k) = c * g * D_k.

    ``d2`` is the squared scaled distance r^2 = sum_k D_k, D_k = (du_k / l_k)^2.
    """
    if nu == np.inf:
        f = np.exp(-0.5 * d2)
        return f, f
    r = np.sqrt(d2)
    if nu == 0.5:
        f = np.exp(-r)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(r > 0, f / np.where(r > 0, r, 1.0), 0.0)
        return f, g
    if nu == 1.5:
        t = math.sqrt(3.0) * r
        e = np.exp(-t)
        return (1.0 + t) * e, 3.0 * e
    t = math.sqrt(5.0) * r  # nu == 2.5
    e = np.exp(-t)
    return (1.0 + t + t * t / 3.0) * e, (5.0 / 3.0) * (1.0 + t) * e


class _SharedKernelGPR(GaussianProcessRegressor):
    """sklearn GPR whose multi-output log marginal likelihood costs O(n^3 + n^2 d), not O(n^2 p).

    For a target ``Z`` (n, p) sharing one kernel ``K``,
    ``log L = -1/2 tr(Z^T K^-1 Z) - p/2 log|K| - np/2 log(2 pi)`` and
    ``d log L / d theta_k = 1/2 tr((A A^T - p K^-1) dK/dtheta_k)``, ``A = K^-1 Z``.
    This is the value sklearn computes (the sum of the per-column likelihoods),
    but sklearn forms an (n, n, p) array for the gradient; here the outputs are
    summed first.  For the kernel ``C * Matern(nu in {0.5, 1.5, 2.5, inf}) + White``
    the covariance and its gradient are computed in closed form from cached
    pairwise differences; other kernels fall back to sklearn's kernel gradient.
    """

    def _fast_kernel(self, theta):
        k = self.kernel_
        try:
            nu = k.k1.k2.nu
            fast = (
                isinstance(k.k1.k1, ConstantKernel)
                and isinstance(k.k1.k2, Matern)
                and isinstance(k.k2, WhiteKernel)
                and nu in (0.5, 1.5, 2.5, np.inf)
                and len(k.hyperparameters) == 3
                and not any(h.fixed for h in k.hyperparameters)
            )
        except AttributeError:
            fast = False
        if not fast:
            return None
        X = self.X_train_
        cache = getattr(self, "_sqdiff_cache", None)
        if cache is None or cache[0] is not X:
            sq = (X[:, None, :] - X[None, :, :]) ** 2  # (n, n, d)
            cache = (X, np.ascontiguousarray(np.moveaxis(sq, 2, 0)))
            self._sqdiff_cache = cache
        sq = cache[1]
        d = sq.shape[0]
        if theta.size != d + 2:
            return None
        c = math.exp(theta[0])
        ls = np.exp(theta[1 : 1 + d])
        noise = math.exp(theta[-1])
        D = sq / (ls**2)[:, None, None]
        f, g = _matern_shape(D.sum(axis=0), nu)
        return c, noise, f, g, D

    def log_marginal_likelihood(self, theta=None, eval_gradient=False, clone_kernel=True):
        if theta is None:
            return super().log_marginal_likelihood(theta, eval_gradient, clone_kernel)
        theta = np.asarray(theta, dtype=float)
        parts = self._fast_kernel(theta)
        if parts is not None:
            c, noise, f, g, D = parts
            K = c * f
            K[np.diag_indices_from(K)] += noise
        else:
            kernel = self.kernel_.clone_with_theta(theta)
            if eval_gradient:
                K, K_grad = kernel(self.X_train_, eval_gradient=True)
            else:
                K = kernel(self.X_train_)
        K[np.diag_indices_from(K)] += self.alpha
        try:
            L = cholesky(K, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return (-np.inf, np.zeros_like(theta)) if eval_gradient else -np.inf
        y = self.y_train_
        if y.ndim == 1:
            y = y[:, None]
        n, p = y.shape
        A = cho_solve((L, True), y, check_finite=False)
        lml = -0.5 * float(np.sum(y * A)) - p * float(np.sum(np.log(np.diag(L)))) - 0.5 * n * p * np.log(2 * np.pi)
        if not eval_gradient:
            return lml
        Kinv = cho_solve((L, True), np.eye(n), check_finite=False)
        W = A @ A.T - p * Kinv
        if parts is None:
            return lml, 0.5 * np.einsum("ij,ijk->k", W, K_grad)
        grad = np.empty_like(theta)
        grad[0] = 0.5 * float(np.sum(W * (c * f)))
        Wg = W * (c * g)
        for k in range(D.shape[0]):
            grad[1 + k] = 0.5 * float(np.sum(Wg * D[k]))
        grad[-1] = 0.5 * noise * float(np.trace(W))
        return lml, grad


def rrms(y_true, y_pred) -> float:
    """Relative root-mean-square error over all finite entries.

    ``RRMS = sqrt( sum (y_pred - y_true)^2 / sum y_true^2 )``, the sums running
    over every run and output where both values are finite (a fraction: 0.01 is
    1 %).  Returns NaN if there is no finite pair.
    """
    yt = np.asarray(y_true, dtype=float)
    yp = np.asarray(y_pred, dtype=float)
    if yt.shape != yp.shape:
        raise ShapeError(f"y_true and y_pred must have the same shape, got {yt.shape} and {yp.shape}")
    ok = np.isfinite(yt) & np.isfinite(yp)
    if not np.any(ok):
        return float("nan")
    den = float(np.sum(yt[ok] ** 2))
    num = float(np.sum((yp[ok] - yt[ok]) ** 2))
    if den == 0.0:
        return 0.0 if num == 0.0 else float("inf")
    return math.sqrt(num / den)


def probability_stable(mean, std, threshold: float = 1.0):
    """Probability that the largest Floquet multiplier modulus is below ``threshold``.

    ``P = Phi((threshold - mean) / std)`` element-wise, Phi the standard normal
    CDF.  Where ``std == 0`` the result is 1 if ``mean < threshold``, 0 if
    ``mean > threshold`` and 0.5 at equality; NaN means stay NaN.
    """
    m = np.asarray(mean, dtype=float)
    s = np.asarray(std, dtype=float)
    m, s = np.broadcast_arrays(m, s)
    if np.any(s < 0):
        raise ParameterError("parameter 'std' must be non-negative")
    d = threshold - m
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(s > 0, d / np.where(s > 0, s, 1.0), np.sign(d) * np.inf)
    p = ndtr(z)
    p = np.where((s == 0) & (d == 0), 0.5, p)
    p = np.where(np.isnan(m) | np.isnan(s), np.nan, p)
    return p if p.ndim else float(p)


class MultiOutputKriging(RegressorMixin, BaseEstimator):
    """Kriging surrogate with one shared anisotropic Matérn kernel for p outputs.

    Parameters
    ----------
    length_scale_bounds : (float, float)
        Bounds of every length scale, in unit-box input coordinates.
    nu : float
        Matérn smoothness (0.5, 1.5, 2.5 are the cheap closed forms; inf = RBF).
    n_restarts : int
        Extra optimizer starts from log-uniform random hyperparameters.
    length_scale_init : float or sequence or None
        Initial length scales (unit-box units); ``None`` -> 0.3 in every dimension.
    noise_bounds : (float, float)
        Bounds of the white-noise variance (standardised units); the noise also
        regularises the Cholesky factorisation.
    constant_bounds : (float, float)
        Bounds of the signal variance (standardised units).
    bounds : array (2, d) or None
        Input box mapped to the unit box; ``None`` -> training min/max.
    nan_policy : {"drop", "impute", "raise"}
        Treatment of non-finite outputs (see module docstring).
    max_opt_points : int or None
        The hyperparameters are optimised on at most this many training rows
        (a random subset, seeded by ``random_state``) to keep fits of large
        designs fast; the final factorisation always uses every row.
    max_iter : int
        Iteration cap of each L-BFGS-B run.
    include_noise : bool
        Add the fitted white-noise variance to the predictive variance.
    random_state : int, Generator or None
        Seed of the restarts and of the optimisation subset.
    blas_threads : int or None
        BLAS threads used inside ``fit``/``predict`` (default 1: several times
        faster than a threaded BLAS when the cores are shared with other work,
        e.g. executor workers); None keeps the library setting.  The limit is
        process-wide while a call runs.

    Attributes (after ``fit``)
    --------------------------
    kernel_ : the fitted sklearn kernel; length_scale_ (d,), noise_level_,
    constant_value_; X_lower_, X_range_ (d,); y_mean_, y_scale_ (p,, NaN for
    left-out columns); output_mask_ (p,) columns used;
    n_features_in_, n_outputs_, n_train_, n_dropped_; log_marginal_likelihood_.
    """

    def __init__(
        self,
        length_scale_bounds=(1e-2, 1e2),
        nu: float = 2.5,
        n_restarts: int = 0,
        length_scale_init=None,
        noise_bounds=(1e-8, 1e-1),
        constant_bounds=(1e-3, 1e3),
        bounds=None,
        nan_policy: str = "drop",
        max_opt_points: int | None = 300,
        max_iter: int = 200,
        include_noise: bool = False,
        random_state=None,
        blas_threads: int | None = 1,
    ):
        self.length_scale_bounds = length_scale_bounds
        self.nu = nu
        self.n_restarts = n_restarts
        self.length_scale_init = length_scale_init
        self.noise_bounds = noise_bounds
        self.constant_bounds = constant_bounds
        self.bounds = bounds
        self.nan_policy = nan_policy
        self.max_opt_points = max_opt_points
        self.max_iter = max_iter
        self.include_noise = include_noise
        self.random_state = random_state
        self.blas_threads = blas_threads

    def __sklearn_tags__(self):
        # several output columns; non-finite outputs are handled by nan_policy
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags

    # ------------------------------------------------------------------ helpers
    def _check_params(self, d):
        if self.nan_policy not in _NAN_POLICIES:
            raise ParameterError(f"parameter 'nan_policy' must be one of {_NAN_POLICIES}, got {self.nan_policy!r}")
        if not (isinstance(self.n_restarts, (int, np.integer)) and self.n_restarts >= 0):
            raise ParameterError(f"parameter 'n_restarts' must be a non-negative integer, got {self.n_restarts!r}")
        if not (self.nu > 0):
            raise ParameterError(f"parameter 'nu' must be positive, got {self.nu!r}")
        lo, hi = self.length_scale_bounds
        if not (0 < lo < hi):
            raise ParameterError(f"parameter 'length_scale_bounds' must satisfy 0 < low < high, got {self.length_scale_bounds!r}")
        if self.length_scale_init is None:
            ls0 = np.full(d, 0.3)
        else:
            ls0 = np.broadcast_to(np.asarray(self.length_scale_init, dtype=float), (d,)).copy()
        return np.clip(ls0, lo, hi)

    def _seed(self):
        rs = self.random_state
        if isinstance(rs, np.random.Generator):
            return int(rs.integers(0, 2**31 - 1))
        return rs

    @staticmethod
    def _as_2d(X, name):
        if X is None:
            raise ParameterError(f"{name} is None (this estimator requires y to be passed, but the target y is None)")
        if scipy.sparse.issparse(X):
            raise TypeError(f"sparse input is not supported for {name}: pass a dense array (e.g. X.toarray())")
        A = np.asarray(X)
        if A.dtype.kind == "c":
            raise ParameterError(f"Complex data not supported ({name})")
        A = np.asarray(A, dtype=float)
        if A.ndim == 1:
            A = A[:, None]
        if A.ndim != 2:
            raise ShapeError(f"{name} must be 1-D or 2-D, got shape {A.shape}")
        return A

    def _to_unit(self, X):
        return (X - self.X_lower_) / self.X_range_

    def _make_kernel(self, ls0):
        return ConstantKernel(1.0, tuple(self.constant_bounds)) * Matern(
            length_scale=ls0, length_scale_bounds=tuple(self.length_scale_bounds), nu=self.nu
        ) + WhiteKernel(noise_level=max(1e-6, self.noise_bounds[0]), noise_level_bounds=tuple(self.noise_bounds))

    def _optimise(self, U, Z, ls0, rng_seed):
        """Fit hyperparameters with sklearn's GPR on standardised data; return fitted kernel."""
        gp = _SharedKernelGPR(
            kernel=self._make_kernel(ls0),
            alpha=1e-10,
            optimizer=functools.partial(_lbfgs, maxiter=self.max_iter),
            n_restarts_optimizer=int(self.n_restarts),
            normalize_y=False,
            copy_X_train=False,
            random_state=rng_seed,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gp.fit(U, Z)
        return gp.kernel_, float(gp.log_marginal_likelihood_value_)

    @staticmethod
    def _factor(kernel, U, Z):
        """Cholesky of K(U,U); return (L, alpha) with alpha = K^-1 Z."""
        K = kernel(U)
        K[np.diag_indices_from(K)] += 1e-10
        try:
            L = cholesky(K, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            K[np.diag_indices_from(K)] += 1e-8 * np.trace(K) / K.shape[0]
            L = cholesky(K, lower=True, check_finite=False)
        alpha = cho_solve((L, True), Z, check_finite=False)
        return L, alpha

    # ---------------------------------------------------------------- interface
    def fit(self, X, Y):
        """Fit to inputs ``X`` (n, d) and outputs ``Y`` (n, p) or (n,); return self."""
        with _blas_limit(self.blas_threads):
            return self._fit(X, Y)

    def _fit(self, X, Y):
        X = self._as_2d(X, "X")
        Y_in = self._as_2d(Y, "Y") if Y is None else np.asarray(Y, dtype=float)
        self._y_1d = Y_in.ndim == 1
        Y = self._as_2d(Y_in, "Y")
        n, d = X.shape
        if Y.shape[0] != n:
            raise ShapeError(f"X and Y must have the same number of rows, got {n} and {Y.shape[0]}")
        if not np.all(np.isfinite(X)):
            raise ParameterError("training inputs X must be finite (X contains NaN or inf)")
        if n < 2:
            raise ParameterError(f"need at least 2 training runs, got n_samples = {n}")
        ls0 = self._check_params(d)
        finite = np.isfinite(Y)
        if self.nan_policy == "raise" and not finite.all():
            raise ParameterError("training outputs Y contain non-finite values (nan_policy='raise')")
        # Output columns with fewer than 2 finite values (e.g. an amplitude no
        # run reached) are left out; their predictions are NaN.
        p_all = Y.shape[1]
        col_ok = finite.sum(axis=0) >= 2
        if not col_ok.any():
            raise ParameterError("no output column has at least 2 finite training values")
        self.output_mask_ = col_ok
        Y, finite = Y[:, col_ok], finite[:, col_ok]

        # Input box.
        if self.bounds is not None:
            b = np.asarray(self.bounds, dtype=float)
            if b.shape != (2, d):
                raise ShapeError(f"parameter 'bounds' must have shape (2, {d}), got {b.shape}")
            lower, upper = b[0], b[1]
        else:
            lower, upper = X.min(axis=0), X.max(axis=0)
        rng_ = upper - lower
        rng_ = np.where(rng_ > 0, rng_, 1.0)
        self.X_lower_, self.X_range_ = lower, rng_
        self.n_features_in_ = d
        self.n_outputs_ = p_all

        rows_ok = finite.all(axis=1)
        if self.nan_policy == "drop":
            keep = rows_ok
            X, Y = X[keep], Y[keep]
            finite = finite[keep]
            self.n_dropped_ = int(n - keep.sum())
        else:
            self.n_dropped_ = 0
        if X.shape[0] < 2:
            raise ParameterError(
                f"need at least 2 training runs with finite outputs, got {X.shape[0]} (of {n})"
            )

        # Per-column standardisation over the finite entries.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mu = np.nanmean(np.where(finite, Y, np.nan), axis=0)
            sd = np.nanstd(np.where(finite, Y, np.nan), axis=0)
        sd = np.where(np.isfinite(sd) & (sd > 0), sd, 1.0)
        self._mu, self._sd = mu, sd
        self.y_mean_ = np.full(p_all, np.nan)
        self.y_scale_ = np.full(p_all, np.nan)
        self.y_mean_[col_ok], self.y_scale_[col_ok] = mu, sd
        U = self._to_unit(X)
        Z = np.where(finite, (Y - mu) / sd, 0.0)

        seed = self._seed()
        rs = np.random.default_rng(seed)

        # Block on which hyperparameters are optimised.
        if finite.all():
            rows, cols = np.arange(U.shape[0]), np.arange(Z.shape[1])
        else:
            r_ok = np.flatnonzero(finite.all(axis=1))
            c_ok = np.flatnonzero(finite.all(axis=0))
            if r_ok.size * Z.shape[1] >= c_ok.size * U.shape[0] and r_ok.size >= 2:
                rows, cols = r_ok, np.arange(Z.shape[1])
            elif c_ok.size:
                rows, cols = np.arange(U.shape[0]), c_ok
            else:
                raise ParameterError(
                    "nan_policy='impute' needs at least 2 complete runs or one output column complete in every run"
                )
        if self.max_opt_points is not None and rows.size > int(self.max_opt_points):
            rows = np.sort(rs.choice(rows, size=int(self.max_opt_points), replace=False))
        kernel, lml = self._optimise(U[rows], Z[np.ix_(rows, cols)], ls0, seed)

        if not finite.all():  # impute missing entries column-group by column-group
            patterns = {}
            for j in range(Z.shape[1]):
                patterns.setdefault(finite[:, j].tobytes(), []).append(j)
            for key, cols_j in patterns.items():
                obs = np.frombuffer(key, dtype=bool)
                if obs.all():
                    continue
                L_o, a_o = self._factor(kernel, U[obs], Z[np.ix_(obs, cols_j)])
                Ks = kernel.k1(U[~obs], U[obs])
                Z[np.ix_(~obs, cols_j)] = Ks @ a_o

        self.kernel_ = kernel
        self.log_marginal_likelihood_ = lml
        self._signal = kernel.k1  # ConstantKernel * Matern, used for cross-covariances
        self.constant_value_ = float(kernel.k1.k1.constant_value)
        self.length_scale_ = np.atleast_1d(np.asarray(kernel.k1.k2.length_scale, dtype=float))
        self.noise_level_ = float(kernel.k2.noise_level)
        L, alpha = self._factor(kernel, U, Z)
        self.U_train_ = U
        self.alpha_ = alpha
        self.L_ = L
        self._Linv = solve_triangular(L, np.eye(L.shape[0]), lower=True, check_finite=False)
        self.n_train_ = U.shape[0]
        return self

    def _check_fitted(self):
        if not hasattr(self, "alpha_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this MultiOutputKriging is not fitted yet; call fit(X, Y) first")

    def predict(self, X, return_std: bool = False):
        """Predict at ``X`` (m, d).

        Returns the mean (m, p) in original output units and, with
        ``return_std=True``, the std (m, p): the shared latent GP std times each
        output's scale.  A 1-D training ``Y`` gives 1-D (m,) results.
        """
        self._check_fitted()
        with _blas_limit(self.blas_threads):
            return self._predict(X, return_std)

    def _predict(self, X, return_std):
        X = self._as_2d(X, "X")
        if X.shape[1] != self.n_features_in_:
            if self.n_features_in_ == 1 and X.shape[0] == 1:
                X = X.T
            else:
                raise ShapeError(f"X has {X.shape[1]} features, but {type(self).__name__} is expecting "
                                 f"{self.n_features_in_} features as input (Reshape your data to (m, "
                                 f"{self.n_features_in_}))")
        if not np.all(np.isfinite(X)):
            raise ParameterError("prediction inputs X must be finite (X contains NaN or inf)")
        U = self._to_unit(X)
        Ks = _matern_cross(U, self.U_train_, self.constant_value_, self.length_scale_, self.nu)  # (m, n)
        mean = (Ks @ self.alpha_) * self._sd + self._mu
        full = not self.output_mask_.all()
        if full:
            m_full = np.full((mean.shape[0], self.n_outputs_), np.nan)
            m_full[:, self.output_mask_] = mean
            mean = m_full
        if not return_std:
            return mean[:, 0] if self._y_1d else mean
        V = Ks @ self._Linv.T  # rows: L^-1 k_*
        var = self.constant_value_ - np.einsum("ij,ij->i", V, V)
        if self.include_noise:
            var = var + self.noise_level_
        std0 = np.sqrt(np.maximum(var, 0.0))
        std = std0[:, None] * self.y_scale_  # NaN in left-out columns
        if self._y_1d:
            return mean[:, 0], std[:, 0]
        return mean, std

    def predictive_std(self, X):
        """Shared latent std in standardised units, shape (m,)."""
        _, std = self.predict(X, return_std=True)
        j = int(np.flatnonzero(self.output_mask_)[0])
        s = std if std.ndim == 1 else std[:, j]
        return s / self.y_scale_[j]


def _matern_cross(A, B, constant, length_scale, nu):
    """``constant * Matern_nu(|A - B| / length_scale)`` for row sets A (m, d), B (n, d)."""
    if nu not in (0.5, 1.5, 2.5, np.inf):
        k = ConstantKernel(constant, "fixed") * Matern(length_scale=length_scale, length_scale_bounds="fixed", nu=nu)
        return k(A, B)
    a = A / length_scale
    b = B / length_scale
    d2 = a @ b.T
    d2 *= -2.0
    d2 += (a * a).sum(axis=1)[:, None]
    d2 += (b * b).sum(axis=1)[None, :]
    np.maximum(d2, 0.0, out=d2)
    if nu == np.inf:
        d2 *= -0.5
        np.exp(d2, out=d2)
        d2 *= constant
        return d2
    r = np.sqrt(d2, out=d2)
    if nu == 0.5:
        r *= -1.0
        np.exp(r, out=r)
        r *= constant
        return r
    r *= math.sqrt(3.0) if nu == 1.5 else math.sqrt(5.0)
    e = np.exp(-r)
    if nu == 1.5:
        poly = r
        poly += 1.0
    else:  # 1 + r + r^2 / 3
        poly = r * (r * (1.0 / 3.0) + 1.0)
        poly += 1.0
    poly *= e
    poly *= constant
    return poly


class StabilitySurrogate(MultiOutputKriging):
    """Kriging of the largest Floquet multiplier modulus ``mu_max`` along a feature grid.

    Same fit/predict as :class:`MultiOutputKriging` (outputs: mu_max at each grid
    point); :meth:`predict_proba_stable` gives ``Phi((1 - mean) / std)``.
    """

    def predict_proba_stable(self, X, threshold: float = 1.0):
        """``P(mu_max < threshold)`` at inputs ``X`` (n, d), from the predictive mean and std."""
        mean, std = self.predict(X, return_std=True)
        return probability_stable(mean, std, threshold)
