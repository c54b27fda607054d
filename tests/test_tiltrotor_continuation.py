"""TR9 tiltrotor: LCO continuation from the Hopf point, validated against the time domain (issue #5).

Truth set: dataset 2 of thesis Table 6.2, (Kb2, Kb3) = (-20.04, 379.0).  Both thesis sets give a
subcritical branch from the beta_0 flutter onset (273.805 m/s, 1.819/rev) of the reconstruction
with one fold and a short stable stretch ending in a Neimark-Sacker bifurcation; set 2's stable
stretch is the wider one (258.03-264.87 m/s, set 1: 250.39-254.48 m/s), so it carries the stable
LCOs that time integration can check.  Range of interest 150-400 m/s.

Reference figures at H = 8 (measured, stated in the issue note and bench/results/tr9.json):

* fold 257.96993 m/s (H = 5..16 agree to 1e-5 m/s; H = 3, 4: 257.9625; only odd harmonics are
  excited by the odd flap spring, so H = 2k-1 and 2k give the same orbit);
* Neimark-Sacker points 258.027 m/s (to stable) and 264.865 m/s (to unstable); the branch is
  unstable everywhere else up to 400 m/s;
* stable LCO amplitudes agree with settled time integration to < 0.1 % (all nine DoFs);
* Hill multipliers (all 18) agree with time-domain monodromy of the shooting-converged orbit to
  < 1e-3 at H = 8 (3e-5 at 300 m/s); Koopman-Hill needs H = 12 for the same (at H = 8 its error
  is 2e-2 at 300 m/s, 5e-4 on the stable stretch).

The H <= 20 robustness run and the full harmonic-convergence study (thesis Fig. 6.7) are in
bench/bench_tr9.py; here H = 16 (slow-marked) and a light H = 3/5/8 convergence check.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from flutterlab import get_model
from flutterlab.continuation import Continuation, harmonic_convergence
from flutterlab.linear import linear_analysis
from flutterlab.stability import compute_stability, time_stability
from flutterlab.timedomain import settle_to_lco

KB2, KB3 = -20.04, 379.0  # truth set (thesis Table 6.2, dataset 2)
OPTS = dict(v_min=150.0, v_max=400.0, amplitude_max=0.6)
OMEGA = 48.0  # rad/s, rotor speed (per-rev unit)
FOLD_V = 257.96993  # m/s, H >= 5
NS_V = (258.027, 264.865)  # m/s, H = 8 (to stable, to unstable)
STABLE_SPEEDS = (260.5, 263.5)  # m/s, inside the stable stretch


@pytest.fixture(scope="module")
def tr9():
    return get_model("tr9", Kb2=KB2, Kb3=KB3)


@pytest.fixture(scope="module")
def tr9_h8(tr9):
    cont = Continuation(tr9, 8, "hill", **OPTS)
    cont.run()
    return cont


def _lcos(cont, V):
    """LCOs at speed V sorted by beta_0 amplitude (small, unstable one first)."""
    j = cont.system.dofs.index("beta_0")
    return sorted(cont.points_at_speed(V), key=lambda p: p.measures["amp"][j])


def _set_error(mu_a, mu_b):
    """Largest distance between two multiplier sets after optimal one-to-one matching."""
    C = np.abs(np.asarray(mu_a)[:, None] - np.asarray(mu_b)[None, :])
    r, c = linear_sum_assignment(C)
    return float(C[r, c].max())


def test_two_runs_are_identical(tr9, tr9_h8):
    """No random initial guesses: the same inputs give the same branch bit for bit (thesis §6.4 issue)."""
    a = tr9_h8.branch
    b = Continuation(tr9, 8, "hill", **OPTS).run()
    assert len(a) == len(b)
    assert np.array_equal(a.s, b.s) and np.array_equal(a.V, b.V) and np.array_equal(a.omega, b.omega)
    assert np.array_equal(a.coefficients, b.coefficients)
    assert np.array_equal(a.multipliers(), b.multipliers())
    assert a.kinds == b.kinds
    assert [f["V"] for f in a.folds] == [f["V"] for f in b.folds]
    assert [c["V"] for c in a.stability_changes] == [c["V"] for c in b.stability_changes]


def test_subcritical_branch_from_the_hopf_point(tr9, tr9_h8):
    br = tr9_h8.branch
    assert br.status == "v_max reached", br.message
    hopf = linear_analysis(tr9, 150.0, 400.0).first_flutter()
    assert hopf.V == pytest.approx(273.8, abs=0.5)  # spec §4
    assert hopf.omega / OMEGA == pytest.approx(1.819, abs=2e-3)
    assert br.hopf[0]["V"] == pytest.approx(hopf.V, abs=1e-6)
    first = br.points[0]
    assert first.kind == "hopf-start" and first.V == pytest.approx(hopf.V, rel=1e-5)
    # subcritical: the speed falls from the Hopf point, then one fold, then the branch rises to v_max
    assert br.points[5].V < hopf.V
    assert len(br.folds) == 1
    Vf = br.folds[0]["V"]
    assert Vf == pytest.approx(FOLD_V, abs=1e-3)
    fold_pt = [p for p in br.points if p.kind == "fold"][0]
    assert abs(fold_pt.tangent_V) < 1e-6
    assert br.V.min() >= Vf - 1e-8 * Vf
    # beta_0 dominates (collective-flap flutter); 3 nonlinear DoFs
    j0 = tr9.dofs.index("beta_0")
    amp = np.array([p.measures["amp"] for p in br.points])
    assert np.all(np.argmax(amp[1:, :6], axis=1) == j0)


def test_stability_changes_are_two_neimark_sacker_points(tr9_h8):
    """Only the two real stability changes (no Hill-sorting artefacts): stable exactly between them."""
    br = tr9_h8.branch
    sc = br.stability_changes
    assert [c["kind"] for c in sc] == ["Neimark-Sacker", "Neimark-Sacker"]
    assert [c["to_stable"] for c in sc] == [True, False]
    for c, ref in zip(sc, NS_V):
        assert c["V"] == pytest.approx(ref, abs=2e-3)
        assert abs(abs(complex(*c["multiplier"])) - 1.0) < 1e-6
    s0, s1 = sc[0]["s"], sc[1]["s"]
    for p in br.points:
        if p.kind == "regular":
            assert p.stable == (s0 < p.s < s1), (p.V, p.mu_max)
    # the upper branch is unstable with a fast-growing multiplier (quasi-periodic motion beyond NS)
    assert br.mu_max[-1] > 5.0


@pytest.mark.parametrize("V", STABLE_SPEEDS)
def test_stable_lcos_match_time_integration(tr9, tr9_h8, V):
    """Settled time integration from a perturbed state reproduces the stable LCO (all DoFs < 1 %)."""
    small, large = _lcos(tr9_h8, V)
    assert not small.stable and large.stable
    orbit = settle_to_lco(tr9, V, 1.03 * large.initial_state(), refine=False, settle_tol=2e-4,
                          rtol=1e-9, atol=1e-11)
    td = np.array([orbit.amplitude(d) for d in tr9.dofs])
    hb = large.measures["amp"]
    np.testing.assert_allclose(hb, td, rtol=1e-2)
    # the nonlinear DoFs and the wing bending much closer than the 1 % asked for
    for d in ("beta_1C", "beta_0", "q1"):
        j = tr9.dofs.index(d)
        assert abs(hb[j] - td[j]) < 2e-3 * td[j], d
    assert 2 * np.pi / large.omega == pytest.approx(orbit.period, rel=1e-3)


def test_hill_and_koopman_multipliers_against_time_domain_monodromy(tr9, tr9_h8):
    """All 18 multipliers at unstable (lower, upper) and stable LCOs: Hill agrees at H = 8, Koopman at H = 12."""
    cases = [(260.5, 0), (260.5, 1), (263.5, 1), (270.0, 0), (270.0, 1), (300.0, 0)]
    cont12 = Continuation(tr9, 12, "none", **OPTS)
    cont12.run()
    for V, k in cases:
        p = _lcos(tr9_h8, V)[k]
        ref = time_stability(tr9, V, p.initial_state(), 2 * np.pi / p.omega)  # shooting-converged orbit
        assert ref.trivial_error < 1e-6
        hill = p.floquet  # computed along the branch (tracked Hill)
        assert hill.stable == ref.stable
        assert hill.mu_max == pytest.approx(ref.mu_max, rel=1e-4)
        assert _set_error(hill.multipliers, ref.multipliers) < 1e-3
        koop8 = compute_stability("koopman", tr9_h8.problem, p.coefficients, p.omega, p.V)
        assert _set_error(koop8.multipliers, ref.multipliers) < (2e-3 if V < 290 else 5e-2)
        q = _lcos(cont12, V)[k]
        koop12 = compute_stability("koopman", cont12.problem, q.coefficients, q.omega, q.V)
        assert koop12.stable == ref.stable
        assert _set_error(koop12.multipliers, ref.multipliers) < 1e-3


def test_harmonic_convergence_of_fold_and_amplitude(tr9):
    """Light version of thesis Fig. 6.7 (full study in the benchmark): converged by H = 5."""
    study = harmonic_convergence(tr9, harmonics=(1, 3, 5, 8), speeds=(263.5,), dof="beta_1C", **OPTS)
    t = study.table()
    assert t["H"] == [1, 3, 5, 8]
    dV = np.abs(np.array(t["fold_dV"]))
    assert 1e-3 < dV[1] < 2e-2  # H = 3: 257.9625 m/s
    assert dV[2] < 1e-5  # H = 5 against H = 8
    assert dV[0] > dV[1]
    # stable (larger) LCO at 263.5 m/s: beta_1C amplitude
    amp = np.array(t["amp_beta_1C@263.5#1"])
    rel = np.abs(amp - amp[-1]) / amp[-1]
    assert rel[1] > 1e-3 and rel[2] < 1e-4


@pytest.mark.slow
def test_high_harmonic_order_h16(tr9, tr9_h8):
    """H = 16 (Hill matrix 594 x 594, tracked): same fold and stability changes as H = 8."""
    cont = Continuation(tr9, 16, "hill", v_min=150.0, v_max=300.0, amplitude_max=0.6)
    br = cont.run()
    assert br.status == "v_max reached", br.message
    assert len(br.folds) == 1 and br.folds[0]["V"] == pytest.approx(FOLD_V, abs=1e-4)
    sc = br.stability_changes
    assert len(sc) == 2
    for a, b in zip(sc, tr9_h8.branch.stability_changes):
        assert a["V"] == pytest.approx(b["V"], abs=2e-3)
    # the stable LCO amplitude is converged: H = 8 and H = 16 agree to 1e-5 (measured 1.0e-5 on beta_1C)
    for V in STABLE_SPEEDS:
        a8, a16 = _lcos(tr9_h8, V)[1], _lcos(cont, V)[1]
        np.testing.assert_allclose(a16.measures["amp"][:6], a8.measures["amp"][:6], rtol=5e-5)
