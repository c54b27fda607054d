"""Surrogates: branch features on fixed grids and multi-output Kriging (thesis §4.2.4, §6.4).

- :class:`MultiOutputKriging`: one anisotropic Matérn GP shared by p outputs,
  ``fit(X (n, d), Y (n, p))``, ``predict(X, return_std=True)``.
- :class:`StabilitySurrogate` and :func:`probability_stable`: probability that
  the largest Floquet multiplier modulus is below one.
- :func:`amplitude_grid_features`, :func:`arclength_features`: branch -> fixed-length features.
- :func:`train_surrogate` / :func:`iter_training`: Algorithm 1's accuracy-convergence loop.
- :func:`rrms`: the relative root-mean-square error used as accuracy.
"""

from .arclength import (
    TIP_DEFLECTION,
    ArclengthPrediction,
    ArclengthSurrogate,
    Ellipse,
    ResampledBranch,
    branch_arrays,
    branch_quantity,
    clip_branch,
    resample_branch,
    resample_branches,
)
from .features import amplitude_grid_features, arclength_features, monotone_prefix
from .kriging import MultiOutputKriging, StabilitySurrogate, probability_stable, rrms
from .training import TrainingResult, TrainingState, iter_training, train_surrogate

__all__ = [
    "TIP_DEFLECTION", "ArclengthPrediction", "ArclengthSurrogate", "Ellipse", "ResampledBranch",
    "branch_arrays", "branch_quantity", "clip_branch", "resample_branch", "resample_branches",
    "MultiOutputKriging",
    "StabilitySurrogate",
    "TrainingResult",
    "TrainingState",
    "amplitude_grid_features",
    "arclength_features",
    "iter_training",
    "monotone_prefix",
    "probability_stable",
    "rrms",
    "train_surrogate",
]
