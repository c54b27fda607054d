"""Pseudo-arclength continuation of LCO branches from the Hopf point (thesis §3.2.3)."""

#: Version of the continuation/stability numerics.  Part of every run-store key, so runs stored by
#: an older solver are recomputed, not silently reused; bump it whenever results can change.
SOLVER_VERSION = "2026.12.14-1"

from .branch import Branch, BranchPoint, signal_measures
from .convergence import ConvergenceStudy, harmonic_convergence
from .solver import Continuation, ContinuationOptions, continue_lco

__all__ = ["SOLVER_VERSION", "Branch", "BranchPoint", "signal_measures", "Continuation", "ContinuationOptions", "continue_lco",
           "ConvergenceStudy", "harmonic_convergence"]
