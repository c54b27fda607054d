"""Harmonic balance: Fourier basis, AFT, condensed residual and analytic Jacobian (thesis §3.2.2-3.2.3)."""

from .fourier import FourierBasis, default_time_samples, evaluate, fourier_basis, to_complex, to_real
from .residual import Condensation, HBMProblem

__all__ = ["FourierBasis", "default_time_samples", "evaluate", "fourier_basis", "to_complex", "to_real",
           "Condensation", "HBMProblem"]
