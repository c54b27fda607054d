"""The small numerical helpers that replace scipy.optimize on the continuation's path (issue #13):
the Illinois root (:mod:`flutterlab._roots`) and the optimal assignment (:mod:`flutterlab._assignment`),
each checked against an independent truth (closed-form roots; the assignment by enumerating every
permutation).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flutterlab._assignment import min_cost_assignment
from flutterlab._roots import illinois_root


@pytest.mark.parametrize("f, a, b, root", [
    (lambda x: x * x - 2.0, 0.0, 2.0, math.sqrt(2.0)),
    (lambda x: math.cos(x) - x, 0.0, 1.0, 0.7390851332151607),  # the Dottie number
    (lambda x: math.exp(x) - 10.0, -5.0, 10.0, math.log(10.0)),
    (lambda x: (x - 17.9572650) ** 3 + 1e-3 * (x - 17.9572650), 10.0, 30.0, 17.9572650),  # flat, odd
    (lambda x: math.tanh(50 * (x - 0.3)), -1.0, 1.0, 0.3),  # steep, nearly a step
])
def test_illinois_root_to_rounding(f, a, b, root):
    """The root to a few ulp (tolerance 8 ulp of the root: the method stops at rounding, not at a tolerance)."""
    x = illinois_root(f, a, b)
    assert abs(x - root) <= 8 * math.ulp(root) + 1e-15


def test_illinois_root_needs_a_bracket():
    with pytest.raises(ValueError, match="bracket"):
        illinois_root(lambda x: x * x + 1.0, -1.0, 1.0)
    assert illinois_root(lambda x: x, 0.0, 1.0) == 0.0  # an end that is the root


def _brute(c):
    n = c.shape[0]
    return min(sum(c[i, p[i]] for i in range(n)) for p in itertools.permutations(range(n)))


def test_min_cost_assignment_is_optimal():
    """Against enumeration of all n! assignments: random costs, integer costs with ties, and clashes of
    the nearest columns (the case the Hungarian method is for)."""
    rng = np.random.default_rng(0)
    for trial in range(400):
        n = int(rng.integers(1, 7))
        c = rng.random((n, n)) if trial % 3 else rng.integers(0, 3, (n, n)).astype(float)
        if trial % 5 == 0:
            c[:, 0] = 0.0  # every row's nearest is column 0
        col = min_cost_assignment(c)
        assert sorted(col.tolist()) == list(range(n))
        assert c[np.arange(n), col].sum() == pytest.approx(_brute(c), abs=1e-12)


def test_min_cost_assignment_large_and_bad_input():
    """Larger matrices (n = 40 and 200, many nearest-column clashes) against scipy's solver, an independent
    implementation: the same optimal total."""
    rng = np.random.default_rng(1)
    z = rng.standard_normal(200) + 1j * rng.standard_normal(200)
    w = z[rng.permutation(200)] + 0.3 * (rng.standard_normal(200) + 1j * rng.standard_normal(200))
    big = np.abs(z[:, None] - w[None, :])
    from scipy.optimize import linear_sum_assignment

    r, s = linear_sum_assignment(big)
    assert big[np.arange(200), min_cost_assignment(big)].sum() == pytest.approx(big[r, s].sum(), rel=1e-12)
    c = rng.random((40, 40))
    col = min_cost_assignment(c)
    r, s = linear_sum_assignment(c)
    assert c[np.arange(40), col].sum() == pytest.approx(c[r, s].sum(), rel=1e-12)
    with pytest.raises(ValueError, match="square"):
        min_cost_assignment(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        min_cost_assignment(np.array([[0.0, np.nan], [1.0, 0.0]]))
