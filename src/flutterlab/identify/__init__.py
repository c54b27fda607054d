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

from .model import ArclengthLCOSurrogate, CurveLikelihood, LCOLikelihood, LCOSurrogate
from .observations import Observations, read_observations
from .pbox import fraction_in_band, pbox_bands
from .pseudo import TR9_DATASETS, PseudoData, arclength_pseudo_data, pseudo_data, tr9_pseudo_data
from .runs import RunSpec, branch_features, hbm_branch
from .scheme import Identification, IdentificationResult, IdentificationSettings, IterationRecord
from .select import CANDIDATES, SelectionResult, select_models
from .sensitivity import SigmaSensitivity, sigma_sensitivity

__all__ = [
    "ArclengthLCOSurrogate",
    "CANDIDATES",
    "CurveLikelihood",
    "Identification",
    "IdentificationResult",
    "IdentificationSettings",
    "IterationRecord",
    "LCOLikelihood",
    "LCOSurrogate",
    "Observations",
    "PseudoData",
    "RunSpec",
    "TR9_DATASETS",
    "arclength_pseudo_data",
    "SelectionResult",
    "SigmaSensitivity",
    "branch_features",
    "fraction_in_band",
    "hbm_branch",
    "pbox_bands",
    "pseudo_data",
    "read_observations",
    "select_models",
    "sigma_sensitivity",
    "tr9_pseudo_data",
]
