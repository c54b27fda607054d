"""A bracketed scalar root: the Illinois (modified regula falsi) method.

Used by the linear analysis for the speed where a tracked eigenvalue's real part changes sign.  It
replaces ``scipy.optimize.brentq`` there, so that a command that only continues a branch does not
import scipy.optimize (0.18 s; issue #13).  Illinois keeps a bracket, converges superlinearly
(order about 1.44) on smooth functions, and here is run to rounding: the result is the root of ``f``
to a few units in the last place, not to a tolerance.
"""

from __future__ import annotations

import math

__all__ = ["illinois_root"]


def illinois_root(f, a: float, b: float, fa: float | None = None, fb: float | None = None,
                  max_iter: int = 200) -> float:
    """Root of ``f`` in ``[a, b]`` where ``f(a)`` and ``f(b)`` have opposite signs.

    Stops when ``f`` is exactly zero, when the bracket is no wider than 4 ulp of its ends, or when
    the iterate stops moving (change below 2 ulp); ``max_iter`` evaluations at most, then the iterate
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
    side = 0
    x_prev = math.nan
    for _ in range(max_iter):
        x = (a * fb - b * fa) / (fb - fa)
        if not (min(a, b) < x < max(a, b)):
            x = 0.5 * (a + b)
        fx = f(x)
        ulp = math.ulp(max(abs(a), abs(b)))
        if fx == 0.0 or abs(b - a) <= 4 * ulp or abs(x - x_prev) <= 2 * ulp:
            return x
        x_prev = x
        if (fx > 0) == (fa > 0):
            a, fa = x, fx
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = x, fx
            if side == +1:
                fa *= 0.5
            side = +1
    return a if abs(fa) < abs(fb) else b
