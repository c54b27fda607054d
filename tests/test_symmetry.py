"""Symmetric orbits: the Hill problem split into its even and odd harmonics (issue #13, target 3a).

An orbit with the half-period symmetry ``x(t + T/2) = -x(t)`` under an odd nonlinearity (TR9's gimbal springs) has
``df_nl/dx_n`` with even harmonics only, so the Hill matrix and the condensed ``I - T_G D_R`` of the root tracker are
block diagonal in the even and the odd harmonics (flutterlab.stability.hill.harmonic_families).  Independent truth
is the same computation on the whole, coupled matrices (the split only drops couplings below SYMMETRY_TOL = 1e-13 of
the largest, measured 1e-16 to 4e-16 on TR9).

Tolerances: dense exponents to 1e-9 1/s (LAPACK's eigenvalues of the two blocks against those of the whole matrix,
whose rounding is 1e-16 of its norm, about 1e4 1/s at H = 8; measured 1.5e-12); p'/p to 1e-10 relative (two LUs of 27
and 24 rows against one of 51; measured 1e-14); a whole branch as in tests/test_compiled.py (V and amplitudes 1e-9
relative, mu_max 1e-8: Newton's stopping rule may take the two one iterate apart; the same kinds and verdicts, and
with the whole p'/p at every root the same failures and dense fallbacks).

The tracker iterates each exponent on its own family's factor of the Hill determinant (``p = p_0 p_1``,
hill_tracking.FAMILY_ITERATION).  Independent truth for that: the two factors' log-derivatives sum to the whole one
(1e-10 relative), each tracked exponent is a root of its own factor and not of the other (|p_f'/p_f| >= 1e6 and at
least 1e3 times the other's), and the branch is the whole matrix's (verdicts, mu_max to 1e-8).
"""

from __future__ import annotations

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.continuation import Continuation
from flutterlab.hbm import compiled
from flutterlab.stability import hill, hill_tracking
from flutterlab.stability.hill import (
    harmonic_families,
    hill_matrix,
    hill_stability,
    select_exponents,
)


@pytest.fixture(scope="module")
def tr9_orbit():
    """A converged TR9 orbit at H = 8 on its beta_0 branch, some way from the Hopf point (amplitude ~0.1 rad)."""
    cont = Continuation(get_model("tr9"), 8, "none", v_min=150.0, v_max=400.0, max_points=25,
                        check_stability_changes=False)
    br = cont.run()
    pt = br.points[-1]
    return cont.problem, pt.coefficients, pt.omega, pt.V


def _whole_dense(p, dF, omega, V):
    """The dense Hill exponents of the whole matrix (the reference: no split)."""
    lam = np.linalg.eigvals(hill_matrix(p, dF, omega, V))
    return lam[select_exponents(lam, -np.abs(lam.imag), omega, p.n)]


def test_a_symmetric_orbit_decouples_the_harmonics_and_an_asymmetric_one_does_not(tr9_orbit):
    p, a, _, _ = tr9_orbit
    dF = p.aft(a)[1]
    fam = harmonic_families(dF, 8, p.m)
    assert fam is not None
    even, odd = fam
    assert list(even) == [0, 3, 4, 7, 8, 11, 12, 15, 16] and list(odd) == [1, 2, 5, 6, 9, 10, 13, 14]
    # a coupling of 1e-10 of the largest entry between harmonic 1 and harmonic 2 is kept: no split
    bad = dF.copy()
    bad[1 * p.m, 3 * p.m] += 1e-10 * np.abs(dF).max()
    assert harmonic_families(bad, 8, p.m) is None
    # the rig's orbits are not symmetric (its nonlinearity has a quadratic term)
    cont = Continuation(get_model("rig-cfg1-lee"), 5, "none", max_points=12)
    pt = cont.run().points[-1]
    assert harmonic_families(cont.problem.aft(pt.coefficients)[1], 5, cont.problem.m) is None


@pytest.mark.parametrize("sorting", ["imag", "hybrid"])
def test_dense_hill_exponents_of_the_two_blocks_are_those_of_the_whole_matrix(tr9_orbit, sorting):
    p, a, omega, V = tr9_orbit
    dF = p.aft(a)[1]
    got = np.asarray(hill_stability(p, dF, omega, V, sorting=sorting).exponents)
    if sorting == "imag":
        want = _whole_dense(p, dF, omega, V)
    else:
        saved = hill.SYMMETRY_TOL
        try:
            hill.SYMMETRY_TOL = -1.0  # no split
            want = np.asarray(hill_stability(p, dF, omega, V, sorting=sorting).exponents)
        finally:
            hill.SYMMETRY_TOL = saved
    assert np.abs(np.sort_complex(got) - np.sort_complex(want)).max() <= 1e-9
    T = 2 * np.pi / omega
    assert np.abs(np.exp(got * T)).max() == pytest.approx(np.abs(np.exp(want * T)).max(), abs=1e-12)


def test_split_log_derivative_is_the_whole_one(tr9_orbit):
    """p'/p of the Hill characteristic polynomial with I - T_G D_R inverted family by family (numpy and compiled)
    against the whole 51-row inverse, at random points of the complex plane."""
    p, a, omega, V = tr9_orbit
    p.residual(a, omega, V)  # the AFT samples of this orbit
    tr = hill_tracking.HillTracker(p)
    tr._compiled = False
    TG, base, Cm, Bm, _ = tr._setup_new(a, omega, V)
    assert tr._families is not None
    s = np.random.default_rng(5).normal(size=6) * 5.0 + 1j * np.random.default_rng(6).normal(size=6) * 20.0
    split = tr._logderiv(s, omega, TG, base, Cm, Bm)
    tr._families = None
    whole = tr._logderiv(s, omega, TG, base, Cm, Bm)
    assert np.abs(split - whole).max() <= 1e-10 * np.abs(whole).max()
    if compiled.AVAILABLE:
        from flutterlab.stability._hill_track import logderivs

        got = logderivs(s, TG, base, Cm, Bm, True)
        assert np.abs(got - whole).max() <= 1e-10 * np.abs(whole).max()


def _tr9_branch(monkeypatch, split: bool, family: bool = True, compiled_on: bool = True):
    if not split:
        monkeypatch.setattr(hill_tracking, "SYMMETRY_TOL", -1.0)
        monkeypatch.setattr(hill, "SYMMETRY_TOL", -1.0)
    monkeypatch.setattr(hill_tracking, "FAMILY_ITERATION", family)
    if not compiled_on:  # the Python root iteration; the compiled corrector stays (the orbits then are the same bit
        # for bit, see tests/test_compiled.py)
        monkeypatch.setattr(hill_tracking, "_compiled_enabled", lambda: False)
    cont = Continuation(get_model("tr9"), 8, "hill", v_min=150.0, v_max=400.0, amplitude_max=0.6,
                        check_stability_changes=False)
    br = cont.run()
    monkeypatch.undo()
    return br, cont._tracker


def _same_branch(a, b):
    assert a.status == b.status and len(a.points) == len(b.points)
    assert [q.kind for q in a.points] == [q.kind for q in b.points]
    # a refined stability change sits on the unit circle to the refinement's tolerance: its verdict is rounding's
    # choice (seen: mu_max 1 + 1.2e-14 against 1 - 3.9e-14), so there both must be on the circle
    for p, q in zip(a.points, b.points):
        if p.kind == "stability-change":
            assert abs(p.mu_max - 1.0) <= 1e-9 and abs(q.mu_max - 1.0) <= 1e-9
        else:
            assert p.stable == q.stable
    for attr in ("V", "omega"):
        x, y = np.array([getattr(q, attr) for q in a.points]), np.array([getattr(q, attr) for q in b.points])
        assert np.allclose(x, y, rtol=1e-9, atol=0)
    mu = lambda br: np.array([q.mu_max for q in br.points], dtype=float)  # noqa: E731
    assert np.allclose(mu(a), mu(b), rtol=0, atol=1e-8)
    assert [c["V"] for c in a.stability_changes] == pytest.approx([c["V"] for c in b.stability_changes], rel=1e-9)


def test_a_symmetric_tr9_branch_tracked_by_harmonic_family_is_the_whole_one(monkeypatch):
    """TR9's beta_0 branch at H = 8 (m(2H+1) = 51): with the split its root iteration runs compiled on blocks of 27
    and 24 rows; without it numpy's LAPACK inverts the whole 51 rows.  The same branch and verdicts.  With the whole
    p'/p at every root (FAMILY_ITERATION off) also the same decisions: the split changes only the rounding of p'/p.
    Iterated family by family, each root on its own factor of p, the decisions may differ (measured on this branch:
    1 dense fallback against 2 for the whole matrix), the branch and verdicts may not."""
    a, ta = _tr9_branch(monkeypatch, True)
    b, tb = _tr9_branch(monkeypatch, False)
    c, tc = _tr9_branch(monkeypatch, True, family=False)
    if compiled.AVAILABLE:
        assert ta._compiled and not ta._compiled_full
    assert ta._families is not None and tb._families is None and tc._families is not None
    _same_branch(a, b)
    _same_branch(c, b)
    assert (tc.n_dense, tc.failures) == (tb.n_dense, tb.failures)
    assert ta._fam is not None and tb._fam is None  # the families were known and used


@pytest.mark.skipif(not compiled.AVAILABLE, reason="the compiled tracker is not built")
def test_the_compiled_family_iteration_decides_as_the_python_one(monkeypatch):
    """The family-by-family root iteration, compiled (flutterlab.stability._hill_track) against the Python reference
    (HillTracker._track) on TR9's beta_0 branch at H = 8: the same decisions at the same points (dense fallbacks,
    failures by reason, repairs) and the same branch.  The p'/p evaluations agree to 0.5 %: the compiled blocks are
    inverted by LAPACK's zgetri (flutterlab._lapack), the Python ones by numpy's batched solve, and where a root's
    estimated error sits at the convergence threshold the rounding decides whether it takes one more step (measured
    2218 against 2216)."""
    a, ta = _tr9_branch(monkeypatch, True)
    b, tb = _tr9_branch(monkeypatch, True, compiled_on=False)
    assert ta._compiled and not tb._compiled
    _same_branch(a, b)
    counts = lambda t: (t.n_dense, t.n_tracked, t.n_split, t.n_merged, t.n_rescued)  # noqa: E731
    assert counts(ta) == counts(tb) and ta.failures == tb.failures
    assert abs(ta.n_logderiv - tb.n_logderiv) <= 0.005 * tb.n_logderiv
    assert np.array_equal(ta._fam, tb._fam)


def test_family_log_derivatives_sum_to_the_whole_one(tr9_orbit):
    """``p = p_0 p_1`` at a symmetric orbit: p'/p is the sum of the two factors' log-derivatives (numpy and compiled,
    each factor from its own block of I - T_G D_R and its own harmonics' linear terms), at random points; 1e-10
    relative as the split p'/p above."""
    p, a, omega, V = tr9_orbit
    p.residual(a, omega, V)
    tr = hill_tracking.HillTracker(p)
    tr._compiled = False
    TG, base, Cm, Bm, _ = tr._setup_new(a, omega, V)
    assert tr._families is not None
    rng = np.random.default_rng(11)
    s = rng.normal(size=6) * 5.0 + 1j * rng.normal(size=6) * 20.0
    whole = tr._logderiv(s, omega, TG, base, Cm, Bm)
    parts = [tr._logderiv(s, omega, TG, base, Cm, Bm, np.full(len(s), f)) for f in (0, 1)]
    assert np.abs(parts[0] + parts[1] - whole).max() <= 1e-10 * np.abs(whole).max()
    assert np.abs(parts[0] - parts[1]).min() > 1e-3 * np.abs(whole).max()  # two different factors
    if compiled.AVAILABLE:
        from flutterlab.stability._hill_track import logderivs

        for f in (0, 1):
            got = logderivs(s, TG, base, Cm, Bm, True, [f] * len(s))
            assert np.abs(got - parts[f]).max() <= 1e-10 * np.abs(whole).max()


def test_each_tracked_exponent_is_a_root_of_its_familys_factor(monkeypatch):
    """The family labels the tracker carries (from the dense eigenvectors' harmonics, the linear seeds' harmonic and
    the shifts into the central strip) are right: at the last point of TR9's beta_0 branch at H = 8 each exponent but
    the trivial one (held exactly, at the orbit's Newton tolerance) is a root of its own family's factor of p, where
    ``|p_f'/p_f| >= 1e6`` (converged to 1e-10 omega), and not of the other's (``|p_g'/p_g|`` at least 1e3 times
    smaller)."""
    br, tr = _tr9_branch(monkeypatch, True)
    last = br.points[-1]
    pieces = tr._setup(last.coefficients, last.omega, last.V)
    assert tr._families is not None and tr._fam is not None
    lam = np.asarray(tr._lam, dtype=complex)
    saved, tr._compiled = tr._compiled, False
    own = tr._logderiv(lam, last.omega, *pieces[:4], tr._fam)
    other = tr._logderiv(lam, last.omega, *pieces[:4], 1 - tr._fam)
    tr._compiled = saved
    keep = np.arange(len(lam)) != tr._itriv
    assert np.all(np.abs(own[keep]) >= 1e6), np.abs(own)
    assert np.all(np.abs(other[keep]) * 1e3 <= np.abs(own[keep])), (np.abs(own), np.abs(other))
    assert set(tr._fam.tolist()) == {0, 1}


def test_a_points_floquet_record_carries_the_families_to_the_check_at_the_higher_order(monkeypatch):
    """A tracked point's Floquet record carries each exponent's family (Floquet.families, in the record's order: the
    tracker's labels), and the check of a stability change at H' = 10 tracks from them, each exponent on its family's
    factor (HillTracker.track_from with ``families``): at the last point of TR9's beta_0 branch at H = 8 that track
    gives the exponents of the track on the whole p'/p to 1e-9 omega (both converge to 1e-10 omega) and mu_max of the
    dense Hill method at H' to 1e-10, with half the LU work per evaluation."""
    from flutterlab.continuation.resolution import orbit_at_speed
    from flutterlab.hbm.residual import HBMProblem
    from flutterlab.stability.hill_tracking import HillTracker

    br, tr = _tr9_branch(monkeypatch, True)
    last = br.points[-1]
    fl = last.floquet
    assert fl.families is not None and fl.families.shape == fl.exponents.shape
    for z, f in zip(fl.exponents, fl.families):
        i = int(np.argmin(np.abs(tr._lam - z)))
        assert tr._lam[i] == z and tr._fam[i] == f
    p10 = HBMProblem(get_model("tr9"), 10)
    a0 = np.zeros((21, p10.m))
    a0[: last.coefficients.shape[0]] = last.coefficients
    a, w, dF = orbit_at_speed(p10, a0, last.omega, last.V)
    by_family, whole = HillTracker(p10), HillTracker(p10)
    f1 = by_family.track_from(a, w, last.V, fl.exponents, families=fl.families)
    f2 = whole.track_from(a, w, last.V, fl.exponents)
    assert f1 is not None and f2 is not None
    assert np.abs(np.sort_complex(f1.exponents) - np.sort_complex(f2.exponents)).max() <= 1e-9 * w
    dense = hill.hill_stability(p10, dF, w, last.V)
    assert abs(f1.mu_max - dense.mu_max) <= 1e-10 and abs(f2.mu_max - dense.mu_max) <= 1e-10


def test_the_three_inverse_kernels_give_the_same_log_derivatives(tr9_orbit):
    """The compiled p'/p with its 24- and 27-row family blocks' diagonal blocks of A^-1 from the kernel on split real
    and imaginary parts (the default, _hill_track.diagonal_blocks_split), from LAPACK's zgetrf/zgetri and from the
    kernel's own complex LU and triangular inverses, at random points of the complex plane: to 1e-10 relative (three
    factorisations of the same matrix; measured 3e-14)."""
    _hill_track = pytest.importorskip("flutterlab.stability._hill_track")

    p, a, omega, V = tr9_orbit
    p.residual(a, omega, V)
    tr = hill_tracking.HillTracker(p)
    assert tr._lapack
    TG, base, Cm, Bm, _ = tr._setup_new(a, omega, V)
    rng = np.random.default_rng(5)
    s = rng.normal(size=8) * 5.0 + 1j * rng.normal(size=8) * 10.0
    fams = rng.integers(0, 2, size=8)
    split = _hill_track.logderivs(s, TG, base, Cm, Bm, True, fams, False)
    old = _hill_track.use_split_kernel(False)
    try:
        assert old is True  # the default
        loops = _hill_track.logderivs(s, TG, base, Cm, Bm, True, fams, False)
        lapack = _hill_track.logderivs(s, TG, base, Cm, Bm, True, fams, True)
    finally:
        _hill_track.use_split_kernel(old)
    assert np.abs(lapack - loops).max() <= 1e-10 * np.abs(loops).max()
    assert np.abs(split - loops).max() <= 1e-10 * np.abs(loops).max()

