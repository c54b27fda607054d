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
from flutterlab._roots import IllinoisBracket, SecantBracket, illinois_root


ROOT_CASES = [
    (lambda x: x * x - 2.0, 0.0, 2.0, math.sqrt(2.0)),
    (lambda x: math.cos(x) - x, 0.0, 1.0, 0.7390851332151607),  # the Dottie number
    (lambda x: math.exp(x) - 10.0, -5.0, 10.0, math.log(10.0)),
    (lambda x: (x - 17.9572650) ** 3 + 1e-3 * (x - 17.9572650), 10.0, 30.0, 17.9572650),  # flat, odd
    (lambda x: math.tanh(50 * (x - 0.3)), -1.0, 1.0, 0.3),  # steep, nearly a step
]


@pytest.mark.parametrize("f, a, b, root", ROOT_CASES)
def test_illinois_root_to_rounding(f, a, b, root):
    """The root to a few ulp (tolerance 8 ulp of the root: the method stops at rounding, not at a tolerance)."""
    x = illinois_root(f, a, b)
    assert abs(x - root) <= 8 * math.ulp(root) + 1e-15


def test_illinois_root_needs_a_bracket():
    with pytest.raises(ValueError, match="bracket"):
        illinois_root(lambda x: x * x + 1.0, -1.0, 1.0)
    assert illinois_root(lambda x: x, 0.0, 1.0) == 0.0  # an end that is the root


def _evaluations_to(bracket_type, f, a, b, root, rel=1e-12, max_eval=200):
    """Trials of a bracket method until one lies within ``rel`` of ``root`` (relative to max(1, |root|)); every trial
    must lie strictly inside the current bracket, which must keep the sign change."""
    br = bracket_type(a, b, f(a), f(b))
    for k in range(1, max_eval + 1):
        x = br.trial()
        assert br.lo < x < br.hi
        if abs(x - root) <= rel * max(1.0, abs(root)):
            return k
        br.update(x, f(x))
        assert (br.glo > 0) != (br.ghi > 0) and br.lo <= root <= br.hi
    raise AssertionError(f"{bracket_type.__name__}: no trial within {rel:g} of the root in {max_eval} evaluations")


@pytest.mark.parametrize("case", range(len(ROOT_CASES)))
def test_secant_bracket_converges_and_is_not_slower_than_illinois(case):
    """The refinements' secant (SecantBracket) reaches 1e-12 of each closed-form root, inside its bracket at every
    trial, in no more evaluations than Illinois at the simple roots (measured 7, 5, 20, 11 against 8, 7, 20, 11; the
    steep near-step needs its Illinois fallback).  At the nearly triple root (the flat odd cubic) the secant converges
    only linearly, like regula falsi: 25 evaluations against 23, allowed up to 3 more."""
    f, a, b, root = ROOT_CASES[case]
    n_sec = _evaluations_to(SecantBracket, f, a, b, root)
    n_ill = _evaluations_to(IllinoisBracket, f, a, b, root)
    assert n_sec <= n_ill + (3 if case == 3 else 0), (n_sec, n_ill)


def test_secant_predicted_change_is_the_newton_estimate_of_the_distance_to_the_root():
    """On a linear g and a speed linear in the same variable the estimate is exact; equal g give no estimate."""
    g = lambda s: 3.0 * (s - 0.25)
    V = lambda s: 300.0 + 40.0 * s
    s1, s2 = 0.1, 0.2
    est = SecantBracket.predicted_change(g(s1), g(s2), V(s1), V(s2))
    assert est == pytest.approx(abs(V(s2) - V(0.25)), rel=1e-12)
    assert SecantBracket.predicted_change(1.0, 1.0, 300.0, 301.0) == math.inf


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
