"""Pseudo-arclength continuation of LCO branches from the Hopf point (thesis §3.2.3)."""

from .branch import Branch, BranchPoint, signal_measures
from .convergence import ConvergenceStudy, harmonic_convergence
from .solver import Continuation, ContinuationOptions, continue_lco

__all__ = ["Branch", "BranchPoint", "signal_measures", "Continuation", "ContinuationOptions", "continue_lco",
           "ConvergenceStudy", "harmonic_convergence"]
