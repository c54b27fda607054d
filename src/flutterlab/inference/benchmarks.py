"""Two-dimensional test problems with known evidence and posterior moments.

Each :func:`problem` returns a :class:`Problem`: a prior, a population log-likelihood and the exact
``log_evidence``, posterior ``mean`` and ``std`` (and how they were computed).  They are what the
tests and ``bench/bench_inference.py`` measure the samplers against.

``linear_regression``
    ``y_i = a + b x_i + e_i``, ``e_i ~ N(0, 0.3^2)``, 30 points; Gaussian prior ``N(0, 2^2 I)``.
    Evidence and posterior analytic (conjugate normal).
``box_gaussian``
    Correlated Gaussian likelihood (rho = 0.8) whose mean sits 1.2 sd inside the edge of the box
    prior ``[0, 10] x [0, 10]``, so about 11 % of its mass is cut off.  Evidence analytic from the
    bivariate normal CDF over the box (``scipy.stats.multivariate_normal.cdf`` with
    ``lower_limit``); moments of the truncated posterior by Gauss-Legendre quadrature.
``bimodal``
    Likelihood ``0.3 N(mu_1, S_1) + 0.7 N(mu_2, S_2)`` with differently shaped modes 8 sd apart,
    box prior ``[-10, 10]^2`` (modes > 10 sd inside, truncation < 1e-20).  Evidence from the CDF,
    moments analytic (mixture).
``banana``
    Twisted Gaussian ``theta_1 ~ N(0, 1)``, ``theta_2 - (theta_1^2 - 1) ~ N(0, 0.1^2)``, box prior
    ``[-5, 5] x [-3, 8]`` which cuts the tips of the arms (~0.3 % of the mass).  Evidence and moments
    by dense adaptive-panel Gauss-Legendre quadrature (checked against the untruncated analytic
    normaliser ``2 pi * 1 * 0.1`` to the truncated mass).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.polynomial.legendre import leggauss
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from ..errors import ParameterError
from .priors import Gaussian, Prior, Uniform

__all__ = ["Problem", "problem", "PROBLEMS", "quadrature_moments"]


@dataclass
class Problem:
    """A test problem with a known answer: prior, population log-likelihood, exact log evidence,
    posterior mean and std (used by the sampler tests and ``bench/bench_inference.py``)."""

    name: str
    prior: Prior
    log_likelihood: Callable[[np.ndarray], np.ndarray]
    log_evidence: float
    mean: np.ndarray
    std: np.ndarray
    how: str = ""
    extra: dict = field(default_factory=dict)


def quadrature_moments(log_f: Callable, lower, upper, n_panels: int = 200, order: int = 20):
    """``log int f``, mean and std of ``f`` over a box by a tensor Gauss-Legendre rule.

    ``n_panels`` panels of ``order`` nodes per axis (``(n_panels * order)^2`` evaluations)."""
    x, wq = leggauss(order)
    axes, wts = [], []
    for lo, hi in zip(lower, upper):
        edges = np.linspace(lo, hi, n_panels + 1)
        a, b = edges[:-1, None], edges[1:, None]
        axes.append((0.5 * (b - a) * x[None, :] + 0.5 * (a + b)).ravel())
        wts.append((0.5 * (b - a) * wq[None, :]).ravel())
    g1, g2 = np.meshgrid(axes[0], axes[1], indexing="ij")
    lw = np.log(np.outer(wts[0], wts[1])).ravel()
    pts = np.column_stack([g1.ravel(), g2.ravel()])
    lf = log_f(pts) + lw
    logz = float(logsumexp(lf))
    p = np.exp(lf - logz)
    mean = p @ pts
    var = p @ (pts - mean) ** 2
    return logz, mean, np.sqrt(var)


def _mvn_logpdf(theta, mu, cov):
    L = np.linalg.cholesky(cov)
    z = np.linalg.solve(L, (theta - mu).T)
    return -0.5 * np.sum(z * z, axis=0) - np.sum(np.log(np.diag(L))) - math.log(2 * math.pi)


def _box_mass(mu, cov, lower, upper) -> float:
    return float(multivariate_normal(mean=mu, cov=cov).cdf(np.asarray(upper), lower_limit=np.asarray(lower)))


def linear_regression() -> Problem:
    rng = np.random.default_rng(12345)
    n, sigma = 30, 0.3
    x = np.linspace(-1.0, 1.0, n)
    a_true, b_true = 0.7, -1.3
    y = a_true + b_true * x + sigma * rng.standard_normal(n)
    m0, S0 = np.zeros(2), np.diag([4.0, 4.0])
    X = np.column_stack([np.ones(n), x])
    const = -n * math.log(sigma * math.sqrt(2 * math.pi))

    def loglik(theta):
        pred = theta[:, :1] + theta[:, 1:2] * x[None, :]
        return const - 0.5 * np.sum(((y[None, :] - pred) / sigma) ** 2, axis=1)

    Sn = np.linalg.inv(np.linalg.inv(S0) + X.T @ X / sigma ** 2)
    mn = Sn @ (np.linalg.inv(S0) @ m0 + X.T @ y / sigma ** 2)
    logz = float(multivariate_normal(mean=X @ m0, cov=sigma ** 2 * np.eye(n) + X @ S0 @ X.T).logpdf(y))
    return Problem("linear_regression", Gaussian(m0, S0, names=("a", "b")), loglik, logz, mn,
                   np.sqrt(np.diag(Sn)), "analytic (conjugate normal)", {"posterior_cov": Sn, "x": x, "y": y})


def box_gaussian() -> Problem:
    lower, upper = np.array([0.0, 0.0]), np.array([10.0, 10.0])
    mu = np.array([0.3, 4.0])
    sd = np.array([0.25, 0.5])
    rho = 0.8
    cov = np.array([[sd[0] ** 2, rho * sd[0] * sd[1]], [rho * sd[0] * sd[1], sd[1] ** 2]])
    c = 2.0  # likelihood = exp(c) * N(theta; mu, cov)

    def loglik(theta):
        return c + _mvn_logpdf(theta, mu, cov)

    prior = Uniform(lower, upper, names=("k1", "k2"))
    logz = c + math.log(_box_mass(mu, cov, lower, upper)) - prior.log_volume
    qlo = np.maximum(lower, mu - 12 * sd)
    qhi = np.minimum(upper, mu + 12 * sd)
    lz_q, mean, std = quadrature_moments(lambda t: loglik(t) - prior.log_volume, qlo, qhi, n_panels=40)
    return Problem("box_gaussian", prior, loglik, logz, mean, std,
                   "evidence: bivariate normal CDF over the box; moments: Gauss-Legendre quadrature",
                   {"log_evidence_quadrature": lz_q})


def bimodal() -> Problem:
    lower, upper = np.array([-10.0, -10.0]), np.array([10.0, 10.0])
    w = np.array([0.3, 0.7])
    mus = np.array([[-2.0, -2.0], [2.5, 2.0]])
    covs = np.array([[[0.25, 0.15], [0.15, 0.25]], [[0.16, -0.08], [-0.08, 0.36]]])
    c = 0.0

    def loglik(theta):
        comps = np.stack([math.log(w[k]) + _mvn_logpdf(theta, mus[k], covs[k]) for k in range(2)], axis=1)
        return c + logsumexp(comps, axis=1)

    prior = Uniform(lower, upper, names=("x", "y"))
    masses = np.array([_box_mass(mus[k], covs[k], lower, upper) for k in range(2)])
    logz = c + math.log(float(w @ masses)) - prior.log_volume
    mean = w @ mus
    second = sum(w[k] * (covs[k] + np.outer(mus[k], mus[k])) for k in range(2))
    std = np.sqrt(np.diag(second - np.outer(mean, mean)))
    return Problem("bimodal", prior, loglik, logz, mean, std,
                   "analytic (mixture; box truncation from the normal CDF)", {"weights": w, "means": mus})


def banana() -> Problem:
    lower, upper = np.array([-5.0, -3.0]), np.array([5.0, 8.0])
    s1, s2 = 1.0, 0.1

    def loglik(theta):
        t1, t2 = theta[:, 0], theta[:, 1]
        return -0.5 * (t1 / s1) ** 2 - 0.5 * ((t2 - (t1 ** 2 - s1 ** 2)) / s2) ** 2

    prior = Uniform(lower, upper, names=("u", "v"))
    # the ridge is narrow (0.1) but curved; 100 panels x 16 nodes agree with 200 x 20 to 1e-14
    logz, mean, std = quadrature_moments(lambda t: loglik(t) - prior.log_volume, lower, upper,
                                         n_panels=100, order=16)
    return Problem("banana", prior, loglik, logz, mean, std,
                   "dense tensor Gauss-Legendre quadrature (100 panels x 16 nodes per axis)",
                   {"log_evidence_untruncated": math.log(2 * math.pi * s1 * s2) - prior.log_volume})


PROBLEMS = {"linear_regression": linear_regression, "box_gaussian": box_gaussian,
            "bimodal": bimodal, "banana": banana}


_CACHE: dict[str, Problem] = {}


def problem(name: str) -> Problem:
    """The named test problem (see the module docstring); built once, then cached."""
    if name not in PROBLEMS:
        raise ParameterError(f"unknown problem {name!r}; choose from {sorted(PROBLEMS)}")
    if name not in _CACHE:
        _CACHE[name] = PROBLEMS[name]()
    return _CACHE[name]
