"""Identification of nonlinear parameters from measured LCOs (thesis Chapters 4-5).

- :func:`read_observations`, :class:`Observations`: the LCO observation format (CSV).
- :class:`Identification`: SDB / IDB / PIDB (Algorithms 1-2) over HBM runs on an executor with a
  run store, Kriging surrogates of the bifurcation diagram, TMCMC / MCMC / SMC updating and p-box
  bands; iterate it to get an :class:`IterationRecord` per iteration, or run it for an
  :class:`IdentificationResult`.
- :func:`pseudo_data`: observations from a model with known parameters; :func:`tr9_pseudo_data`,
  :func:`arclength_pseudo_data`: along the arclength of a (folded) branch (thesis §6.5).
- :func:`select_models`: rank candidate nonlinearities by TMCMC evidence and quality.
- :func:`sigma_sensitivity`: posterior intervals against the width parameter (thesis §5.5).
"""

import importlib

#: where each public name lives: the package imports a submodule on first use (PEP 562), so that a run's worker
#: process, which needs :mod:`.runs` only, does not import the surrogates, scikit-learn and scipy.stats (1.4 s
#: of every worker's start on TR9 identifications, issue #13)
_SOURCES = {
    "ArclengthLCOSurrogate": "model", "CurveLikelihood": "model", "LCOLikelihood": "model", "LCOSurrogate": "model",
    "Observations": "observations", "read_observations": "observations",
    "fraction_in_band": "pbox", "pbox_bands": "pbox",
    "TR9_DATASETS": "pseudo", "PseudoData": "pseudo", "arclength_pseudo_data": "pseudo", "pseudo_data": "pseudo",
    "tr9_pseudo_data": "pseudo",
    "RunSpec": "runs", "branch_features": "runs", "hbm_branch": "runs",
    "Identification": "scheme", "IdentificationResult": "scheme", "IdentificationSettings": "scheme",
    "IterationRecord": "scheme",
    "CANDIDATES": "select", "SelectionResult": "select", "select_models": "select",
    "SigmaSensitivity": "sensitivity", "sigma_sensitivity": "sensitivity",
}


def __getattr__(name):
    src = _SOURCES.get(name)
    if src is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{src}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_SOURCES))


__all__ = sorted(_SOURCES)
