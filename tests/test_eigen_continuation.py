"""The eigen-decomposition of Q(V) continued by Newton's method (flutterlab._eigen_continuation), against LAPACK's
geev at every speed (the independent solution).

* Along a speed sweep of a 140-state random model every continued eigenvalue must equal geev's to 1e-12 of the
  largest modulus, and the receptance residues ``(E_v x_i)(y_i^T q_n)`` to 1e-11 of the largest: both are
  rounding-level agreements for a matrix whose eigenvector matrix has condition number of order 10^2 (measured
  at 400 states: 1.1e-14 and 1.4e-13).  The largest entry of the residual ``Q Xc - Xc diag(nu)`` must be at most
  1e-14 of the largest entries of Q and Xc (rounding; measured 2.1e-17 here, geev's own 1.3e-16).
* Where two real eigenvalues meet and leave as a conjugate pair, the continuation cannot follow (its real form
  has a fixed number of pairs): it must decline there, and wherever it does answer, the answer must be geev's.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from flutterlab._eigen_continuation import EigenContinuation, real_form

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("random_model", ROOT / "bench" / "random_model.py")
random_model = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(random_model)


def _matched(nu, ref):
    """``ref`` reordered to ``nu`` (nearest, a permutation)."""
    j = np.abs(nu[:, None] - ref[None, :]).argmin(axis=1)
    assert len(set(j.tolist())) == len(j), "the continued eigenvalues are not a permutation of geev's"
    return j


def test_the_continued_decomposition_is_geevs_along_a_sweep():
    s = random_model.random_second_order(70, seed=1)  # 140 states
    rows = np.asarray(s.nl_state_index)
    ec = EigenContinuation()
    V0 = 30.0
    assert ec.start(V0, *np.linalg.eig(s.Q(V0)))
    # uneven steps, forward and back (a fold), as a branch asks
    speeds = V0 + np.cumsum([0.001, 0.004, 0.01, 0.02, 0.03, 0.03, 0.05, -0.01, -0.03, -0.05, 0.2])
    for V in speeds:
        Q, qn = s.Q(V), s.q_n(V)
        out = ec(Q, V)
        assert out is not None, f"declined at V = {V}"
        nu, Xr = out
        r, p = ec.structure
        Xc = EigenContinuation.complex_vectors(Xr, r, p)
        ref, Phi = np.linalg.eig(Q)
        j = _matched(nu, ref)
        big = np.abs(ref).max()
        assert np.abs(nu - ref[j]).max() <= 1e-12 * big
        assert np.abs(Q @ Xc - Xc * nu).max() <= 1e-14 * np.abs(Q).max() * np.abs(Xc).max()
        Cm, Bm = EigenContinuation.modal(Xr, r, p, rows, qn)
        res = Cm[0] * Bm[:, 0]
        res_ref = Phi[rows[0]] * np.linalg.solve(Phi, qn[:, 0])
        assert np.abs(res - res_ref[j]).max() <= 1e-11 * np.abs(res_ref).max()
    assert ec.n_declined == 0 and ec.n_continued == len(speeds)
    assert ec.n_steps <= 2 * len(speeds)  # quadratic convergence from the extrapolated start


def _meeting(t, n=60, seed=3):
    """A real n x n matrix with two real eigenvalues -1 +- sqrt(t) for t > 0 (a pair -1 +- i sqrt(-t) for t < 0),
    the others well apart, in a random basis."""
    rng = np.random.default_rng(seed)
    S = rng.standard_normal((n, n)) + n * np.eye(n)
    D = np.zeros((n, n))
    D[0, 1], D[1, 0], D[1, 1] = 1.0, t - 1.0, -2.0
    others = -3.0 - np.arange(n - 2)
    D[2:, 2:] = np.diag(others)
    return S @ D @ np.linalg.inv(S)


def test_it_declines_where_two_real_eigenvalues_meet_and_answers_right_elsewhere():
    ec = EigenContinuation()
    ts = np.concatenate([np.linspace(0.04, 1e-4, 12), np.linspace(-1e-4, -0.04, 12)])
    declined, answered = [], 0
    for k, t in enumerate(ts):
        Q = _meeting(t)
        out = ec(Q, float(k))
        ref, Phi = np.linalg.eig(Q)
        if out is None:
            declined.append(t)
            assert ec.start(float(k), ref, Phi)
            continue
        answered += 1
        nu, _ = out
        j = _matched(nu, ref)
        assert np.abs(nu - ref[j]).max() <= 1e-10 * np.abs(ref).max()
    assert declined[0] == ts[0]  # nothing to continue from
    assert any(abs(t) < 0.01 for t in declined[1:]), "no decline near the meeting point"
    assert answered >= 8  # far from the meeting point (DECLINE_LIMIT declines in a row pause it for a few speeds)


def test_the_real_form_needs_exact_conjugate_pairs():
    Q = _meeting(-0.5, n=8)
    nu, Phi = np.linalg.eig(Q)
    Xr, r, p = real_form(nu, Phi)
    assert (r, p) == (6, 1)
    Xc = EigenContinuation.complex_vectors(Xr, r, p)
    assert np.abs(Q @ Xc - Xc * np.concatenate([nu[nu.imag == 0], nu[nu.imag > 0], nu[nu.imag < 0]])).max() < 1e-12
    Phi2 = Phi.copy()
    k = int(np.flatnonzero(nu.imag != 0)[0])
    Phi2[0, k] *= 1 + 1e-15j  # no longer the conjugate of its partner to the bit
    assert real_form(nu, Phi2) is None


@pytest.mark.parametrize("dofs", [30])
def test_the_tracker_continues_the_decomposition_on_large_models(dofs):
    """The tracker's p'/p pieces from the continued decomposition give the Floquet exponents of the dense Hill
    method (tests/test_large_models.py checks mu_max against it point by point); here: the path is taken."""
    from flutterlab.continuation import Continuation
    from flutterlab.stability import methods
    from flutterlab.stability.hill import hill_stability

    s = random_model.random_second_order(dofs, seed=0)
    c = Continuation(s, 6, methods.TrackedHill(dense_max=10), max_points=10)
    b = c.run()
    ec = c._tracker.eigen_continuation
    assert ec is not None and ec.n_continued >= len(b.points) - 2 and ec.n_declined == 0
    p = c.problem
    pt = b.points[-1]
    fl = hill_stability(p, p.aft(pt.coefficients)[1], pt.omega, pt.V)
    assert pt.mu_max == pytest.approx(fl.mu_max, rel=1e-9)


def test_repeated_eigenvalues_decline_and_then_pause():
    """A matrix whose eigenvalues are all double (two identical subsystems) cannot be continued (F divides by a zero
    gap): every try declines, and after DECLINE_LIMIT declines in a row the next DECLINE_PAUSE speeds are left to
    LAPACK without Newton steps spent in vain."""
    from flutterlab import _eigen_continuation as mod

    rng = np.random.default_rng(5)
    A = rng.standard_normal((20, 20))
    S = rng.standard_normal((40, 40)) + 40 * np.eye(40)
    ec = EigenContinuation()
    steps, nones = [], 0
    for k in range(mod.DECLINE_LIMIT + mod.DECLINE_PAUSE):
        D = np.kron(np.eye(2), A + 0.001 * k * np.eye(20))
        Q = S @ D @ np.linalg.inv(S)
        before = ec.n_steps
        out = ec(Q, float(k))
        steps.append(ec.n_steps - before)
        if out is None:
            nones += 1
            ec.start(float(k), *np.linalg.eig(Q))
    assert nones == len(steps)  # never a continued answer
    assert ec.n_declined == mod.DECLINE_LIMIT  # then paused: no more tries
    assert sum(steps[mod.DECLINE_LIMIT + 1:]) == 0
