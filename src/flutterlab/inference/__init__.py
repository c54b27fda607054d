"""Bayesian inference: priors, samplers (MCMC, TMCMC, SMC), evidence and quality metrics.

Every sampler has the form ``sampler(log_likelihood, prior, n_samples=..., rng=..., **options)``
where ``log_likelihood`` maps a population ``(n, d)`` of parameter vectors to ``(n,)``
log-likelihood values (``-inf`` allowed; evaluations are counted as rows), with optional
``progress(fraction, message)`` and ``cancel()`` callables, and returns a :class:`Posterior`.

- :func:`mcmc`: adaptive (Haario) Metropolis-Hastings, several chains as one population.
- :func:`tmcmc`: transitional MCMC (Ching & Chen 2007) with an importance-sampling evidence stage.
- :func:`smc`: adaptive-tempering SMC with systematic resampling and MH rejuvenation.
- priors :class:`Uniform`, :class:`Gaussian`, :class:`SamplePrior`; :mod:`.metrics` (COV, bias,
  quality, acceptance, ESS); :mod:`.likelihood` (Gaussian likelihood of thesis Eq 4.3);
  :mod:`.benchmarks` (2-D problems with known answers).
"""

from . import metrics
from .likelihood import GaussianLikelihood, vectorize
from .mcmc import mcmc
from .posterior import Posterior
from .priors import Gaussian, Prior, SamplePrior, Uniform
from .smc import smc
from .tmcmc import tmcmc

__all__ = ["Gaussian", "GaussianLikelihood", "Posterior", "Prior", "SamplePrior", "Uniform", "mcmc", "metrics",
           "smc", "tmcmc", "vectorize"]
