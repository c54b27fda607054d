"""Large linear parts (issue #13, target 4): the Hessenberg condensation and the Hill root tracker without
its dense fallback, each against an independent solution of the same problem.

* The harmonic condensation by one Hessenberg reduction of Q(V) per speed must give the bordered LU's
  ``Y, W, dW/domega, dW/dV`` (tolerance 1e-11 relative: both are backward-stable solves of the same
  systems; measured 5e-14 at 400 states).
* The tracked Hill method on a model whose Hill matrix is above ``APPROXIMATE_ABOVE`` may leave exponents
  deep inside the unit circle approximate; every mu_max it reports must equal the dense Hill method's at
  the same orbit (tolerance 1e-9 relative: the tracker converges the exponents to 1e-10 omega, i.e. the
  multipliers to about 1e-9; measured 1.1e-12), every verdict must agree, multipliers above DEEP_MU must
  agree to 1e-7 (measured 3.8e-10), and the branch must say at how many points it left some approximate.
* Above ``dense_max`` a point the tracker cannot follow gets no multipliers, and the branch says so.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from flutterlab.continuation import Continuation
from flutterlab.hbm import residual as hbm_residual
from flutterlab.hbm.residual import HBMProblem
from flutterlab.stability import methods
from flutterlab.stability.hill import hill_stability
from flutterlab.stability.hill_tracking import DEEP_MU

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("random_model", ROOT / "bench" / "random_model.py")
random_model = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(random_model)


@pytest.fixture(scope="module")
def model30():
    return random_model.random_second_order(30, seed=0)


@pytest.mark.parametrize("compiled", [True, False], ids=["bordered-kernel", "banded-lapack"])
def test_hessenberg_condensation_equals_the_bordered_lu(monkeypatch, compiled):
    if compiled and not hbm_residual._COMPILED:
        pytest.skip("compiled path turned off by FLUTTERLAB_PURE_PYTHON")
    monkeypatch.setattr(hbm_residual, "_COMPILED", compiled)  # False: the banded Schur route of a C-less install
    s = random_model.random_second_order(70, seed=1)  # 140 states: above HESSENBERG_STATE
    p = HBMProblem(s, 6)
    assert p.n >= hbm_residual.HESSENBERG_STATE
    for omega, V in ((12.0, 30.0), (9.5, 41.0), (0.7, 5.0)):
        p._mat_V = None
        hess = p.condense(omega, V)
        assert p._condense_hessenberg(omega, *p.matrices(V)[::2]) is not None  # the Hessenberg path ran
        monkeypatch.setattr(hbm_residual, "HESSENBERG_STATE", 10 ** 9)
        p._mat_V = None
        lu = p.condense(omega, V)
        monkeypatch.setattr(hbm_residual, "HESSENBERG_STATE", 120)
        for name in ("Y", "W", "dW_domega", "dW_dV"):
            a, b = getattr(hess, name), getattr(lu, name)
            assert np.abs(a - b).max() <= 1e-11 * np.abs(b).max(), name


def _bordered(Hs, sigma, b, c):
    n, m = b.shape
    B = np.zeros((n + m, n + m), dtype=complex)
    B[:n, :n] = sigma * np.eye(n) - np.triu(Hs, -1)
    B[:n, n:] = -b
    B[n:, :n] = c.T
    return B


@pytest.mark.skipif(not hbm_residual._COMPILED, reason="compiled path turned off by FLUTTERLAB_PURE_PYTHON")
def test_the_compiled_bordered_hessenberg_solves_are_dense_ones():
    """flutterlab.hbm._hessenberg's O(n^2) LU of each bordered Hessenberg matrix against numpy's dense solves of the
    same matrices: at 400 states at the Hopf point (where the shifted matrix of k = 1 is singular and the bordered one
    has condition numbers up to 4e7) and away from it, and on a random Hessenberg matrix with two border rows.
    Tolerance 1e-11 relative: both are backward stable, so they agree to the condition number times the rounding
    (measured 7.9e-13 at the Hopf point, 1e-13 elsewhere)."""
    import scipy.linalg
    from flutterlab.hbm._hessenberg import bordered_solves

    from flutterlab.linear import linear_analysis

    s = random_model.random_second_order(200, seed=0)
    hopf = linear_analysis(s).first_flutter()
    Q = s.Q(hopf.V)
    Hs, U = scipy.linalg.hessenberg(Q, calc_q=True)
    cases = [(Hs, U.T @ s.q_n(hopf.V), np.ascontiguousarray(U[s.nl_state_index].T), w) for w in (hopf.omega, 3.3)]
    rng = np.random.default_rng(0)
    cases.append((np.triu(rng.standard_normal((50, 50)), -1), rng.standard_normal((50, 2)),
                  rng.standard_normal((50, 2)), 0.7))
    for H_, b, c, omega in cases:
        n, m = b.shape
        y, x = bordered_solves(H_, omega, 9, b, c)
        e = np.zeros((n + m, m))
        e[n:] = np.eye(m)
        for k in range(9):
            B = _bordered(H_, 1j * k * omega, b, c)
            for got, ref in ((y[k], np.linalg.solve(B, e)), (x[k], np.linalg.solve(B.T, e))):
                assert np.abs(got - ref).max() <= 1e-11 * np.abs(ref).max(), (n, k)
    # a singular bordered matrix (a zero row and column in Hs and in the border: an exact zero pivot) is reported
    Hz, bz, cz = Hs.copy(), cases[0][1].copy(), cases[0][2].copy()
    Hz[:, 0] = 0.0
    Hz[0, :] = 0.0
    bz[0] = 0.0
    cz[0] = 0.0
    assert bordered_solves(Hz, 1.0, 3, bz, cz) is None


def test_hessenberg_condensation_at_the_hopf_point():
    """At the Hopf point i omega_H is an eigenvalue of Q: the shifted matrix of k = 1 is singular.  The compiled
    bordered Hessenberg route stays regular there and must give the dense bordered inverse's condensation (1e-11, as
    above); the banded Schur route (pure Python) declines, and the dense bordered LU is used."""
    from flutterlab.linear import linear_analysis

    s = random_model.random_second_order(70, seed=1)
    c = linear_analysis(s).first_flutter()
    p = HBMProblem(s, 4)
    Q, _, qn, _ = p.matrices(c.V)
    hess = p._condense_hessenberg(c.omega, Q, qn)
    if not hbm_residual._COMPILED:
        assert hess is None
    else:
        Y, W, Bn = hess
        n, K = p.n, p.harmonics + 1
        B = np.zeros((K, n + p.m, n + p.m), dtype=complex)
        B[:, :n, :n] = 1j * c.omega * np.arange(K)[:, None, None] * np.eye(n) - Q
        B[:, :n, n:] = -qn
        B[:, n:, :n] = p._Ev
        Binv = np.linalg.inv(B)
        for got, ref in ((Y, Binv[:, :n, n:]), (W, Binv[:, n:, n:]), (Bn, Binv[:, n:, :n])):
            assert np.abs(got - ref).max() <= 1e-11 * np.abs(ref).max()
    cond = p.condense(c.omega, c.V)
    assert np.isfinite(cond.W).all()


def test_tracked_hill_with_approximate_deep_exponents_equals_dense(model30):
    c = Continuation(model30, 8, methods.TrackedHill(dense_max=10, approximate_above=500), max_points=25)
    b = c.run()
    tr = c._tracker
    assert tr.n_dense == 0 and tr.n_approximate > 0, "the approximate path was not exercised"
    assert f"at {tr.n_approximate} point(s) some Floquet exponents deep inside" in b.message
    p = c.problem
    checked = 0
    for pt in b.points[::4]:
        if pt.floquet is None:
            continue
        fl = hill_stability(p, p.aft(pt.coefficients)[1], pt.omega, pt.V)
        assert pt.mu_max == pytest.approx(fl.mu_max, rel=1e-9)
        assert pt.floquet.stable == fl.stable
        big_dense = np.sort_complex(fl.multipliers[np.abs(fl.multipliers) > DEEP_MU])
        big_tracked = np.sort_complex(pt.floquet.multipliers[np.abs(pt.floquet.multipliers) > DEEP_MU])
        assert big_tracked.shape == big_dense.shape
        assert np.abs(big_tracked - big_dense).max() < 1e-7
        checked += 1
    assert checked >= 4


def test_points_the_tracker_cannot_follow_have_no_multipliers(model30, monkeypatch):
    """A tracker that fails at every point after the first, with no dense fallback allowed: those points
    are blank ("not computed"), never a guessed verdict, and the message counts them."""
    from flutterlab.stability.hill_tracking import HillTracker

    calls = {"n": 0}
    real = HillTracker._track

    def failing(self, *a, **k):
        calls["n"] += 1
        return real(self, *a, **k) if calls["n"] == 1 else None

    monkeypatch.setattr(HillTracker, "_track", failing)
    c = Continuation(model30, 6, methods.TrackedHill(dense_max=10), max_points=6)
    b = c.run()
    assert b.points[0].floquet is not None  # the Hopf start, seeded from the linear system
    assert all(pt.floquet is None for pt in b.points[1:])
    assert all(np.isnan(pt.mu_max) for pt in b.points[1:])
    assert f"stability not computed at {c._tracker.n_skipped} point(s)" in b.message
    assert c._tracker.n_skipped >= len(b.points) - 1
