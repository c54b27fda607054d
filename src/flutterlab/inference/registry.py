"""Sampler plug-ins: a name or an object wherever a sampler is chosen.

A *sampler* is any callable with the signature of :func:`flutterlab.inference.tmcmc`::

    sampler(log_likelihood, prior, n_samples=..., rng=..., progress=None, cancel=None, **options) -> Posterior

where ``log_likelihood`` maps ``(n, d)`` parameter vectors to ``(n,)`` log-likelihoods,
``prior`` is a :class:`~flutterlab.inference.priors.Prior`, ``rng`` a seed or a
``numpy.random.Generator``, ``progress(fraction, message)`` and ``cancel() -> bool`` optional
callables.  :class:`Sampler` is the base class of a user's own sampler object (its
``__call__`` has that signature; ``default_samples`` is its population when the caller does not
set one; ``default_options`` are keywords the identification passes unless the user overrides
them).  :func:`get_sampler` turns a registered name, a :class:`Sampler` instance or a plain
callable into ``(name, callable, default_samples, default_options)``, as
``scipy.integrate.solve_ivp`` accepts a method's name or its class.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from ..errors import ParameterError
from ..registry import Registry

__all__ = ["Sampler", "SamplerSpec", "register_sampler", "get_sampler", "sampler_names"]


class Sampler:
    """Base class of a sampler object (override :meth:`__call__`; see the module docstring)."""

    #: registry name and label in messages
    name: str = "sampler"
    #: population / kept draws when the caller does not choose
    default_samples: int = 1000
    #: keywords passed to ``__call__`` unless the caller sets them
    default_options: dict = {}

    def __call__(self, log_likelihood, prior, n_samples: int = 1000, rng=None, progress=None, cancel=None,
                 **options):  # pragma: no cover - interface
        raise NotImplementedError


@dataclass(frozen=True)
class SamplerSpec:
    """A resolved sampler: its name, the callable, its default population and options."""

    name: str
    fn: Callable
    default_samples: int = 1000
    default_options: dict = field(default_factory=dict)


def _builtins():
    from .mcmc import mcmc
    from .smc import smc
    from .tmcmc import tmcmc

    # the identification's defaults (identify/scheme.py): MCMC keeps 4000 draws and estimates the evidence
    register_sampler("tmcmc", tmcmc, 1000)
    register_sampler("mcmc", mcmc, 4000, {"evidence": True})
    register_sampler("smc", smc, 1000)


_REGISTRY = Registry("sampler", "parameter 'sampler'", load=_builtins)


def register_sampler(name: str, fn: Callable, default_samples: int = 1000, default_options: dict | None = None,
                     replace: bool = False) -> SamplerSpec:
    """Register ``fn`` under ``name`` (lower case); ``replace`` allows overwriting a name."""
    if not callable(fn):
        raise ParameterError(f"sampler {str(name).strip().lower()!r} is not callable ({type(fn).__name__})")
    key = _REGISTRY.key(name) if isinstance(name, str) else name
    return _REGISTRY.add(name, SamplerSpec(key, fn, int(default_samples), dict(default_options or {})), replace)


def sampler_names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return _REGISTRY.names()


def get_sampler(sampler) -> SamplerSpec:
    """Resolve a registered name, a :class:`Sampler` instance or a plain callable."""
    if isinstance(sampler, str):
        return _REGISTRY.get(sampler, "a Sampler")
    if isinstance(sampler, SamplerSpec):
        return sampler
    if isinstance(sampler, type):
        raise ParameterError(f"parameter 'sampler' is the class {sampler.__name__}: pass an instance")
    if callable(sampler):
        name = getattr(sampler, "name", None) or getattr(sampler, "__name__", None) or type(sampler).__name__
        return SamplerSpec(str(name), sampler, int(getattr(sampler, "default_samples", 1000)),
                           dict(getattr(sampler, "default_options", {}) or {}))
    raise ParameterError(f"parameter 'sampler' must be a name or a callable sampler, got {type(sampler).__name__}")

