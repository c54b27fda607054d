"""Prior distributions over a ``d``-dimensional parameter vector.

Every prior has the same small interface (the samplers use nothing else):

``dim``                 number of parameters ``d``
``names``               parameter names (tuple of str; ``theta0, theta1, ...`` by default)
``sample(n, rng)``      ``(n, d)`` array of independent draws
``logpdf(theta)``       ``(n, d) -> (n,)`` normalised log density, ``-inf`` outside the support
``contains(theta)``     ``(n, d) -> (n,)`` bool, inside the support
``mean()``, ``cov()``   moments (used to scale first proposals)

:class:`Uniform` is the box prior of the thesis (Section 4.5: "prior distributions are uniform
between the stated bounds"); :class:`Gaussian` a multivariate normal; :class:`SamplePrior` a
Gaussian-kernel mixture built from (weighted) samples, optionally truncated to a box, so that one
identification's posterior can be the next one's prior (SDB/IDB/PIDB iterations).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..errors import ParameterError, ShapeError
from ._common import as_rng, weighted_mean_cov

__all__ = ["Prior", "Uniform", "Gaussian", "SamplePrior", "as_2d"]


def as_2d(theta, dim: int, name: str = "theta") -> np.ndarray:
    """``theta`` as a float ``(n, dim)`` array; a single ``(dim,)`` vector becomes one row."""
    arr = np.asarray(theta, dtype=float)
    if arr.ndim == 1 and arr.size == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ShapeError(f"{name} must have shape (n, {dim}), got {np.shape(theta)}")
    return arr


def _names(names, dim: int) -> tuple[str, ...]:
    if names is None:
        return tuple(f"theta{i}" for i in range(dim))
    names = tuple(str(s) for s in names)
    if len(names) != dim:
        raise ShapeError(f"names must have {dim} entries (one per parameter), got {len(names)}")
    if len(set(names)) != dim:
        raise ParameterError(f"names must be distinct, got {names}")
    return names


def _vector(name: str, value) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1:
        raise ShapeError(f"{name} must be a vector, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"parameter {name!r} must be finite, got {arr.tolist()}")
    return arr


class Prior:
    """Base class: subclasses set ``dim`` and ``names`` and implement the methods below."""

    dim: int
    names: tuple[str, ...]

    def sample(self, n: int, rng=None) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def logpdf(self, theta) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def contains(self, theta) -> np.ndarray:
        return np.isfinite(self.logpdf(theta))

    def mean(self) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def cov(self) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def _check_n(self, n) -> int:
        try:
            iv = int(n)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"parameter 'n' must be a non-negative integer, got {n!r}") from exc
        if iv != n or iv < 0:
            raise ParameterError(f"parameter 'n' must be a non-negative integer, got {n!r}")
        return iv


class Uniform(Prior):
    """Uniform distribution on the box ``lower <= theta <= upper`` (bounds included).

    Parameters
    ----------
    lower, upper
        Sequences of length ``d``; finite, with ``lower < upper`` component-wise
        (else :class:`ParameterError`).
    names
        Optional parameter names.
    """

    def __init__(self, lower: Sequence[float], upper: Sequence[float], names: Sequence[str] | None = None):
        lo = _vector("lower", lower)
        hi = _vector("upper", upper)
        if lo.shape != hi.shape:
            raise ShapeError(f"lower and upper must have the same length, got {lo.size} and {hi.size}")
        bad = np.nonzero(~(lo < hi))[0]
        if bad.size:
            i = int(bad[0])
            raise ParameterError(
                f"Uniform prior needs lower < upper; parameter {i} has lower={lo[i]!r}, upper={hi[i]!r}")
        self.lower = lo
        self.upper = hi
        self.dim = lo.size
        self.names = _names(names, self.dim)
        self._logvol = float(np.sum(np.log(hi - lo)))

    def __repr__(self) -> str:
        return f"Uniform(lower={self.lower.tolist()}, upper={self.upper.tolist()}, names={list(self.names)})"

    @property
    def log_volume(self) -> float:
        return self._logvol

    def sample(self, n: int, rng=None) -> np.ndarray:
        n = self._check_n(n)
        rng = as_rng(rng)
        return self.lower + (self.upper - self.lower) * rng.random((n, self.dim))

    def contains(self, theta) -> np.ndarray:
        t = as_2d(theta, self.dim)
        return np.all((t >= self.lower) & (t <= self.upper), axis=1)

    def logpdf(self, theta) -> np.ndarray:
        inside = self.contains(theta)
        return np.where(inside, -self._logvol, -np.inf)

    def mean(self) -> np.ndarray:
        return 0.5 * (self.lower + self.upper)

    def cov(self) -> np.ndarray:
        return np.diag((self.upper - self.lower) ** 2 / 12.0)

    def to_dict(self) -> dict:
        return {"type": "Uniform", "lower": self.lower.tolist(), "upper": self.upper.tolist(),
                "names": list(self.names)}


class Gaussian(Prior):
    """Multivariate normal ``N(mean, cov)``; ``cov`` symmetric positive definite (else ParameterError)."""

    def __init__(self, mean: Sequence[float], cov, names: Sequence[str] | None = None):
        mu = _vector("mean", mean)
        c = np.asarray(cov, dtype=float)
        d = mu.size
        if c.ndim == 1 and c.size == d:
            c = np.diag(c)
        if c.shape != (d, d):
            raise ShapeError(f"cov must have shape ({d}, {d}) (or ({d},) for a diagonal), got {np.shape(cov)}")
        if not np.all(np.isfinite(c)):
            raise ParameterError("parameter 'cov' must be finite")
        if not np.allclose(c, c.T, rtol=1e-10, atol=1e-14 * np.max(np.abs(c))):
            raise ParameterError("parameter 'cov' must be symmetric")
        try:
            L = np.linalg.cholesky(c)
        except np.linalg.LinAlgError as exc:
            raise ParameterError("parameter 'cov' must be positive definite") from exc
        self._mean = mu
        self._cov = c
        self._chol = L
        self.dim = d
        self.names = _names(names, d)
        self._logdet = 2.0 * float(np.sum(np.log(np.diag(L))))

    def __repr__(self) -> str:
        return f"Gaussian(mean={self._mean.tolist()}, cov={self._cov.tolist()})"

    def sample(self, n: int, rng=None) -> np.ndarray:
        n = self._check_n(n)
        rng = as_rng(rng)
        return self._mean + rng.standard_normal((n, self.dim)) @ self._chol.T

    def logpdf(self, theta) -> np.ndarray:
        t = as_2d(theta, self.dim)
        z = np.linalg.solve(self._chol, (t - self._mean).T)
        return -0.5 * np.sum(z * z, axis=0) - 0.5 * self._logdet - 0.5 * self.dim * math.log(2 * math.pi)

    def contains(self, theta) -> np.ndarray:
        t = as_2d(theta, self.dim)
        return np.all(np.isfinite(t), axis=1)

    def mean(self) -> np.ndarray:
        return self._mean.copy()

    def cov(self) -> np.ndarray:
        return self._cov.copy()


class SamplePrior(Prior):
    """A prior made from (weighted) samples: a Gaussian-kernel mixture (kernel density estimate).

    ``p(theta) = sum_i w_i N(theta; x_i, H)`` with bandwidth matrix ``H = h^2 * Cov_w(x)`` and
    normalised weights ``w_i``.  ``bandwidth`` is ``"scott"`` (``h = n_eff^(-1/(d+4))``),
    ``"silverman"`` (``h = (n_eff (d+2)/4)^(-1/(d+4))``) or a positive number ``h``.
    ``n_eff`` is the Kish effective sample size of the weights.

    With ``support`` (a :class:`Uniform` box, typically the previous prior) the mixture is truncated
    to the box: draws outside are rejected and ``logpdf`` is renormalised by the mixture mass inside
    the box.  That mass is estimated once by Monte Carlo with ``n_mass`` draws from a fixed seed
    (relative error about ``sqrt((1-m)/(m n_mass))``, i.e. < 1e-3 for ``m > 0.5`` and the default),
    so repeated use is deterministic.

    To keep ``logpdf`` cheap the mixture keeps at most ``max_components`` kernels (a systematic
    resample of the samples when there are more, which changes the density by far less than the
    kernel width).
    """

    def __init__(self, samples, weights=None, bandwidth="scott", *, support: Uniform | None = None,
                 names: Sequence[str] | None = None, max_components: int = 2000, n_mass: int = 200_000):
        x = np.asarray(samples, dtype=float)
        if x.ndim != 2 or x.shape[0] < 2:
            raise ShapeError(f"samples must have shape (n, d) with n >= 2, got {np.shape(samples)}")
        if not np.all(np.isfinite(x)):
            raise ParameterError("samples must be finite")
        n, d = x.shape
        if weights is None:
            w = np.full(n, 1.0 / n)
        else:
            w = np.asarray(weights, dtype=float)
            if w.shape != (n,):
                raise ShapeError(f"weights must have shape ({n},), got {w.shape}")
            if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                raise ParameterError("weights must be finite, non-negative and not all zero")
            w = w / w.sum()
            x, w = x[w > 0], w[w > 0]
            if x.shape[0] < 2:
                raise ParameterError("weights must give at least two samples a positive weight")
        n, d = x.shape
        n_eff = float(1.0 / np.sum(w * w))
        if isinstance(bandwidth, str):
            if bandwidth == "scott":
                h = n_eff ** (-1.0 / (d + 4))
            elif bandwidth == "silverman":
                h = (n_eff * (d + 2) / 4.0) ** (-1.0 / (d + 4))
            else:
                raise ParameterError(f"bandwidth must be 'scott', 'silverman' or a positive number, got {bandwidth!r}")
        else:
            try:
                h = float(bandwidth)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"bandwidth must be 'scott', 'silverman' or a positive number, got {bandwidth!r}") from exc
            if not (math.isfinite(h) and h > 0):
                raise ParameterError(f"bandwidth must be positive and finite, got {bandwidth!r}")
        _, cov = weighted_mean_cov(x, w)
        scale = np.sqrt(np.maximum(np.diag(cov), 0.0))
        floor = 1e-12 * max(1.0, float(np.max(np.abs(x))))
        cov = cov + np.diag(np.maximum(1e-10 * scale ** 2, floor ** 2))
        self.dim = d
        self.names = _names(names, d)
        self.bandwidth = h
        self.support = support
        if support is not None and support.dim != d:
            raise ShapeError(f"support has dimension {support.dim}, samples have {d}")
        if n > max_components:
            keep_rng = np.random.default_rng(20240611)
            c = np.cumsum(w)
            c /= c[-1]
            idx = np.minimum(np.searchsorted(c, (keep_rng.random() + np.arange(max_components)) / max_components,
                                             side="right"), n - 1)
            uniq, counts = np.unique(idx, return_counts=True)
            x, w = x[uniq], counts / counts.sum()
        self._centres = x
        self._logw = np.log(w)
        self._H = h * h * cov
        self._chol = np.linalg.cholesky(self._H)
        self._logdet = 2.0 * float(np.sum(np.log(np.diag(self._chol))))
        self._data_mean, self._data_cov = weighted_mean_cov(x, w)
        self._log_mass = 0.0
        if support is not None:
            rng = np.random.default_rng(987654321)
            draws = self._sample_untruncated(n_mass, rng)
            m = float(np.mean(support.contains(draws)))
            if m <= 0:
                raise ParameterError("the sample mixture puts no mass inside the support box")
            self._log_mass = math.log(m)

    def _sample_untruncated(self, n: int, rng: np.random.Generator) -> np.ndarray:
        w = np.exp(self._logw)
        idx = rng.choice(w.size, size=n, p=w / w.sum())
        return self._centres[idx] + rng.standard_normal((n, self.dim)) @ self._chol.T

    def sample(self, n: int, rng=None) -> np.ndarray:
        n = self._check_n(n)
        rng = as_rng(rng)
        if self.support is None:
            return self._sample_untruncated(n, rng)
        out = np.empty((0, self.dim))
        need = n
        for _ in range(1000):
            m = int(math.ceil(need / math.exp(self._log_mass) * 1.1)) + 8
            draws = self._sample_untruncated(m, rng)
            draws = draws[self.support.contains(draws)]
            out = np.vstack([out, draws[:need]])
            need = n - out.shape[0]
            if need <= 0:
                break
        return out

    def logpdf(self, theta) -> np.ndarray:
        t = as_2d(theta, self.dim)
        out = np.empty(t.shape[0])
        Linv = np.linalg.inv(self._chol)
        zc = self._centres @ Linv.T
        const = -0.5 * self._logdet - 0.5 * self.dim * math.log(2 * math.pi)
        chunk = max(1, 500_000 // max(1, zc.shape[0]))
        cn = np.sum(zc * zc, axis=1) - 2.0 * self._logw
        for s in range(0, t.shape[0], chunk):
            zt = t[s:s + chunk] @ Linv.T
            a = zt @ zc.T
            a *= 2.0
            a -= np.sum(zt * zt, axis=1)[:, None]
            a -= cn[None, :]
            a *= 0.5  # a = logw - d2 / 2 (d2 = squared Mahalanobis distance to each centre)
            np.minimum(a, self._logw[None, :], out=a)
            mx = np.max(a, axis=1)
            a -= mx[:, None]
            np.exp(a, out=a)
            out[s:s + chunk] = np.log(np.sum(a, axis=1)) + mx + const
        out -= self._log_mass
        if self.support is not None:
            out[~self.support.contains(t)] = -np.inf
        return out

    def contains(self, theta) -> np.ndarray:
        t = as_2d(theta, self.dim)
        if self.support is None:
            return np.all(np.isfinite(t), axis=1)
        return self.support.contains(t)

    def mean(self) -> np.ndarray:
        return self._data_mean.copy()

    def cov(self) -> np.ndarray:
        return self._data_cov + self._H
