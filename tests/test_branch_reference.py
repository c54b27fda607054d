"""Branches are unchanged by the #11 redesign: tests/data/branch_reference.json was written by
bench/make_branch_reference.py on the code before it (commit c9f0571); the same branches are
computed with the code as it is and every number compared.

Tolerance: 1e-10 relative (1e-12 absolute) on V, omega, amplitudes and mu_max. The redesign moved
code without touching the numerics, so the branches should agree to round-off. The small margin
allows for a different order of floating-point sums in NumPy/LAPACK builds. Stability flags and
point kinds must be equal.

Issue #13 then changed two numerical details on purpose: the flutter speed the branch starts from is
refined to rounding (Illinois) instead of to 1e-8 m/s (Brent), and the small LAPACK calls go through
numpy instead of scipy.linalg.  Measured against the record: V 3.3e-11, omega 5.0e-12, amplitudes
5.0e-11, mu_max 2.0e-11 relative, inside 1e-10, except mu_max at a refined fold.  There the critical
multiplier is 1 + O(sqrt(distance to the fold)), so the fold's refinement tolerance (the tangent's V
component to 1e-9) shows up amplified: the record has 1 + 8.5e-9, the code now 1 + 2.1e-9, and the dense
Hill method at the same point 1 + 2.1e-9 (6e-13 from the new value, 6e-9 from the old).  At refined
folds mu_max is therefore compared to 1e-8 absolute, the size of mu - 1 the refinement leaves, and the
stability flag of a refined fold or stability change with |mu_max - 1| < 1e-8 is not compared (TR9: the
record has 1 + 1.7e-11 "unstable", the code now 1 - 6.7e-12 "stable", at the same V to 3e-12).

A refined stability change is the same kind of point: its refinement puts a multiplier on the unit circle
to a tolerance, so its mu_max is 1 + O(that tolerance) and any change of rounding moves it by that much.
When TR9's Q(V) came to be computed from one product with a fixed basis (equal to rounding), the TR9 branch
kept V to 1.3e-11, omega to 1.9e-12, amplitudes to 4.5e-11 and every other mu_max to 2.8e-11, while the
refined stability change at point 107 went from 1 - 2.1e-11 to 1 + 1.2e-10.  Stability changes are therefore
compared like folds, with the flag rule above.  And at the fold (point 55) two multipliers meet at 1: a double
root, which a perturbation of the size of rounding moves by its square root, ~1e-8.  Measured at that point:
the record 1 - 9.8e-10; the code of the record's time, tracked 1 - 8.2e-10 and dense Hill 1 + 2.7e-9; with the new
Q(V), tracked 1 + 2.0e-8 and dense 1 + 1.0e-8.  So mu_max at folds and stability changes is compared to 5e-8
absolute (a few times sqrt(2.2e-16)).  At a refined fold the Hill root tracker may also stop where its track stalls
at the double root, with the critical exponent within ``FOLD_NEAR * omega`` of the trivial one
(flutterlab.stability.hill_tracking.FOLD_NEAR): |mu - 1| up to 2 pi FOLD_NEAR = 6.3e-6.  Since the tracker iterates each
exponent on its own harmonic family's factor of the Hill determinant (FAMILY_ITERATION) the TR9 fold stops there at
1 + 1.1e-7 (the dense method: 1 + 1.0e-8); folds are compared to that bound, stability changes to 5e-8.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from flutterlab.stability.hill_tracking import FOLD_NEAR

ROOT = Path(__file__).resolve().parents[1]
REF = json.loads((ROOT / "tests" / "data" / "branch_reference.json").read_text())

_spec = importlib.util.spec_from_file_location("make_branch_reference", ROOT / "bench" / "make_branch_reference.py")
_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mod)


def _close(a, b):
    a = np.array([np.nan if x is None else x for x in np.ravel(np.asarray(a, dtype=object))], dtype=float)
    b = np.array([np.nan if x is None else x for x in np.ravel(np.asarray(b, dtype=object))], dtype=float)
    return a.shape == b.shape and np.allclose(a, b, rtol=1e-10, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("name", list(REF["branches"]))
def test_branch_equals_the_one_recorded_before_the_redesign(name):
    ref = REF["branches"][name]
    got = _mod.branch_numbers(REF["cases"][name])
    assert got["status"] == ref["status"]
    assert got["kind"] == ref["kind"]
    # a refined stability change sits on |mu| = 1 to its tolerance: its flag is that of 1 +- 1e-11
    on_circle = [k in ("fold", "stability-change") and mu is not None and abs(mu - 1.0) < 1e-8
                 for k, mu in zip(ref["kind"], ref["mu_max"])]
    assert [g for g, c in zip(got["stable"], on_circle) if not c] == [r for r, c in zip(ref["stable"], on_circle) if not c]
    for key in ("V", "omega", "amp"):
        assert _close(got[key], ref[key]), f"{name}: {key} differs from the recorded branch"
    fold = np.array([k in ("fold", "stability-change") for k in ref["kind"]])  # refined to |mu| = 1: see above
    mu_got, mu_ref = np.asarray(got["mu_max"], dtype=object), np.asarray(ref["mu_max"], dtype=object)
    assert _close(mu_got[~fold], mu_ref[~fold]), f"{name}: mu_max differs from the recorded branch"
    at_fold = np.array([np.nan if x is None else x for x in mu_got[fold]], dtype=float)
    ref_fold = np.array([np.nan if x is None else x for x in mu_ref[fold]], dtype=float)
    # a refined fold's track may stop at the double root within the tracker's FOLD_NEAR of the trivial exponent
    atol = np.where(np.asarray(ref["kind"], dtype=object)[fold] == "fold", 2 * np.pi * FOLD_NEAR, 5e-8)
    assert np.allclose(at_fold, ref_fold, rtol=0, atol=atol, equal_nan=True), f"{name}: mu_max at a fold or stability change"
