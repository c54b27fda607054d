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

__all__ = ["Floquet", "compute_stability", "point_stability", "hill_matrix", "hill_stability",
           "koopman_monodromy", "koopman_stability", "time_stability", "from_multipliers",
           "from_exponents", "classify_crossing", "central_weights"]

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


def compute_stability(method: str, problem, a, omega: float, V: float, dF=None, states=None, hill_sorting: str = "imag"):
    """Floquet multipliers of the LCO with coefficients ``a`` (2H+1, m) at omega (rad/s), V (m/s).

    ``method``: ``"hill"``, ``"koopman"``, ``"time"`` or ``"none"`` (returns None).
    """
    if method not in METHODS:
        raise ParameterError(f"stability method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "none":
        return None
    a = problem.split(a)
    if method == "time":
        if states is None:
            states = problem.full_state(a, problem.condense(omega, V))
        X0 = states[0] + states[1::2].sum(axis=0)
        return time_stability(problem.system, V, X0, 2 * np.pi / omega)
    if dF is None:
        dF = problem.aft(a)[1]
    if method == "hill":
        return hill_stability(problem, dF, omega, V, sorting=hill_sorting)
    return koopman_stability(problem, dF, omega, V)


def point_stability(system, point, harmonics: int, method: str = "hill", n_time: int | None = None,
                    hill_sorting: str = "imag") -> Floquet:
    """Recompute the stability of a stored :class:`BranchPoint` from its own coefficients."""
    from ..hbm.residual import HBMProblem

    problem = HBMProblem(system, harmonics, n_time)
    return compute_stability(method, problem, point.coefficients, point.omega, point.V, states=point.states,
                             hill_sorting=hill_sorting)
