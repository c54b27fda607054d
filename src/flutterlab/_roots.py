"""A bracketed scalar root: the Illinois (modified regula falsi) method.

Used by the linear analysis for the speed where a tracked eigenvalue's real part changes sign.  It
replaces ``scipy.optimize.brentq`` there, so that a command that only continues a branch does not
import scipy.optimize (0.18 s; issue #13).  Illinois keeps a bracket, converges superlinearly
(order about 1.44) on smooth functions, and here is run to rounding: the result is the root of ``f``
to a few units in the last place, not to a tolerance.
"""

from __future__ import annotations

import math

__all__ = ["IllinoisBracket", "SecantBracket", "illinois_root"]


def _sign(x: float) -> int:
    return 1 if x > 0 else (-1 if x < 0 else 0)


class IllinoisBracket:
    """A bracket ``[lo, hi]`` (lo < hi) of a sign change of ``g`` and the Illinois rule for narrowing it.

    :meth:`trial` is the regula-falsi point (the midpoint when that falls outside or the end values are
    equal); :meth:`update` replaces the end on the trial value's side, and halves the other end's value
    when the same end has moved twice in a row, which makes the method converge superlinearly.  Used by
    the scalar root below and by the refinements of folds, stability changes and Hopf points, whose
    trial points are whole converged branch states.
    """

    def __init__(self, lo: float, hi: float, glo: float, ghi: float):
        self.lo, self.hi, self.glo, self.ghi = lo, hi, glo, ghi
        self.side = 0

    def trial(self) -> float:
        lo, hi, glo, ghi = self.lo, self.hi, self.glo, self.ghi
        x = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        return x if lo < x < hi else 0.5 * (lo + hi)

    @property
    def width(self) -> float:
        return self.hi - self.lo

    def update(self, x: float, gx: float) -> None:
        if _sign(gx) == _sign(self.glo):
            self.lo, self.glo = x, gx
            if self.side == -1:
                self.ghi *= 0.5
            self.side = -1
        else:
            self.hi, self.ghi = x, gx
            if self.side == +1:
                self.glo *= 0.5
            self.side = +1


class SecantBracket(IllinoisBracket):
    """A bracket of a sign change of ``g`` narrowed by secant steps through the two latest iterates.

    The secant (order about 1.62 on a smooth ``g``, against 1.44 for Illinois) is taken while its point
    lies strictly inside the bracket and the latest iterate reduced ``|g|`` at least twofold; otherwise the
    Illinois trial of the bracket (:class:`IllinoisBracket`), so the bracket still guarantees convergence.
    Regula falsi with a stale end converges one-sidedly, and Illinois's halving then alternates the sign of
    ``g`` between trials (seen on the refinements of TR9's stability changes: ``g`` = +1.1e-7, -1.1e-7,
    then 2e-13); the secant through the latest two iterates goes to ``|g|`` ~ 1e-11 in one step from there.

    :meth:`predicted_change` is the secant's estimate of the distance of the latest iterate from the root
    in another quantity that varies smoothly along the bracket (a refinement's speed V): the stop rule of
    the refinements (:meth:`flutterlab.continuation.solver.Continuation._refine`).
    """

    def __init__(self, lo: float, hi: float, glo: float, ghi: float):
        super().__init__(lo, hi, glo, ghi)
        self._last = [(lo, glo), (hi, ghi)]  # the two latest evaluated points, the newest last
        self._fast = True

    def trial(self) -> float:
        (x1, g1), (x2, g2) = self._last
        if self._fast and g2 != g1:
            x = x2 - g2 * (x2 - x1) / (g2 - g1)
            if self.lo < x < self.hi:
                return x
        return super().trial()

    def update(self, x: float, gx: float) -> None:
        self._fast = abs(gx) <= 0.5 * abs(self._last[1][1])
        self._last = [self._last[1], (x, gx)]
        super().update(x, gx)

    @staticmethod
    def predicted_change(g1: float, g2: float, y1: float, y2: float) -> float:
        """``|y|``'s secant step from the latest iterate (g2, y2) given the one before (g1, y1): ``g2 (y2 - y1) /
        (g2 - g1)`` in absolute value (infinite where the two ``g`` are equal)."""
        return abs(g2 * (y2 - y1) / (g2 - g1)) if g2 != g1 else math.inf


def illinois_root(f, a: float, b: float, fa: float | None = None, fb: float | None = None,
                  max_iter: int = 200) -> float:
    """Root of ``f`` between ``a`` and ``b`` where ``f(a)`` and ``f(b)`` have opposite signs.

    Stops when ``f`` is exactly zero, when the bracket is no wider than 4 ulp of its ends, or when
    the iterate stops moving (change below 2 ulp); ``max_iter`` evaluations at most, then the end
    of the smaller ``|f|``.  Raises ValueError if the ends do not bracket a sign change.
    """
    a, b = float(a), float(b)
    fa = f(a) if fa is None else fa
    fb = f(b) if fb is None else fb
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    if (fa > 0) == (fb > 0):
        raise ValueError(f"f({a:g}) = {fa:g} and f({b:g}) = {fb:g} do not bracket a root")
    br = IllinoisBracket(a, b, fa, fb) if a < b else IllinoisBracket(b, a, fb, fa)
    x_prev = math.nan
    for _ in range(max_iter):
        x = br.trial()
        fx = f(x)
        ulp = math.ulp(max(abs(br.lo), abs(br.hi)))
        if fx == 0.0 or br.width <= 4 * ulp or abs(x - x_prev) <= 2 * ulp:
            return x
        x_prev = x
        br.update(x, fx)
    return br.lo if abs(br.glo) < abs(br.ghi) else br.hi
