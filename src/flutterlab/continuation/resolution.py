"""Whether a stability change found at H harmonics is resolved: the same verdicts at a higher harmonic order.

Hill's method at a finite H (thesis §3.3) can put a multiplier on the wrong side of the unit circle when the
truncation does not resolve the Floquet eigenvector: on the TR9 whirl branch at H = 8 it reports two branch
points at 305.4 and 310.2 m/s and an unstable segment between them, where the time-domain Floquet multipliers of
the exact orbit (shooting) are 0.97-0.99 and H >= 12 agrees with them (bench/bench_tr9.py, tests).  A located
stability change is therefore checked the way a convergence study would check it, at its two bracketing branch
points only: each orbit is re-converged at ``H' = H + max(2, ceil(H / 4))`` harmonics at its own speed (Newton on
the padded coefficients and the frequency, integral phase condition, thesis Eq 3.29), and its multipliers are
computed by the dense Hill method at H'.  The change is *confirmed* when the verdicts at H' are those at H on both
sides, *not confirmed* otherwise (the stability between the two points is then not resolved at H), and *unknown*
when a check could not be made (no convergence at H', or a Hill matrix above the dense limit).

The check costs two small Newton solves and two dense Hill eigenproblems of 2N(2H'+1) rows per stability change
(TR9 at H = 8: 0.1-0.2 s each); folds are not checked (their multiplier +1 is structural).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConvergenceError, FlutterlabError
from ..hbm.residual import HBMProblem
from ..stability.hill import hill_stability
from ..stability.hill_tracking import DENSE_HILL_MAX
from .solver import phase_condition_row

__all__ = ["ChangeCheck", "check_harmonics", "check_stability_change", "orbit_at_speed"]


def check_harmonics(harmonics: int) -> int:
    """The order H' at which a change found at H is checked: ``H + max(2, ceil(H / 4))``."""
    H = int(harmonics)
    return H + max(2, math.ceil(H / 4))


@dataclass
class ChangeCheck:
    """The verdicts at the higher order H' at the two branch points that bracket a stability change.

    ``confirmed`` True (the same verdicts as at H on both sides), False (another verdict on at least one side:
    the change is not resolved at H), None (the check could not be made: ``reason``).  ``V`` (m/s), ``stable`` and
    ``mu_max`` per bracketing point, in the order before / after the change.
    """

    harmonics: int
    confirmed: bool | None
    V: tuple
    stable: tuple
    mu_max: tuple
    reason: str = ""

    def to_dict(self) -> dict:
        return {"harmonics": self.harmonics, "confirmed": self.confirmed, "V": list(self.V),
                "stable": list(self.stable), "mu_max": list(self.mu_max), "reason": self.reason}


def orbit_at_speed(problem: HBMProblem, a0: np.ndarray, omega: float, V: float, tol: float = 1e-10,
                   max_iter: int = 25):
    """The LCO at the fixed speed ``V`` (m/s) near the coefficients ``a0`` (2H+1, m; e.g. those of a lower order,
    padded) and frequency ``omega`` (rad/s): Newton on the condensed residual and the frequency, with the integral
    phase condition against ``a0``.  Returns ``(a, omega, dF)`` (dF the AFT Jacobian at the orbit); raises
    :class:`~flutterlab.errors.ConvergenceError`."""
    H, M = problem.harmonics, problem.size
    a0 = np.asarray(a0, dtype=float).reshape(2 * H + 1, problem.m)
    phase = phase_condition_row(a0, H)
    z = np.concatenate([a0.ravel(), [float(omega)]])
    scale = max(float(np.abs(a0).max()), 1e-12)
    A = np.empty((M + 1, M + 1))
    b = np.empty(M + 1)
    for _ in range(max_iter):
        R, J, _, dF = problem.residual(z[:M], z[M], V)
        if not np.all(np.isfinite(R)):
            raise ConvergenceError(f"non-finite residual at H = {H}, V = {V:g} m/s")
        A[:M] = J[:, : M + 1]
        A[M, :M], A[M, M] = phase, 0.0
        b[:M], b[M] = -R, -float(phase @ (z[:M] - a0.ravel()))
        try:
            dz = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            raise ConvergenceError(f"singular Newton matrix at H = {H}, V = {V:g} m/s") from None
        z += dz
        if not np.all(np.isfinite(z)) or z[M] <= 0:
            raise ConvergenceError(f"Newton diverged at H = {H}, V = {V:g} m/s")
        if float(np.abs(dz[:M]).max()) < tol * scale and abs(float(dz[M])) < tol * z[M]:
            _, _, _, dF = problem.residual(z[:M], z[M], V)
            return z[:M].reshape(2 * H + 1, problem.m), float(z[M]), dF
    raise ConvergenceError(f"Newton did not converge at H = {H}, V = {V:g} m/s")


def check_stability_change(system, harmonics: int, before, after, sorting: str = "imag") -> ChangeCheck:
    """:class:`ChangeCheck` of a stability change between the branch points ``before`` and ``after``
    (:class:`~flutterlab.continuation.BranchPoint`, with their verdicts at ``harmonics``), at
    :func:`check_harmonics` harmonics (see the module docstring)."""
    H2 = check_harmonics(harmonics)
    pts = (before, after)
    Vs = tuple(float(p.V) for p in pts)
    try:
        problem = HBMProblem(system, H2)
    except FlutterlabError as exc:
        return ChangeCheck(H2, None, Vs, (None, None), (math.nan, math.nan), f"no problem at H = {H2}: {exc}")
    if problem.n * (2 * H2 + 1) > DENSE_HILL_MAX:
        return ChangeCheck(H2, None, Vs, (None, None), (math.nan, math.nan),
                           f"the Hill matrix at H = {H2} is above the dense limit of {DENSE_HILL_MAX} rows")
    stable, mu = [], []
    for p in pts:
        a0 = np.zeros((2 * H2 + 1, problem.m))
        c = np.asarray(p.coefficients, dtype=float)
        a0[: c.shape[0]] = c
        try:
            a, w, dF = orbit_at_speed(problem, a0, p.omega, p.V)
            fl = hill_stability(problem, dF, w, p.V, sorting=sorting)
        except (ConvergenceError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return ChangeCheck(H2, None, Vs, (None, None), (math.nan, math.nan),
                               f"the orbit at V = {p.V:.6g} m/s: {exc}")  # the error names H' and V
        stable.append(bool(fl.stable))
        mu.append(float(fl.mu_max))
    same = all(s == bool(p.stable) for s, p in zip(stable, pts))
    return ChangeCheck(H2, bool(same), Vs, tuple(stable), tuple(mu))
