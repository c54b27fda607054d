"""Polynomial extrapolation through the last few points of a branch (predictors).

Used by the continuation's predictor (the unknowns against pseudo-arclength) and by the Hill root
tracker (the Floquet exponents against pseudo-arclength).
"""

from __future__ import annotations

__all__ = ["lagrange_extrapolate", "lagrange_interpolate", "lagrange_value"]


def lagrange_extrapolate(nodes, values, x):
    """Value at ``x`` of the Lagrange polynomial through ``(nodes[j], values[j])``.

    ``nodes`` must increase strictly and ``x`` lie beyond the last one (extrapolation forward
    along the branch); otherwise None.  ``values`` are numbers or numpy arrays of one shape.
    """
    nodes = list(nodes)
    if len(nodes) < 2 or any(b <= a for a, b in zip(nodes, nodes[1:])) or x <= nodes[-1]:
        return None
    return lagrange_value(nodes, values, x)


def lagrange_interpolate(nodes, values, x):
    """Value at ``x`` of the Lagrange polynomial through ``(nodes[j], values[j])`` where ``x`` lies strictly between
    the first and the last node (a point inside the last steps of a branch: the trial points of a refinement);
    otherwise None.  ``nodes`` must increase strictly."""
    nodes = list(nodes)
    if len(nodes) < 2 or any(b <= a for a, b in zip(nodes, nodes[1:])) or not nodes[0] < x < nodes[-1]:
        return None
    return lagrange_value(nodes, values, x)


def lagrange_value(nodes, values, x):
    """Value at ``x`` of the Lagrange polynomial through ``(nodes[j], values[j])``, nodes distinct in any order (the
    eigen-decomposition continued against the speed, which may turn back at a fold); no checks."""
    out = 0.0
    for j, (sj, vj) in enumerate(zip(nodes, values)):
        w = 1.0
        for k, sk in enumerate(nodes):
            if k != j:
                w *= (x - sk) / (sj - sk)
        out = out + w * vj
    return out
