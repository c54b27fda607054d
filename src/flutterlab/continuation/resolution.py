"""Whether a stability change found at H harmonics is resolved: the same verdicts at a higher harmonic order.

Hill's method at a finite H (thesis §3.3) can put a multiplier on the wrong side of the unit circle when the
truncation does not resolve the Floquet eigenvector: on the TR9 whirl branch at H = 8 it reports two branch
points at 305.4 and 310.2 m/s and an unstable segment between them, where the time-domain Floquet multipliers of
the exact orbit (shooting) are 0.97-0.99 and H >= 12 agrees with them (bench/bench_tr9.py, tests).  A located
stability change is therefore checked the way a convergence study would check it, at its two bracketing branch
points only: each orbit is re-converged at ``H' = H + max(2, ceil(H / 4))`` harmonics at its own speed (Newton on
the padded coefficients and the frequency, integral phase condition, thesis Eq 3.29), and its multipliers are
those of Hill's method at H': tracked as roots of the Hill determinant at H'
(:meth:`flutterlab.stability.hill_tracking.HillTracker.track_from`; on a symmetric orbit each exponent on its
harmonic family's factor of the determinant, the family its point's record carries, :attr:`Floquet.families`), the
first orbit's from its point's exponents at H (Liouville's test: the sum of the exponents must be that at H), the
second's first from the first orbit's at H' (Liouville's offset kept, as from point to point along a branch), or, when the tracks fail any of the tracker's
tests, the dense eigenvalues of the Hill matrix.  The change is *confirmed* when the verdicts at H' are those at H on both
sides, *not confirmed* otherwise (the stability between the two points is then not resolved at H), and *unknown*
when a check could not be made (no convergence at H', or a Hill matrix above the dense limit).

A real change also moves a little with H.  When the branch points lie closer together than that shift (a small
``max_step``), the verdicts at H' of the two neighbours differ from those at H although the change is resolved: the
TR9 beta_0 Neimark-Sacker point at H = 3 with ``max_step = 0.002`` has neighbours 0.0034 m/s apart, and at H' = 5
the change lies 0.01 m/s further on.  An unconfirmed check is therefore widened (:func:`widen_check`) once the
branch is complete: the side whose verdict differs moves outward to the 2nd, 4th and 8th branch point with its
verdict at H, never past a neighbouring stability change and never further than ``WIDEN_REL`` of the change's
speed from it.  The change is confirmed when a bracket within that window has the verdicts of H on both sides:
it moves by less than the window with H.

The check costs two small Newton solves and two tracks (TR9 at H = 8: 1.7-2.1 ms per orbit and 1.7-2.9 ms per track
on the families' factors, 2.8-5.2 ms on the whole determinant; or dense Hill eigenproblems of 2N(2H'+1) rows,
0.05-0.1 s each) per stability change, and up to three more per side for a widened one; folds are not
checked (their multiplier +1 is structural).  On the TR9 beta_0 branch at H = 8 all four verdicts are tracked, with
mu_max equal to the dense method's to 4e-12; on the whirl branch all six, with mu_max equal to the dense method's to
7e-12: there the sum of the exponents moves by 0.1-0.2 1/s from H = 8 to 10 (the truncation error that the check is
there to find), which the track from H allows (hill_tracking.ORDER_LIOUVILLE_TOL; with the branch's own
Liouville tolerance alone the dense method solved the first orbit of each check).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConvergenceError, FlutterlabError
from ..hbm.compiled import corrector_for
from ..hbm.residual import HBMProblem
from ..stability.hill import hill_stability
from ..stability.hill_tracking import DENSE_HILL_MAX, HillTracker
from .solver import phase_condition_row

__all__ = ["ChangeCheck", "WIDEN_REL", "check_harmonics", "check_stability_change", "orbit_at_speed", "widen_check"]

#: how far (relative to its speed) a widened check may move a bracketing point away from the change: a change that
#: moves by less than 1 % of its speed between H and H' is resolved at H for the stability verdicts a user reads
#: (the flutter rig's fold moves by 0.13 % from H = 3 to 5, the TR9 Neimark-Sacker points by < 0.01 %)
WIDEN_REL = 0.01
#: the branch points (counted outward from the first neighbour) a widened check tries in turn
WIDEN_STEPS = (2, 4, 8)
#: whether the verdicts at H' are first tracked from the branch point's exponents at H (:func:`_verdict`; the dense
#: method when that fails): for TR9 at H = 8 a check then costs two small Newton solves and two tracks instead of two
#: dense eigenproblems of 378 rows (bench/bench_tr9_branches.py).  False: always the dense method (as before)
TRACK_CHECKS = True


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
    #: the bracket was widened beyond the two neighbouring branch points (:func:`widen_check`)
    widened: bool = False

    def to_dict(self) -> dict:
        return {"harmonics": self.harmonics, "confirmed": self.confirmed, "V": list(self.V),
                "stable": list(self.stable), "mu_max": list(self.mu_max), "reason": self.reason,
                "widened": self.widened}


def orbit_at_speed(problem: HBMProblem, a0: np.ndarray, omega: float, V: float, tol: float = 1e-10,
                   max_iter: int = 25):
    """The LCO at the fixed speed ``V`` (m/s) near the coefficients ``a0`` (2H+1, m; e.g. those of a lower order,
    padded) and frequency ``omega`` (rad/s): Newton on the condensed residual and the frequency, with the integral
    phase condition against ``a0``.  Returns ``(a, omega, dF)`` (dF the AFT Jacobian at the orbit); raises
    :class:`~flutterlab.errors.ConvergenceError`."""
    H, M = problem.harmonics, problem.size
    a0 = np.asarray(a0, dtype=float).reshape(2 * H + 1, problem.m)
    phase = phase_condition_row(a0, H)
    cor = corrector_for(problem)  # the same residual and Jacobian, compiled (tests/test_compiled.py), or None
    zV = np.empty(M + 2)
    zV[M + 1] = V

    def residual(z):
        if cor is None:
            return problem.residual(z[:M], z[M], V)
        zV[: M + 1] = z
        return cor.residual(zV)

    z = np.concatenate([a0.ravel(), [float(omega)]])
    scale = max(float(np.abs(a0).max()), 1e-12)
    A = np.empty((M + 1, M + 1))
    b = np.empty(M + 1)
    for _ in range(max_iter):
        R, J, _, dF = residual(z)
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
            _, _, _, dF = residual(z)
            return z[:M].reshape(2 * H + 1, problem.m), float(z[M]), dF
    raise ConvergenceError(f"Newton did not converge at H = {H}, V = {V:g} m/s")


def _problem_at(system, H2: int):
    """The harmonic-balance problem at H', or the reason why the check cannot be made there."""
    try:
        problem = HBMProblem(system, H2)
    except FlutterlabError as exc:
        return None, f"no problem at H = {H2}: {exc}"
    if problem.n * (2 * H2 + 1) > DENSE_HILL_MAX:
        return None, f"the Hill matrix at H = {H2} is above the dense limit of {DENSE_HILL_MAX} rows"
    return problem, ""


def _tracker(problem: HBMProblem, sorting: str):
    """The Hill root tracker of the checks at H' (:data:`TRACK_CHECKS`), or None."""
    return HillTracker(problem, sorting=sorting) if TRACK_CHECKS else None


def _verdict(problem: HBMProblem, point, sorting: str, tracker=None):
    """``(stable, mu_max, "")`` of the branch point's orbit re-converged at the problem's order, or
    ``(None, nan, reason)`` (:func:`_verdict_and_seed` without a seed)."""
    return _verdict_and_seed(problem, point, sorting, tracker)[0]


def _verdict_and_seed(problem: HBMProblem, point, sorting: str, tracker=None, seed=None):
    """The verdict of :func:`_verdict` and the orbit's ``(exponents, offset, dense, families)`` at H' (the seed of the
    other side's verdict; None without a tracker or an orbit).

    With a ``tracker`` (a :class:`~flutterlab.stability.hill_tracking.HillTracker` of the problem), the exponents are
    tracked (:meth:`~flutterlab.stability.hill_tracking.HillTracker.track_from`) from the point's own exponents at H
    and from ``seed``, the exponents and Liouville offset at H' of the other side's orbit (the tracker's premise along a
    branch: the truncation error of the sum drifts slowly); ``seed`` first when the other side's own track failed
    (its third item): roots of the same Hill determinant at H' as the dense method's, without its eigenproblem of
    2N(2H'+1) rows.  The dense method decides whenever both tracks fail one of their tests, or there is nothing to
    track from."""
    H2 = problem.harmonics
    a0 = np.zeros((2 * H2 + 1, problem.m))
    c = np.asarray(point.coefficients, dtype=float)
    a0[: c.shape[0]] = c
    try:
        a, w, dF = orbit_at_speed(problem, a0, point.omega, point.V)
        fl = None
        if tracker is not None:
            tries = [(getattr(point.floquet, "exponents", None), None, getattr(point.floquet, "families", None))]
            if seed is not None:  # first when the other side's own track failed: so will this one, likely
                tries.insert(0 if seed[2] else 1, (seed[0], seed[1], seed[3]))
            for exps, offset, fams in tries:  # each exponent on its family's factor where the seeds have families
                if fl is None and exps is not None:
                    fl = tracker.track_from(a, w, point.V, exps, offset=offset, families=fams)
        dense = fl is None
        if dense:
            fl = hill_stability(problem, dF, w, point.V, sorting=sorting)
        out_seed = None
        if tracker is not None:
            offset = tracker.liouville_offset(a, w, point.V, fl.exponents) if dense else tracker.last_offset
            out_seed = (np.asarray(fl.exponents, dtype=complex), offset, dense, fl.families)
    except (ConvergenceError, np.linalg.LinAlgError, FloatingPointError) as exc:
        return (None, math.nan, f"the orbit at V = {point.V:.6g} m/s: {exc}"), None  # the error names H' and V
    return (bool(fl.stable), float(fl.mu_max), ""), out_seed


def _assemble(H2: int, pts, verdicts, widened: bool = False) -> ChangeCheck:
    Vs = tuple(float(p.V) for p in pts)
    reasons = [r for _, _, r in verdicts if r]
    if reasons:
        return ChangeCheck(H2, None, Vs, (None, None), (math.nan, math.nan), reasons[0], widened)
    same = all(v[0] == bool(p.stable) for v, p in zip(verdicts, pts))
    return ChangeCheck(H2, bool(same), Vs, tuple(v[0] for v in verdicts), tuple(v[1] for v in verdicts), "", widened)


def check_stability_change(system, harmonics: int, before, after, sorting: str = "imag") -> ChangeCheck:
    """:class:`ChangeCheck` of a stability change between the branch points ``before`` and ``after``
    (:class:`~flutterlab.continuation.BranchPoint`, with their verdicts at ``harmonics``), at
    :func:`check_harmonics` harmonics (see the module docstring)."""
    H2 = check_harmonics(harmonics)
    pts = (before, after)
    problem, why = _problem_at(system, H2)
    if problem is None:
        return ChangeCheck(H2, None, tuple(float(p.V) for p in pts), (None, None), (math.nan, math.nan), why)
    tracker = _tracker(problem, sorting)
    first, seed = _verdict_and_seed(problem, before, sorting, tracker)
    if first[2]:  # no need for the second orbit
        return _assemble(H2, pts, [first, first])
    return _assemble(H2, pts, [first, _verdict_and_seed(problem, after, sorting, tracker, seed)[0]])


def widen_check(system, harmonics: int, chk: ChangeCheck, before, after, outward_before, outward_after,
                V_change: float, sorting: str = "imag") -> ChangeCheck:
    """The check ``chk`` of a change between ``before`` and ``after``, widened (see the module docstring).

    ``outward_before`` / ``outward_after``: the branch points beyond ``before`` / ``after``, nearest first, that may
    bracket the change (the caller keeps them short of the neighbouring changes and gives only points with the
    verdict at H of their side).  Points further than ``WIDEN_REL * |V_change|`` (m/s) from the change are not used.
    Returns ``chk`` itself when nothing could be widened, else the check of the widest bracket tried.
    """
    if chk.confirmed is True:
        return chk
    H2 = chk.harmonics
    problem, why = _problem_at(system, H2)
    if problem is None:
        return chk
    window = WIDEN_REL * abs(float(V_change))
    tracker = _tracker(problem, sorting)
    sides = []
    for pt, outward, k in ((before, outward_before, 0), (after, outward_after, 1)):
        cands = [q for q in outward if abs(float(q.V) - float(V_change)) <= window]
        ok = chk.confirmed is False and chk.stable[k] == bool(pt.stable)
        sides.append({"pt": pt, "cands": cands, "ok": ok,
                      "verdict": (chk.stable[k], chk.mu_max[k], "") if chk.confirmed is not None else None})
    if chk.confirmed is None:  # redo the narrow check's failed side(s) as part of the widening
        for sd in sides:
            sd["verdict"] = _verdict(problem, sd["pt"], sorting, tracker)
            sd["ok"] = not sd["verdict"][2] and sd["verdict"][0] == bool(sd["pt"].stable)
    widened = False
    for n in WIDEN_STEPS:
        moved = False
        for sd in sides:
            if sd["ok"] or not sd["cands"]:
                continue
            q = sd["cands"][min(n, len(sd["cands"])) - 1]
            if q is sd["pt"] or q is sd.get("tried"):
                continue
            v = _verdict(problem, q, sorting, tracker)
            sd["tried"] = q
            moved = True
            if v[2] and sd["verdict"] is not None and not sd["verdict"][2]:
                continue  # no orbit at H' there: the side keeps its last verdict (a definite one is not lost)
            sd["pt"], sd["verdict"] = q, v
            sd["ok"] = not v[2] and v[0] == bool(q.stable)
            widened = True
        if all(sd["ok"] for sd in sides) or not moved:
            break
    if not widened:
        return chk
    return _assemble(H2, (sides[0]["pt"], sides[1]["pt"]), [sides[0]["verdict"], sides[1]["verdict"]], widened=True)
