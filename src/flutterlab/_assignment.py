"""Optimal assignment (the linear sum assignment problem) for the small cost matrices of mode tracking.

The linear analysis matches the eigenvalues of Q(V) at one speed to those predicted from the previous
speeds: a permutation minimising the sum of distances.  This is the Hungarian method with row and
column potentials (Kuhn 1955, Munkres 1957; the shortest-augmenting-path form, O(n^3)), written here so
that a command that only continues a branch does not import scipy.optimize (0.18 s; issue #13).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["min_cost_assignment"]

#: above this size the plain-Python O(n^3) method costs more than scipy.optimize's import (measured: n = 400
#: took 1.6 s here against 2 ms in scipy's compiled solver; n = 16 takes 0.3 ms)
SMALL = 24


def min_cost_assignment(cost: np.ndarray) -> np.ndarray:
    """Column assigned to each row of the square matrix ``cost`` so that the total cost is least.

    Returns ``col`` (n,) of ints, a permutation: row ``i`` gets column ``col[i]``.  When the nearest
    column of every row is a different one, that is the answer at once (the sum of the row minima is a
    lower bound of every assignment); otherwise the Hungarian method.  Costs must be finite.
    """
    c = np.asarray(cost, dtype=float)
    n = c.shape[0]
    if c.shape != (n, n):
        raise ValueError(f"cost matrix must be square, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError("cost matrix has non-finite entries")
    nearest = np.argmin(c, axis=1)
    if len(set(nearest.tolist())) == n:
        return nearest
    if n > SMALL:  # large models: scipy's compiled solver (its import is nothing beside their eigenproblems)
        from scipy.optimize import linear_sum_assignment

        return linear_sum_assignment(c)[1]
    rows = c.tolist()
    inf = math.inf
    u = [0.0] * (n + 1)  # row potentials (1-based; 0 is the virtual start)
    v = [0.0] * (n + 1)  # column potentials
    match = [0] * (n + 1)  # match[j]: the row holding column j (0: free)
    way = [0] * (n + 1)
    for i in range(1, n + 1):
        match[0] = i
        j0 = 0
        minv = [inf] * (n + 1)
        used = [False] * (n + 1)
        while True:  # grow a tree of tight edges from row i until it reaches a free column
            used[j0] = True
            i0 = match[j0]
            delta, j1 = inf, 0
            r = rows[i0 - 1]
            for j in range(1, n + 1):
                if not used[j]:
                    red = r[j - 1] - u[i0] - v[j]
                    if red < minv[j]:
                        minv[j], way[j] = red, j0
                    if minv[j] < delta:
                        delta, j1 = minv[j], j
            for j in range(n + 1):
                if used[j]:
                    u[match[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if match[j0] == 0:
                break
        while j0:  # augment along the path back to the start
            j1 = way[j0]
            match[j0] = match[j1]
            j0 = j1
    col = np.empty(n, dtype=int)
    for j in range(1, n + 1):
        col[match[j] - 1] = j - 1
    return col
