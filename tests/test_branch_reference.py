"""Branches are unchanged by the #11 redesign: tests/data/branch_reference.json was written by
bench/make_branch_reference.py on the code before it (commit c9f0571); the same branches are
computed with the code as it is and every number compared.

Tolerance: 1e-10 relative (1e-12 absolute) on V, omega, amplitudes and mu_max. The redesign moved
code without touching the numerics, so the branches should agree to round-off. The small margin
allows for a different order of floating-point sums in NumPy/LAPACK builds. Stability flags and
point kinds must be equal.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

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
    assert got["kind"] == ref["kind"] and got["stable"] == ref["stable"]
    for key in ("V", "omega", "amp", "mu_max"):
        assert _close(got[key], ref[key]), f"{name}: {key} differs from the recorded branch"
