"""Hill and Koopman multipliers against time-domain monodromy (shooting), and the two traps.

Truth: Floquet multipliers of the time-domain monodromy matrix of the orbit converged by
single shooting (flutterlab.timedomain), independent of the harmonic truncation.
"""

import numpy as np
import pytest

from flutterlab.continuation import Continuation
from flutterlab.stability import compute_stability, hill_matrix, point_stability, time_stability
from flutterlab.stability.hill import central_weights, select_exponents

SPEEDS = (14.8, 16.0, 17.5)


@pytest.fixture(scope="module")
def rig_h12(rig):
    cont = Continuation(rig, 12, "hill", v_max=19.0)
    cont.run()
    return cont


def _match_error(mu, ref):
    """Largest distance from a reference multiplier to the nearest computed one (|mu| > 1e-6)."""
    return max(np.min(np.abs(mu - r)) for r in ref if abs(r) > 1e-6)


@pytest.mark.parametrize("H,tol_hill,tol_koop", [(8, 5e-5, 1e-2), (12, 1e-6, 1e-4)])
def test_hill_and_koopman_against_time_domain(rig, rig_h8, rig_h12, H, tol_hill, tol_koop):
    """Stable and unstable LCOs at three speeds.

    Measured: Hill agrees to ~1e-5 at H = 8 and ~1e-8 at H = 12; Koopman to ~5e-3 at H = 8 and
    ~4e-5 at H = 12 (Koopman converges more slowly with H, as thesis Fig. 3.7 shows).
    """
    cont = rig_h8 if H == 8 else rig_h12
    n_checked = 0
    for V in SPEEDS:
        pts = cont.points_at_speed(V)
        assert len(pts) == 2
        for pt in pts:
            ref = time_stability(rig, pt.V, pt.initial_state(), pt.period)
            hill = compute_stability("hill", cont.problem, pt.coefficients, pt.omega, pt.V)
            koop = compute_stability("koopman", cont.problem, pt.coefficients, pt.omega, pt.V)
            assert _match_error(hill.multipliers, ref.multipliers) < tol_hill
            assert _match_error(koop.multipliers, ref.multipliers) < tol_koop
            assert hill.stable == ref.stable == koop.stable
            assert hill.trivial_error < 10 * tol_hill
            n_checked += 1
    assert n_checked == 6


def test_hill_picks_one_exponent_per_class(rig_h8):
    """The selection returns 2N exponents, none a copy (lambda + i k omega) of another."""
    cont = rig_h8
    pt = cont.points_at_speed(17.5)[0]
    p = cont.problem
    Hm = hill_matrix(p, p.aft(pt.coefficients)[1], pt.omega, pt.V)
    lam, vec = np.linalg.eig(Hm)
    pick = select_exponents(lam, central_weights(vec, p.harmonics, p.n), pt.omega, p.n)
    assert len(pick) == p.n
    sel = lam[pick]
    for i in range(len(sel)):
        for j in range(i + 1, len(sel)):
            d = (sel[i] - sel[j]) / pt.omega
            assert not (abs(d.real) < 1e-3 and abs(d.imag - round(d.imag)) < 1e-2 and round(d.imag) != 0)


def test_stored_multipliers_are_from_the_converged_point(rig, rig_h8):
    """Trap 1: stability must use the Hill matrix at the converged point, not one Newton iterate old.

    The stored multipliers equal a fresh computation from the point's own coefficients to
    rounding; a Hill matrix built one iterate old (perturbed coefficients ~ a Newton step)
    differs by far more, so this check can fail.
    """
    cont = rig_h8
    p = cont.problem
    for pt in cont.branch.points[5:30:6]:
        fresh = compute_stability("hill", p, pt.coefficients, pt.omega, pt.V)
        # same multipliers as a fresh dense Hill solution (the continuation tracks them; 1e-6 is
        # the spread between copies lambda + i k omega at H = 8, far below the stale-matrix error)
        err = max(np.min(np.abs(pt.floquet.multipliers - mu)) for mu in fresh.multipliers)
        assert err < 1e-6
        old = pt.coefficients * (1 + 1e-3)  # an earlier Newton iterate is off by this much or more
        stale = compute_stability("hill", p, old, pt.omega, pt.V)
        assert np.max(np.abs(stale.multipliers - fresh.multipliers)) > 1e-6


def test_recomputing_a_stored_point_uses_its_own_jacobian(rig, rig_h8):
    """Trap 2: no cached Jacobian of another point leaks into a recomputation."""
    pts = rig_h8.branch.points
    a, b = pts[8], pts[25]
    fa1 = point_stability(rig, a, 8, "hill")
    fb = point_stability(rig, b, 8, "hill")
    fa2 = point_stability(rig, a, 8, "hill")
    assert np.array_equal(fa1.multipliers, fa2.multipliers)
    for f, pt in ((fa1, a), (fb, b)):
        assert max(np.min(np.abs(pt.floquet.multipliers - mu)) for mu in f.multipliers) < 1e-6
    assert fa1.mu_max != pytest.approx(fb.mu_max, rel=1e-3)


def test_continuation_with_each_stability_method(rig):
    """Koopman and time-domain stability give the same stable/unstable split as Hill at H = 8."""
    res = {}
    for m in ("hill", "koopman", "time"):
        br = Continuation(rig, 8, m, v_max=18.0, max_step=0.1).run()
        res[m] = br
        assert len(br.stability_changes) == 1 and br.stability_changes[0]["kind"] == "fold"
    Vh = res["hill"].stability_changes[0]["V"]
    assert res["koopman"].stability_changes[0]["V"] == pytest.approx(Vh, rel=1e-6)
    assert res["time"].stability_changes[0]["V"] == pytest.approx(Vh, rel=1e-6)


@pytest.mark.parametrize("H,tol", [(8, 1e-5), (12, 1e-10)])
def test_tracked_hill_equals_dense_hill(rig, H, tol):
    """The root-tracking Hill path (used during continuation) against the dense eigen-solution.

    Both solve the same truncated Hill problem; at H = 8 the tracker may follow another copy
    lambda + i k omega of an exponent than the dense sorting picks, whose multiplier differs by
    the truncation error (~1e-6 measured); at H = 12 they agree to rounding.
    The trivial multiplier is compared apart: the tracker holds it at exactly 1 (its exponent is
    exactly 0 for the converged polynomial problem), the dense eigensolver reports it within the
    solution's Newton tolerance and its own rounding (1e-10 ... 2e-7 measured, the latter at the
    fold, where it is a double eigenvalue).
    """
    cont = Continuation(rig, H, "hill", v_max=22.0, max_step=0.015)
    br = cont.run()
    assert cont._tracker.n_tracked > 0.8 * len(br)
    for pt in br.points:
        dense = compute_stability("hill", cont.problem, pt.coefficients, pt.omega, pt.V)
        if pt.kind == "fold":
            # +1 is a double multiplier at the fold: the dense eigensolver splits it by ~sqrt(eps)
            # (2e-7 measured), the tracker (trivial root deflated) puts the critical one on it
            assert abs(pt.floquet.critical - 1.0) < 1e-6
            assert np.sum(np.abs(dense.multipliers - 1.0) < 1e-6) == 2
            continue
        err = max(np.min(np.abs(pt.floquet.nontrivial - mu)) for mu in dense.nontrivial)
        assert err < tol
        assert pt.floquet.trivial_error <= dense.trivial_error + 1e-9


def test_low_order_hill_does_not_count_the_trivial_multiplier_twice():
    """rig-cfg1 at H = 5, 19 m/s: the truncated copies of the trivial exponent sit at
    0.0044 +- 15.5267i (omega = 15.5284); taking both made mu_max = 1.0018 (false instability).
    The stable LCO's time-domain mu_max is 0.4821."""
    from flutterlab import get_model

    sys_ = get_model("rig-cfg1")
    cont = Continuation(sys_, 5, "hill", v_max=20.0)
    cont.run()
    (pt,) = cont.points_at_speed(19.0)
    ref = time_stability(sys_, pt.V, pt.initial_state(), pt.period)
    dense = compute_stability("hill", cont.problem, pt.coefficients, pt.omega, pt.V)
    assert ref.mu_max == pytest.approx(0.4821, abs=1e-3)
    assert dense.mu_max == pytest.approx(ref.mu_max, abs=2e-3)  # H = 5 truncation
    assert pt.floquet.mu_max == pytest.approx(ref.mu_max, abs=2e-3)


@pytest.mark.parametrize("sorting,tol", [("imag", 1e-7), ("hybrid", 1e-7), ("weight", 5e-5)])
def test_hill_sorting_rules_against_time_domain(rig, rig_h8, sorting, tol):
    """All three selection rules find the right classes on the rig at H = 8; the copy nearest the
    real axis ("imag", "hybrid") is the better converged one (measured 8e-9 against 1.6e-6)."""
    for V in SPEEDS:
        for pt in rig_h8.points_at_speed(V):
            ref = time_stability(rig, pt.V, pt.initial_state(), pt.period)
            f = compute_stability("hill", rig_h8.problem, pt.coefficients, pt.omega, pt.V, hill_sorting=sorting)
            assert _match_error(f.multipliers, ref.multipliers) < tol


def test_bad_sorting_name(rig):
    from flutterlab.errors import ParameterError

    with pytest.raises(ParameterError, match="hill_sorting"):
        Continuation(rig, 5, "hill", hill_sorting="alphabetical")


def _spectrum(classes, omega, err, K=2):
    """A Hill-like spectrum: the copies ``c + i k omega + err(c, k)`` (|k| <= K) of each class ``c``, with the
    conjugate of every eigenvalue in it (the Hill matrix of a real system)."""
    lam = [c + 1j * k * omega + err(c, k) for c in classes for k in range(-K, K + 1)]
    lam += [np.conj(z) for z in lam if abs(z.imag) > 0 and not any(abs(np.conj(z) - y) < 1e-12 for y in lam)]
    return np.array(lam)


def test_imag_selection_keeps_both_members_of_a_pair_at_the_strip_edge(monkeypatch):
    """A conjugate pair a +- i b with 2 b = 0.996 omega (TR9 at H = 5 has them, see
    tests/test_tiltrotor_continuation.py): the two members pass the loose copy test of each other, and the copies of
    each class differ from the exact ones by a truncation error growing with |k| (2e-3 omega per harmonic).  The
    selection must report the pair itself, closed under conjugation, not one member and a copy of the other's
    class; the old rule (hill.CONJUGATE_TOL off) did the latter, which this check catches."""
    from flutterlab.stability import hill

    omega, a, b = 10.0, -1.0, 0.498 * 10.0
    err = lambda c, k: 2e-3 * omega * abs(k) * (1 + 1j)  # noqa: E731
    lam = _spectrum([0.0, -3.0, a + 1j * b], omega, err)
    pick = select_exponents(lam, -np.abs(lam.imag), omega, 4)
    got = np.sort_complex(lam[pick])
    np.testing.assert_allclose(got, np.sort_complex([-3.0, a - 1j * b, a + 1j * b, 0.0]), atol=1e-12)
    monkeypatch.setattr(hill, "CONJUGATE_TOL", -1.0)
    old = lam[select_exponents(lam, -np.abs(lam.imag), omega, 4)]
    assert np.abs(old[:, None] - old.conj()[None, :]).min(axis=1).max() > 1e-3  # not closed: one member and a copy


def test_selection_counts_a_self_conjugate_class_once():
    """A negative real multiplier: the class a + i omega / 2 is its own conjugate (its copies k and -k-1 are
    conjugates), up to a truncation error of 1e-4 omega.  Its conjugate is a copy, not a pair's other member: the
    selection takes the class once and the next classes in the other slots, even when the conjugate is offered
    right after the first member (weights that rank it second)."""
    omega, a = 10.0, -0.5
    delta = {0: -1e-4, -1: 1e-4, 1: -3e-4, -2: 3e-4, 2: -6e-4, -3: 6e-4}
    X = [a + 1j * (omega / 2 + k * omega + delta[k] * omega) for k in range(-3, 3)]  # X[3] is k = 0, X[2] k = -1
    assert abs(X[2] - np.conj(X[3])) < 1e-12
    lam = np.array(X + [0.0, -2.0, -2.0 + 1j * omega, -2.0 - 1j * omega, 1j * omega, -1j * omega])
    weights = np.zeros(len(lam))
    weights[[3, 2, 6, 7]] = [4.0, 3.0, 2.0, 1.0]  # X_0, its conjugate, then the classes 0 and -2
    got = lam[select_exponents(lam, weights, omega, 3)]
    assert sum(abs(z.real - a) < 1e-9 for z in got) == 1
    assert any(abs(z + 2.0) < 1e-12 for z in got) and any(abs(z) < 1e-12 for z in got)
