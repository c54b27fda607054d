"""Bayesian inference: priors, samplers (MCMC, TMCMC, SMC), evidence and quality metrics.

Every sampler has the form ``sampler(log_likelihood, prior, n_samples=..., rng=..., **options)``
where ``log_likelihood`` maps a population ``(n, d)`` of parameter vectors to ``(n,)``
log-likelihood values (``-inf`` allowed), and returns a :class:`Posterior`.
"""

from .posterior import Posterior
from .priors import Gaussian, Prior, SamplePrior, Uniform
from .tmcmc import tmcmc

__all__ = ["Gaussian", "Posterior", "Prior", "SamplePrior", "Uniform", "tmcmc"]
