"""Likelihood helpers: the Gaussian error likelihood of thesis Eq 4.3 and a vectoriser.

The samplers need a *population* log-likelihood ``(n, d) -> (n,)``.
:class:`GaussianLikelihood` builds one from a model ``f(x, theta)`` evaluated for a population
(``(n, d) -> (n, n_obs)``) and observations ``y`` at inputs ``x``:

``log L(theta) = -sum_i (y_i - f(x_i, theta))^2 / (2 sigma^2) - n_obs log(sigma sqrt(2 pi))``

where ``sigma`` is the width parameter (scalar or one per observation).  :func:`vectorize` turns
a function of one parameter vector into a population function (a plain loop).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..errors import ParameterError, ShapeError

__all__ = ["GaussianLikelihood", "vectorize"]


class GaussianLikelihood:
    """Population log-likelihood with independent Gaussian errors of width ``sigma`` (Eq 4.3).

    Parameters
    ----------
    model
        ``model(x, theta)`` with ``theta`` of shape ``(n, d)`` returning ``(n, n_obs)`` predictions
        (``-inf`` or NaN predictions give ``-inf`` log-likelihood).
    x, y
        Observation inputs (passed to the model as they are) and outputs ``(n_obs,)``.
    sigma
        Width parameter, positive: scalar or ``(n_obs,)``.
    """

    def __init__(self, model: Callable, x, y, sigma):
        if not callable(model):
            raise ParameterError(f"parameter 'model' must be callable, got {model!r}")
        self.model = model
        self.x = x
        self.y = np.asarray(y, dtype=float).ravel()
        if not np.all(np.isfinite(self.y)):
            raise ParameterError("observations y must be finite")
        s = np.broadcast_to(np.asarray(sigma, dtype=float), self.y.shape).copy()
        if not np.all(np.isfinite(s) & (s > 0)):
            raise ParameterError(f"parameter 'sigma' must be positive and finite, got {sigma!r}")
        self.sigma = s
        self._const = -float(np.sum(np.log(s))) - 0.5 * self.y.size * math.log(2 * math.pi)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        pred = np.asarray(self.model(self.x, theta), dtype=float)
        n = theta.shape[0]
        if pred.shape != (n, self.y.size):
            raise ShapeError(f"model returned shape {pred.shape} for {n} parameter rows; "
                             f"expected ({n}, {self.y.size}) (one prediction per observation)")
        r = (self.y[None, :] - pred) / self.sigma[None, :]
        out = self._const - 0.5 * np.sum(r * r, axis=1)
        return np.where(np.isfinite(out), out, -np.inf)


def vectorize(fn: Callable[[np.ndarray], float]) -> Callable[[np.ndarray], np.ndarray]:
    """Population version ``(n, d) -> (n,)`` of a log-likelihood of one vector ``(d,) -> float``."""
    if not callable(fn):
        raise ParameterError(f"vectorize needs a callable, got {fn!r}")

    def population(theta):
        theta = np.asarray(theta, dtype=float)
        return np.array([float(fn(t)) for t in theta], dtype=float)

    population.__wrapped__ = fn
    return population
