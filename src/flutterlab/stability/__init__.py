"""LCO stability: Hill's method, Koopman-Hill monodromy, time-domain monodromy (thesis §3.2.4).

:func:`compute_stability` is the one entry point; every method returns a :class:`Floquet`.
It always rebuilds what it needs from the point's own coefficients unless the caller passes
the AFT Jacobian ``dF`` evaluated at exactly those coefficients (the continuation does, right
after re-evaluating it at the converged point), so a stored point never picks up another
point's cached Jacobian.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConvergenceError, ParameterError
from .floquet import Floquet, classify_crossing, from_exponents, from_multipliers
from .hill import central_weights, hill_matrix, hill_stability, koopman_monodromy, koopman_stability
from .methods import (HILL_SORTINGS, DenseHill, Koopman, NoStability, StabilityMethod, TimeDomain, TrackedHill,
                      get_stability_method, register_stability_method, stability_method_names)

__all__ = ["Floquet", "compute_stability", "point_stability", "hill_matrix", "hill_stability",
           "koopman_monodromy", "koopman_stability", "time_stability", "from_multipliers",
           "from_exponents", "classify_crossing", "central_weights",
           "StabilityMethod", "DenseHill", "TrackedHill", "Koopman", "TimeDomain", "NoStability",
           "register_stability_method", "get_stability_method", "stability_method_names", "resolve_stability"]

#: the names of the built-in methods a continuation accepts as strings (see :func:`stability_method_names`)
METHODS = ("hill", "koopman", "time", "none")


def time_stability(system, V: float, X0: np.ndarray, period: float, shooting: bool = True) -> Floquet:
    """Multipliers of the time-domain monodromy matrix (thesis Eq 3.18).

    With ``shooting`` (default) the orbit is first converged in the time domain by single
    shooting from the harmonic-balance guess ``(X0, period)``, so the multipliers are those of
    the exact orbit at speed V (independent of the harmonic truncation); otherwise the
    variational equations are integrated from the reconstructed ``X0`` directly.
    """
    from ..timedomain import find_periodic_orbit, monodromy

    if shooting:
        try:
            orbit = find_periodic_orbit(system, V, X0, period, n_samples=0)
            return from_multipliers(orbit.multipliers, "time")
        except ConvergenceError:
            # shooting is singular at a fold (double multiplier 1): use the HBM orbit as it is
            pass
    _, Phi = monodromy(system, V, X0, period)
    return from_multipliers(np.linalg.eigvals(Phi), "time")


def resolve_stability(method, hill_sorting: str = "imag") -> StabilityMethod:
    """The :class:`StabilityMethod` of a registered name or an instance; ``hill_sorting`` goes to
    the Hill methods named by a string (an instance carries its own)."""
    if isinstance(method, str) and method in ("hill", "hill-tracked"):
        return get_stability_method(method, sorting=hill_sorting)
    return get_stability_method(method)


def compute_stability(method, problem, a, omega: float, V: float, dF=None, states=None, hill_sorting: str = "imag"):
    """Floquet multipliers of the LCO with coefficients ``a`` (2H+1, m) at omega (rad/s), V (m/s).

    ``method``: a registered name (``"hill"``, ``"koopman"``, ``"time"``, ``"none"`` returns
    None, ...; :func:`stability_method_names`) or a :class:`StabilityMethod` instance.
    """
    return resolve_stability(method, hill_sorting).floquet(problem, a, omega, V, dF=dF, states=states)


def point_stability(system, point, harmonics: int, method="hill", n_time: int | None = None,
                    hill_sorting: str = "imag") -> Floquet:
    """Recompute the stability of a stored :class:`BranchPoint` from its own coefficients
    (``method`` a registered name or a :class:`StabilityMethod`)."""
    from ..hbm.residual import HBMProblem

    problem = HBMProblem(system, harmonics, n_time)
    return compute_stability(method, problem, point.coefficients, point.omega, point.V, states=point.states,
                             hill_sorting=hill_sorting)
