"""The compiled Newton corrector (flutterlab.hbm._corrector, issue #13) against the pure-Python path.

Independent truth here is the Python implementation of the same equations (HBMProblem.residual, which the
branch references and the time-domain checks of tests/test_continuation.py validate): the compiled residual, its
Jacobian and its condensation must equal it to rounding, and a whole branch computed with the compiled corrector must
be the branch of the Python loop.

Tolerances: the residual and Jacobian to 1e-12 relative to their largest entry (the two sum in different orders;
measured 2e-16 on the rig, 2e-15 on TR9); a branch's V, omega and amplitudes to 1e-9 relative and mu_max to 1e-8
(Newton stops at newton_tol = 1e-10 in scaled variables, so two correctors that differ by rounding may stop one
iterate apart; measured: V and amplitudes to 4e-15 on the rig at H = 8 and TR9 at H = 5 and 8, mu_max to 1.7e-10 at the
rig's fold, where a rounding moves the double multiplier 1 by its square root, 3e-12 elsewhere), point kinds and
stability flags equal.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.continuation import Continuation
from flutterlab.errors import ConvergenceError
from flutterlab.hbm import compiled
from flutterlab.hbm.residual import HBMProblem
from flutterlab.stability import hill_tracking

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE and os.environ.get("FLUTTERLAB_PURE_PYTHON"),
                                reason="compiled path turned off by FLUTTERLAB_PURE_PYTHON")


def test_the_compiled_corrector_is_built_by_the_install():
    # `pip install -e .` (the README's set-up) compiles it; an install without it would silently be 3x slower
    assert compiled.AVAILABLE, "flutterlab.hbm._corrector is not built: run pip install -e . with a C compiler"
    import flutterlab.linear as lin
    from flutterlab.stability import hill_tracking as ht

    assert lin._track_rows is not None and lin._sign_changes_c is not None, "flutterlab._scan is not built"
    assert ht._compiled_track is not None, "flutterlab.stability._hill_track is not built"
    import importlib.util

    assert importlib.util.find_spec("flutterlab.hbm._hessenberg") is not None, "flutterlab.hbm._hessenberg is not built"


@pytest.mark.parametrize("name, H", [("rig-cfg1-lee", 8), ("tr9", 8), ("aerofoil-r1", 5)])
def test_compiled_residual_equals_the_python_one(name, H):
    rng = np.random.default_rng(3)
    p = HBMProblem(get_model(name), H)
    c = compiled.corrector_for(p)
    for omega, V in ((20.0, 15.0), (7.3, 180.0)):
        a = rng.normal(size=p.size) * 0.02
        R, J, cond, dF = p.residual(a, omega, V)
        R2, J2, (Y, W, dWo, dWV), dF2 = c.residual(np.r_[a, omega, V])
        assert np.abs(R2 - R).max() <= 1e-12 * np.abs(R).max()
        assert np.abs(J2 - J).max() <= 1e-12 * np.abs(J).max()
        assert np.abs(dF2 - dF).max() <= 1e-12 * max(np.abs(dF).max(), 1.0)
        for got, ref in ((Y, cond.Y), (W, cond.W), (dWo, cond.dW_domega), (dWV, cond.dW_dV)):
            assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
        # TR9 (18 states) is condensed through Q's Hessenberg form, its flap spring and its Q(V) evaluated in C, so this
        # compares those paths (the two speeds 15 and 180 m/s: lambda = V / (Omega R) from 0.08 to 1); the rig and the
        # aerofoil (6 and 4 states) keep the bordered LU, the Polynomial path and their polynomial Q(V)
        assert bool(c.hessenberg_harmonics()) == (name == "tr9") and c.flap == (name == "tr9")
        assert c.tr9q == (name == "tr9")


def _run(name, H, compiled_on, stability="hill", corrector_on=None, **kw):
    """A branch with both compiled kernels (the corrector and the Hill root iteration) or with neither;
    ``corrector_on`` sets the corrector apart from the root iteration."""
    corrector_on = compiled_on if corrector_on is None else corrector_on
    saved = hill_tracking._compiled_enabled
    try:
        if not compiled_on:
            hill_tracking._compiled_enabled = lambda: False
        cont = Continuation(get_model(name), H, stability, **kw)
        if not corrector_on:
            cont._corrector = None
        else:
            assert cont._corrector is not None
        br = cont.run()
    finally:
        hill_tracking._compiled_enabled = saved
    tr = getattr(cont, "_tracker", None)
    if tr is not None:
        # compiled where its blocks are at most 40 rows: m(2H+1), or m(H+1) for the harmonic families of symmetric
        # orbits (tests/test_symmetry.py)
        assert tr._compiled == (compiled_on and tr.problem.m <= 3 and tr.problem.m * (H + 1) <= 40 and tr.problem.n <= 60)
        assert tr._compiled_full == (tr._compiled and tr.problem.m * (2 * H + 1) <= 40)
    return br, tr


def _branch(name, H, compiled_on, **kw):
    return _run(name, H, compiled_on, **kw)[0]


@pytest.mark.parametrize("name, H, kw", [
    ("rig-cfg1-lee", 8, dict(v_max=22.0, max_step=0.013)),
    ("tr9", 5, dict(v_min=150.0, v_max=400.0, amplitude_max=0.6, check_stability_changes=False)),
])
def test_a_branch_with_the_compiled_corrector_is_the_python_one(name, H, kw):
    a, b = _branch(name, H, True, **kw), _branch(name, H, False, **kw)
    assert a.status == b.status and len(a.points) == len(b.points)
    assert [p.kind for p in a.points] == [p.kind for p in b.points]
    # a refined stability change sits on the unit circle (mu_max = 1 to the refinement's tolerance): its verdict is
    # rounding's choice (seen: 1 - 1e-13 against 1 + 1e-14 when the corrector condenses through Q's Hessenberg form),
    # so there both must be on the circle; everywhere else the verdicts must be the same
    for p, q in zip(a.points, b.points):
        if p.kind == "stability-change":
            assert abs(p.mu_max - 1.0) <= 1e-9 and abs(q.mu_max - 1.0) <= 1e-9
        else:
            assert p.stable == q.stable
    for attr in ("V", "omega"):
        x, y = np.array([getattr(p, attr) for p in a.points]), np.array([getattr(p, attr) for p in b.points])
        assert np.allclose(x, y, rtol=1e-9, atol=0)
    amp = lambda br: np.array([np.abs(p.coefficients).max() for p in br.points])  # noqa: E731
    assert np.allclose(amp(a), amp(b), rtol=1e-9, atol=1e-12)
    mu = lambda br: np.array([p.mu_max for p in br.points], dtype=float)  # noqa: E731
    assert np.allclose(mu(a), mu(b), rtol=0, atol=1e-8)
    assert [f["V"] for f in a.folds] == pytest.approx([f["V"] for f in b.folds], rel=1e-9)


def test_the_compiled_root_iteration_repairs_and_fails_as_the_python_one(monkeypatch):
    """TR9 at H = 5 (m (2H+1) = 33: compiled): its tracks split conjugate pairs into real roots, merge real ones,
    stall and rescue deep exponents (the tracker's docstring); the compiled iteration must take the same decisions at
    the same points: the same counts of each, the same failures by reason, the same dense fallbacks.  Both runs use
    the compiled corrector: the orbits are then the same bit for bit, whereas the Python corrector's differ by rounding
    (1e-13 m/s), which at a fold's trial points (a critical exponent 1e-8 1/s from the trivial one) can decide whether
    a track stalls (seen once in 102 tracks; the dense fallback then gives the same multipliers)."""
    kw = dict(v_min=150.0, v_max=400.0, amplitude_max=0.6, check_stability_changes=False)
    monkeypatch.setattr(hill_tracking, "EIG_CONTINUATION", False)  # LAPACK's eigenpairs on both, for the same reason
    (a, ta), (b, tb) = _run("tr9", 5, True, **kw), _run("tr9", 5, False, corrector_on=True, **kw)
    assert ta._compiled and not tb._compiled
    counts = lambda t: (t.n_split, t.n_merged, t.n_rescued, t.n_dense, t.n_tracked, t.n_approximate)  # noqa: E731
    assert counts(ta) == counts(tb)
    assert ta.failures == tb.failures
    assert ta.n_split + ta.n_merged + ta.n_rescued + sum(ta.failures.values()) > 0  # the test exercises the repairs
    mu = lambda br: np.array([p.mu_max for p in br.points], dtype=float)  # noqa: E731
    assert np.allclose(mu(a), mu(b), rtol=0, atol=1e-8)


def test_compiled_logderiv_equals_the_python_one():
    """The pieces of p'/p (the Toeplitz matrix of the Fourier coefficients of df/dx, the modal residues, Liouville's
    sum) and p'/p of the Hill characteristic polynomial at random points, m = 1 (rig) and m = 3 (TR9 at H = 3)."""
    from flutterlab.stability._hill_track import logderivs

    rng = np.random.default_rng(7)
    for name, H in (("rig-cfg1-lee", 8), ("tr9", 3)):
        cont = Continuation(get_model(name), H, "none")
        p = cont.problem
        a = rng.normal(size=(2 * H + 1, p.m)) * 0.05
        tr = hill_tracking.HillTracker(p)
        assert tr._compiled  # so that _setup below is the compiled one
        p.residual(a, 12.0, 20.0 if name != "tr9" else 200.0)  # the AFT samples of this orbit
        TG, base, Cm, Bm, liou = tr._setup(a, 12.0, 20.0 if name != "tr9" else 200.0)
        tr._compiled = False
        ref_pieces = tr._setup_new(a, 12.0, 20.0 if name != "tr9" else 200.0)
        for got, want in zip((TG, base, Cm, Bm), ref_pieces[:4]):  # the compiled setup against numpy's
            assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
        assert TG.shape == ref_pieces[0].shape
        assert liou == pytest.approx(ref_pieces[4], rel=1e-12, abs=1e-12)
        s = rng.normal(size=5) + 1j * rng.normal(size=5)
        ref = tr._logderiv(s, 12.0, TG, base, Cm, Bm)
        got = logderivs(s, TG, base, Cm, Bm)
        assert np.abs(got - ref).max() <= 1e-10 * np.abs(ref).max()


def test_compiled_newton_fails_as_the_python_one():
    """A corrector that cannot converge in one iteration raises the same error on both paths (and a failed branch
    keeps its points either way)."""
    msgs = []
    for on in (True, False):
        cont = Continuation(get_model("rig-cfg1-lee"), 5, "none", v_max=22.0, max_newton=1, newton_tol=1e-14)
        if not on:
            cont._corrector = None
        with pytest.raises(ConvergenceError) as exc:
            cont.run()
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]
    assert "does not converge" in msgs[0] or "no LCO found" in msgs[0]


def test_continued_eigenpairs_are_lapacks():
    """eig_continue (the compiled setup's eigenpairs of Q(V), continued by Newton from the last speed's) against
    numpy's eig: the same eigenvalues to 1e-13 of the spectrum's scale and eigenvectors to rounding (the residual of
    each pair); None (LAPACK decides) from a far start or for a repeated eigenvalue."""
    from flutterlab.stability._hill_track import eig_continue

    for name, V0, V1 in (("rig-cfg1-lee", 15.0, 15.02), ("tr9", 250.0, 250.5)):
        sys_ = get_model(name)
        nu0, P0 = np.linalg.eig(sys_.Q(V0))
        Q1 = sys_.Q(V1)
        nu, Phi = eig_continue(Q1, nu0, P0.astype(complex))
        ref = np.linalg.eigvals(Q1)
        scale = np.abs(ref).max()
        assert np.abs(nu[:, None] - ref[None, :]).min(axis=1).max() <= 1e-13 * scale
        assert np.abs(Q1 @ Phi - Phi * nu).max() <= 1e-13 * np.abs(Q1).sum(axis=0).max() * np.abs(Phi).max()
    assert eig_continue(np.diag([1.0, 1.0, 2.0]), np.array([1.0, 1.1, 2.0]), np.eye(3, dtype=complex)) is None


def test_continued_conjugate_pairs_are_the_bits_of_their_own_iteration():
    """eig_continue sets a pair whose start is the exact conjugate of an earlier one to that pair's conjugate: the same
    bits as iterating it (every operation commutes with conjugation), checked by reversing the order of the start, so
    that the other member of each complex pair is the one iterated."""
    from flutterlab.stability._hill_track import eig_continue

    for name, V0, V1 in (("rig-cfg1-lee", 15.0, 15.02), ("tr9", 250.0, 250.5)):
        sys_ = get_model(name)
        nu0, P0 = np.linalg.eig(sys_.Q(V0))
        assert np.any(nu0.imag != 0)
        Q1 = sys_.Q(V1)
        nu, Phi = eig_continue(Q1, nu0, P0.astype(complex))
        rev = np.arange(len(nu0))[::-1]
        nu_r, Phi_r = eig_continue(Q1, nu0[rev], P0[:, rev].astype(complex))
        assert np.array_equal(nu_r, nu[rev]) and np.array_equal(Phi_r, Phi[:, rev])


def test_the_compiled_edge_allowance_is_the_python_one(monkeypatch):
    """The compiled track's Liouville allowance at the strip's edge (_hill_track.edge_allowance) equals
    hill_tracking.edge_allowance exactly, on exponents spread over several strips and on ones placed at the edge of
    EDGE_REACH, and follows a change of EDGE_REACH (the tests set it to 0)."""
    from flutterlab.stability._hill_track import edge_allowance_of

    rng = np.random.default_rng(5)
    omega = 37.3
    lam = list(rng.normal(0, 5, 40) + 1j * rng.uniform(-3 * omega, 3 * omega, 40))
    lam += [1j * omega * (0.5 + d) for d in (-0.0300001, -0.0299999, 0.0, 0.0299999, 0.0300001)]
    lam += [-2.0 - 1j * omega * 1.49, 3.0 + 0.0j]
    for reach in (hill_tracking.EDGE_REACH, 0.0, 0.2):
        monkeypatch.setattr(hill_tracking, "EDGE_REACH", reach)
        assert edge_allowance_of(lam, omega) == hill_tracking.edge_allowance(lam, omega)
    assert hill_tracking.edge_allowance(lam, omega) > 0


def test_the_trackers_eigenpairs_are_numpys_and_bad_matrices_are_refused():
    """_eig_real (numpy's geev kernel without np.linalg.eig's wrapper) gives np.linalg.eig's eigenpairs bit for bit on
    the models' Q(V) (TR9's 18 states, the rig's 6) and a matrix with a complex spectrum; a non-finite entry raises
    LinAlgError as np.linalg.eig does."""
    from flutterlab.stability.hill_tracking import _eig_real

    mats = [get_model("tr9").Q(250.0), get_model("rig-cfg1-lee").Q(15.0),
            np.random.default_rng(3).standard_normal((18, 18))]
    for Q in mats:
        nu, Phi = _eig_real(Q)
        nu0, Phi0 = np.linalg.eig(Q)
        assert nu.dtype == Phi.dtype == np.complex128
        assert np.array_equal(nu, nu0.astype(complex)) and np.array_equal(Phi, Phi0.astype(complex))
    for bad in (np.nan, np.inf):
        Q = mats[0].copy()
        Q[3, 4] = bad
        with pytest.raises(np.linalg.LinAlgError):
            _eig_real(Q)


@pytest.mark.parametrize("compiled_on", [True, False])
def test_the_refined_fold_is_tracked_not_solved_densely(compiled_on):
    """At a refined fold the critical exponent meets the fixed trivial one (a double root of the Hill determinant):
    its iterates wander at the rounding floor and the track stalls.  The fold point's stalled track is accepted when
    the only unconverged exponents lie within FOLD_NEAR * omega of the trivial one (hill_tracking.FOLD_NEAR), on both
    paths: the rig diagram at H = 8 then needs no dense Hill matrix at all, and the fold's multiplier is 1 to the
    accuracy any method has there (the dense method's own value moves by 1e-7 between two evaluations of the same
    point: a double root's square-root sensitivity to rounding).

    The rescue is seen when the fold's track starts from the last branch point's exponents; since transient points
    start from the interpolation of the tracked history (HillTracker._interpolate) the fold's track converges without
    it (measured mu_max 1 - 1.09e-7 on both paths).  Both are checked."""
    saved = hill_tracking.HillTracker._interpolate
    for interpolated in (False, True):
        if not interpolated:
            hill_tracking.HillTracker._interpolate = lambda self, s: None
        try:
            br, tr = _run("rig-cfg1-lee", 8, compiled_on, v_max=22.0, max_step=0.013)
        finally:
            hill_tracking.HillTracker._interpolate = saved
        assert tr.n_fold_rescued == (0 if interpolated else 1) and tr.n_dense == 0 and tr.n_approximate == 0
        fold = [p for p in br.points if p.kind == "fold"]
        assert len(fold) == 1 and abs(fold[0].mu_max - 1.0) < 1e-6
        assert "approximate" not in br.message


def test_lapack_comes_from_scipy_without_importing_scipy_linalg():
    """flutterlab._lapack reads zgetrf/zgetri/dgetrf/dgetrs from scipy's cython_lapack capsules: in a fresh process
    a TR9 corrector takes them (18 states >= LAPACK_STATE) and scipy.linalg's package is not imported (0.35 s here);
    a rig corrector (6 states) does not load them at all."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from flutterlab import get_model\n"
            "from flutterlab.hbm import compiled\n"
            "from flutterlab.hbm.residual import HBMProblem\n"
            "c = compiled.corrector_for(HBMProblem(get_model('rig-cfg1-lee'), 8))\n"
            "print(c.use_lapack, 'scipy.linalg.cython_lapack' in sys.modules)\n"
            "c = compiled.corrector_for(HBMProblem(get_model('tr9'), 8))\n"
            "print(c.use_lapack, 'scipy.linalg' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "True", "False"]


def test_the_lapack_newton_solve_gives_the_loops_branch():
    """TR9's beta_0 branch at H = 5 with the corrector's Newton matrix (53 rows) solved by LAPACK and by the loops:
    the same branch to the tolerances of the module docstring."""
    kw = dict(v_min=150.0, v_max=400.0, amplitude_max=0.6, check_stability_changes=False)
    runs = []
    for lapack in (True, False):
        cont = Continuation(get_model("tr9"), 5, "hill", **kw)
        assert cont._corrector.use_lapack  # 18 states: the corrector was made with LAPACK, the loops are the switch-off
        cont._corrector.use_lapack = lapack
        runs.append(cont.run())
    a, b = runs
    assert a.status == b.status and len(a.points) == len(b.points)
    for attr in ("V", "omega"):
        x, y = np.array([getattr(q, attr) for q in a.points]), np.array([getattr(q, attr) for q in b.points])
        assert np.allclose(x, y, rtol=1e-9, atol=0)
    assert np.allclose([q.mu_max for q in a.points], [q.mu_max for q in b.points], rtol=0, atol=1e-8)


def test_the_compiled_prediction_is_the_python_one_with_its_structure_test(monkeypatch):
    """_hill_track.predict (the compiled track's start: the Lagrange extrapolation of the tracked exponents, then
    hill_tracking.structure_changed's test in C) equals HillTracker._predict bit for bit at every point of TR9's whirl
    branch at H = 8, whose pairs split into real exponents and merge again (the test keeps roots at some points)."""
    from flutterlab.linear import linear_analysis
    from flutterlab.stability import _hill_track

    kept = []
    orig = hill_tracking.structure_changed

    def counting(hist, pred):
        k = orig(hist, pred)
        kept.append(k)
        return k

    compared = []
    orig_track = hill_tracking.HillTracker._track

    def checked(self, a, omega, V, symmetric=True, predict=True, **kw):
        if predict and self._compiled and self._lam is not None:
            got = _hill_track.predict(self)
            want = self._predict()
            if want is None:
                assert got is None
            else:
                assert np.array_equal(got, want)
                compared.append(1)
        return orig_track(self, a, omega, V, symmetric, predict, **kw)

    monkeypatch.setattr(hill_tracking, "structure_changed", counting)
    monkeypatch.setattr(hill_tracking.HillTracker, "_track", checked)
    s = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    on = linear_analysis(s, 150.0, 450.0).onsets
    br = Continuation(s, 8, "hill", hopf=on[1], v_min=150.0, v_max=350.0, amplitude_max=1.0).run()
    assert len(br) > 50 and len(compared) > 50
    assert sum(kept) > 0  # roots whose structure changed were kept at some points
