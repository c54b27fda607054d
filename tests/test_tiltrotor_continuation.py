"""TR9 tiltrotor: LCO continuation from the Hopf points, validated against the time domain (issue #5).

Truth set: dataset 2 of thesis Table 6.2, (Kb2, Kb3) = (-20.04, 379.0), speeds 150-350 (400) m/s.
The reconstruction has two Hopf points below 300 m/s and a branch from each:

* the **beta_0 branch** from the first onset (273.805 m/s, 1.819/rev, collective flap): one fold
  and a short stable stretch between two Neimark-Sacker points (set 2: 258.03-264.87 m/s; set 1
  gives 250.39-254.48 m/s, the narrower one);
* the **whirl branch** from the second onset (296.22 m/s, 0.503/rev, wing-chord whirl; the
  equilibrium is already unstable there): strongly subcritical, fold 234.595 m/s, stable up to a
  Neimark-Sacker point at ~346.6 m/s (time-domain monodromy: mu_max 0.970 at 345, 1.024 at
  348 m/s) with beta_1C amplitudes 0.18-0.27 rad (the spec's "cyclic tilt ~ 0.2 rad" sustained
  motion), then two more folds (407.6 and 347.1 m/s at H = 8, not converged in H) before 450 m/s.  These are the nicer subcritical LCOs (100 m/s of stable branch inside the range), so
  the whirl branch of set 2 is the truth branch for identification; time integration from a
  generic state (beta_0 = 0.3 rad) at 261.5 m/s settles on it, not on the beta_0 branch.

Reference figures of the beta_0 branch at H = 8 (measured, also in bench/results/tr9.json):

* fold 257.96993 m/s (H = 5..16 agree to 1e-5 m/s; H = 3, 4: 257.9625; only odd harmonics are
  excited by the odd flap spring, so H = 2k-1 and 2k give the same orbit);
* Neimark-Sacker points 258.027 m/s (to stable) and 264.865 m/s (to unstable); the branch is
  unstable everywhere else up to 400 m/s;
* stable LCO amplitudes agree with settled time integration to < 0.1 % (all nine DoFs);
* Hill multipliers (all 18) agree with time-domain monodromy of the shooting-converged orbit to
  < 1e-3 at H = 8 (3e-5 at 300 m/s); Koopman-Hill needs H = 12 for the same (at H = 8 its error
  is 2e-2 at 300 m/s, 5e-4 on the stable stretch).

Whirl branch: amplitudes within 1 % of time integration at H = 8 up to 320 m/s (0.6 % there,
1.2-1.7 % at 335-348 m/s); Hill multipliers converge more slowly at large amplitude: mu_max within
2e-4 up to 260 m/s at H = 8, but 5 % off at 300 m/s until H = 12 (Hill's central-weight sorting
picks badly converged copies there; the right exponents are in the Hill spectrum), all 18
multipliers within 2e-4 at H = 16 at 300 m/s.  Consequently the Neimark-Sacker point moves with
H: 335.12 (H = 8), 338.86 (10), 345.76 (12), 345.37 (16), 346.38 m/s (20); only its bracket is
asserted here.

The full-branch Hill run at H = 20 and the harmonic-convergence study (thesis Fig. 6.7) are in
bench/bench_tr9.py; here the H = 20 whirl branch through its three folds (slow-marked), Hill at
H = 16, and a light H = 1/3/5/8 convergence check.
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
WHIRL_OPTS = dict(v_min=150.0, v_max=350.0, amplitude_max=1.0)
WHIRL_FOLD_V = 234.5951  # m/s, H >= 8 (H = 5: 234.5961)
WHIRL_NS_RANGE = (330.0, 350.0)  # m/s: Hill at H = 8 gives 335.12, H = 20 346.38, time domain ~346.6


@pytest.fixture(scope="module")
def tr9():
    return get_model("tr9", Kb2=KB2, Kb3=KB3)


@pytest.fixture(scope="module")
def tr9_h8(tr9):
    cont = Continuation(tr9, 8, "hill", **OPTS)
    cont.run()
    return cont


def whirl_hopf(system, v_max=450.0):
    """The second flutter onset (wing-chord whirl, 296.22 m/s)."""
    return linear_analysis(system, 150.0, v_max).onsets[1]


@pytest.fixture(scope="module")
def whirl_h8(tr9):
    cont = Continuation(tr9, 8, "hill", hopf=whirl_hopf(tr9), **WHIRL_OPTS)
    cont.run()
    return cont


def _whirl_lco(cont, V):
    """The large (stable) whirl LCO at speed V."""
    return max(cont.points_at_speed(V), key=lambda p: p.measures["amp"][0])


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


def test_whirl_branch_from_the_second_hopf_point(tr9, whirl_h8):
    br = whirl_h8.branch
    assert br.status == "v_max reached", br.message
    assert br.hopf[0]["V"] == pytest.approx(296.22, abs=0.01)
    assert br.hopf[0]["omega"] / OMEGA == pytest.approx(0.503, abs=1e-3)
    assert br.points[0].stable is False  # the beta_0 mode is already unstable at 296 m/s
    assert len(br.folds) == 1 and br.folds[0]["V"] == pytest.approx(WHIRL_FOLD_V, abs=1e-3)
    # the multiplier that crosses at the fold is the fold's own (+1), then stable up to the NS point
    sc = br.stability_changes
    assert (sc[0]["kind"], sc[0]["to_stable"]) == ("fold", True)
    assert sc[0]["V"] == pytest.approx(br.folds[0]["V"], rel=1e-6)
    assert (sc[-1]["kind"], sc[-1]["to_stable"]) == ("Neimark-Sacker", False)
    assert WHIRL_NS_RANGE[0] < sc[-1]["V"] < WHIRL_NS_RANGE[1]
    # (at H = 8 a real multiplier of 0.98-0.99 near 306 m/s may be put just above 1 by the
    # truncation, depending on Hill's sorting: allowed in between, but the flags must follow the changes)
    assert all(a["to_stable"] != b["to_stable"] for a, b in zip(sc, sc[1:]))
    for p in br.points:
        if p.kind == "regular":
            k = sum(c["s"] < p.s for c in sc)
            assert p.stable == (k > 0 and sc[k - 1]["to_stable"]), (p.V, p.mu_max)
    for V in (240.0, 260.0, 280.0, 320.0):  # stable by time-domain monodromy (0.85, 0.81, 0.82, 0.94)
        assert _whirl_lco(whirl_h8, V).stable
    # large cyclic tilt on the stable part
    b1c = br.measure("amp", "beta_1C")[br.stable]
    assert 0.17 < b1c.min() and b1c.max() < 0.27


def test_stability_changes_that_a_higher_order_does_not_repeat_are_said_so(tr9, tr9_h8, whirl_h8):
    """At H = 8 Hill's method puts a real multiplier of 0.98-0.99 just above 1 between ~305 and ~310 m/s on the whirl
    branch (two branch points).  The time-domain multipliers of the exact orbit (shooting) there are below 1, and
    so are Hill's at H' = 10 on the re-converged orbits: both changes are marked not confirmed, and the branch's
    message says that the stability there is not resolved at H = 8.  The beta_0 branch's Neimark-Sacker points are
    confirmed (its multipliers are converged at H = 8: the same changes for H = 3 to 16)."""
    br = whirl_h8.branch
    bps = [c for c in br.stability_changes if c["kind"] == "branch-point"]
    assert len(bps) == 2 and 300.0 < bps[0]["V"] < bps[1]["V"] < 315.0
    for c in bps:
        assert c["check"]["confirmed"] is False and c["check"]["harmonics"] == 10
        assert c["check"]["stable"] == [True, True]
        assert f"the branch-point at V = {c['V']:.6g} m/s is not confirmed at H = 10" in br.message
    assert "not resolved at H = 8" in br.message
    inside = [p for p in br.points if p.kind == "regular" and bps[0]["V"] < p.V < bps[1]["V"]]
    p = inside[0]
    assert not p.stable  # Hill at H = 8
    ref = time_stability(tr9, p.V, p.initial_state(), 2 * np.pi / p.omega)  # shooting: the exact orbit's
    assert ref.stable and ref.mu_max < 0.999, ref.mu_max
    ns = [c for c in tr9_h8.branch.stability_changes if c["kind"] == "Neimark-Sacker"]
    assert len(ns) == 2 and all(c["check"]["confirmed"] is True for c in ns)
    assert "not confirmed" not in tr9_h8.branch.message


@pytest.mark.slow  # about 4 s: the whirl branch again, without the snap
def test_orbits_next_to_the_branch_points_are_snapped_onto_the_symmetric_ones(tr9, whirl_h8, monkeypatch):
    """The whirl branch's orbits are symmetric, x(t + T/2) = -x(t) (odd harmonics only: TR9's gimbal springs are odd),
    but next to its two branch points the corrector's Jacobian is near-singular in the even harmonics and amplifies
    rounding there (measured without the snap: up to 7e-7 of the orbit at the refined branch point at 310.234 m/s,
    against 1e-15 elsewhere).  Such an orbit is replaced by its symmetric projection when that projection's residual is
    no larger (solver.SYMMETRIC_SNAP).  Checked on the branch as the product runs it:

    * every orbit's even harmonics are below the Hill split's test, so the tracker iterates on the two harmonic
      families everywhere (without the snap: the whole 51-row matrix at 13 setups next to the branch points);
    * every orbit solves the harmonic-balance equations to Newton's tolerance (the scaled residual below newton_tol),
      the snapped ones included;
    * the run without the snap, whose orbits do carry the noise, has the same points, folds, stability changes (to
      1e-9 relative: the branch points move by 1e-11) and verdicts (but at the changes themselves), and mu_max to
      1e-8."""
    from flutterlab.continuation import solver
    from flutterlab.hbm.fourier import row_harmonics
    from flutterlab.stability.hill import SYMMETRY_TOL

    def even_content(cont):
        H = cont.problem.harmonics
        even = row_harmonics(H) % 2 == 0
        return np.array([np.max(np.abs(np.asarray(q.coefficients)[even])) / np.max(np.abs(q.coefficients))
                         for q in cont.branch.points])

    br = whirl_h8.branch
    assert whirl_h8.n_snapped >= 5  # (17 measured)
    assert np.max(even_content(whirl_h8)) <= SYMMETRY_TOL / 10
    p = whirl_h8.problem
    for q in br.points:
        r = p.residual(np.asarray(q.coefficients), q.omega, q.V, jacobian=False)[0]
        assert np.max(np.abs(r * whirl_h8._rfac)) < whirl_h8.options.newton_tol, q.V
    monkeypatch.setattr(solver, "SYMMETRIC_SNAP", 0.0)
    off = Continuation(tr9, 8, "hill", hopf=whirl_hopf(tr9), check_stability_changes=False, **WHIRL_OPTS)
    br_off = off.run()
    assert off.n_snapped == 0 and np.max(even_content(off)) > 1e-8  # the noise this removes
    assert len(br_off) == len(br)
    np.testing.assert_allclose(br_off.V, br.V, rtol=1e-9)
    np.testing.assert_allclose([f["V"] for f in br_off.folds], [f["V"] for f in br.folds], rtol=1e-9)
    assert [c["kind"] for c in br_off.stability_changes] == [c["kind"] for c in br.stability_changes]
    np.testing.assert_allclose([c["V"] for c in br_off.stability_changes], [c["V"] for c in br.stability_changes],
                               rtol=1e-9)
    # the verdicts away from the changes (at a refined change mu_max is 1 to 1e-10 and its side a coin toss: measured
    # 1 + 3e-14 with the snap, 1 - 2e-10 without at 310.234 m/s)
    regular = np.array([q.kind != "stability-change" for q in br.points])
    assert np.array_equal(br_off.stable[regular], br.stable[regular])
    np.testing.assert_allclose(br_off.mu_max, br.mu_max, rtol=1e-8)


def test_checks_tracked_at_the_higher_order_give_the_dense_verdicts(tr9, tr9_h8, whirl_h8, monkeypatch):
    """The verdicts of a check at H' = 10 are tracked (HillTracker.track_from): the first orbit's from its branch
    point's exponents at H = 8, the second's first from the first orbit's exponents at H' (Liouville's offset kept
    from there), the dense Hill method deciding when the tracks fail.  Each check of both branches, redone with the
    dense method alone (resolution.TRACK_CHECKS = False), has the same confirmation and verdicts, and mu_max to 1e-10
    (rounding: both are roots of the same Hill determinant at H', measured 4e-12).  All verdicts are tracked, four on
    the beta_0 branch and six on the whirl branch.  There the sum of the exponents moves by 0.1-0.2 1/s from H = 8 to
    10 (the truncation error that makes those changes unresolved): the track from H = 8 keeps the sum to
    ORDER_LIOUVILLE_TOL (2e-3 of sum |Re| + omega, 0.6 1/s there); with the branch's own liouville_tol (1e-4) alone
    Liouville's test rejected those three tracks and their orbits were solved densely.  And the check's verdicts with
    that tolerance are those of the dense method, the same as with the tracks."""
    from flutterlab.continuation import resolution
    from flutterlab.stability import hill_tracking
    from flutterlab.stability.hill_tracking import HillTracker

    outcomes = []
    track_from = HillTracker.track_from

    def counted(self, *args, **kw):
        fl = track_from(self, *args, **kw)
        outcomes.append(self._last_failure if fl is None else "tracked")
        return fl

    monkeypatch.setattr(HillTracker, "track_from", counted)
    for cont, n_changes, expect in ((tr9_h8, 2, ["tracked", "tracked"]), (whirl_h8, 3, ["tracked", "tracked"])):
        br = cont.branch
        tracked, dense = [], []
        for c in br.stability_changes:
            if not c.get("check"):
                continue
            before, after = (min(br.points, key=lambda p, v=v: abs(p.V - v)) for v in c["check"]["V"])
            assert abs(before.V - c["check"]["V"][0]) < 1e-9 and abs(after.V - c["check"]["V"][1]) < 1e-9
            for flag, out in ((True, tracked), (False, dense)):
                outcomes.clear()
                monkeypatch.setattr(resolution, "TRACK_CHECKS", flag)
                out.append(resolution.check_stability_change(tr9, 8, before, after))
                assert outcomes == (expect if flag else []), outcomes
        assert len(tracked) == n_changes
        for t, d in zip(tracked, dense):
            assert (t.confirmed, t.stable) == (d.confirmed, d.stable)
            assert np.allclose(t.mu_max, d.mu_max, rtol=0, atol=1e-10), (t.mu_max, d.mu_max)
    # the whirl's first orbits without the order's allowance (nor the strip edge's, EDGE_REACH, which also covers
    # these moves of 0.1-0.2 1/s where an exponent lies at the edge): Liouville's test rejects the tracks from H = 8
    monkeypatch.setattr(hill_tracking, "ORDER_LIOUVILLE_TOL", 0.0)
    monkeypatch.setattr(hill_tracking, "EDGE_REACH", 0.0)
    monkeypatch.setattr(resolution, "TRACK_CHECKS", True)
    br = whirl_h8.branch
    for c in br.stability_changes:
        if c.get("check"):
            before, after = (min(br.points, key=lambda p, v=v: abs(p.V - v)) for v in c["check"]["V"])
            outcomes.clear()
            resolution.check_stability_change(tr9, 8, before, after)
            assert outcomes == ["liouville", "tracked"], outcomes


def test_a_check_with_close_neighbours_is_widened_to_where_the_change_lies_at_the_higher_order(tr9):
    """With ``max_step = 0.002`` the beta_0 Neimark-Sacker point at H = 3 (258.022 m/s) has neighbours 0.0034 m/s
    apart, closer than the change moves from H = 3 to H' = 5: at H' both are unstable.  The check is widened once the
    branch is complete and confirms the change with a bracket that contains the Neimark-Sacker point of an independent
    H = 5 continuation (at the default step), within 1 % of the speed (``WIDEN_REL``); the message says so."""
    from flutterlab.continuation.resolution import WIDEN_REL

    br = Continuation(tr9, 3, "hill", max_step=0.002, max_points=1030, **OPTS).run()
    ns = [c for c in br.stability_changes if c["kind"] == "Neimark-Sacker"]
    assert len(ns) == 1 and abs(ns[0]["V"] - 258.022) < 0.01
    chk = ns[0]["check"]
    assert chk["harmonics"] == 5 and chk["confirmed"] is True and chk["widened"] is True
    assert chk["stable"] == [False, True]  # to stable, as at H = 3
    ref = Continuation(tr9, 5, "hill", **OPTS).run()
    v5 = [c["V"] for c in ref.stability_changes if c["kind"] == "Neimark-Sacker"][0]
    assert chk["V"][0] < v5 < chk["V"][1], (chk["V"], v5)
    assert all(abs(v - ns[0]["V"]) <= WIDEN_REL * ns[0]["V"] for v in chk["V"])
    assert "moves a little with H: at H = 5 it lies between" in br.message
    assert "not confirmed" not in br.message


def test_koopman_stability_change_that_hill_does_not_repeat_is_said_so(tr9):
    """The Koopman-lift method puts the whirl branch's Neimark-Sacker point at 339.9 m/s at H = 8 (shooting: ~346.7,
    the LCO at 340 m/s stable with mu_max 0.89): the check by Hill's method at H' = 10 finds both neighbours
    stable, so the change is reported as not confirmed."""
    br = Continuation(tr9, 8, "koopman", hopf=whirl_hopf(tr9), **WHIRL_OPTS).run()
    ns = [c for c in br.stability_changes if c["kind"] == "Neimark-Sacker"]
    assert len(ns) == 1 and 335.0 < ns[0]["V"] < 343.0
    assert ns[0]["check"]["confirmed"] is False and ns[0]["check"]["stable"] == [True, True]
    assert "is not confirmed at H = 10" in br.message
    p = min((p for p in br.points if p.kind == "regular" and p.V > ns[0]["V"]), key=lambda p: p.V)
    assert not p.stable  # Koopman's verdict
    ref = time_stability(tr9, p.V, p.initial_state(), 2 * np.pi / p.omega)
    assert ref.stable and ref.mu_max < 0.95, ref.mu_max  # the exact orbit's


@pytest.mark.parametrize("V", (250.0, 300.0))
def test_whirl_stable_lcos_match_time_integration(tr9, whirl_h8, V):
    p = _whirl_lco(whirl_h8, V)
    assert p.stable
    orbit = settle_to_lco(tr9, V, 1.03 * p.initial_state(), refine=False, settle_tol=2e-4, rtol=1e-9, atol=1e-11)
    td = np.array([orbit.amplitude(d) for d in tr9.dofs])
    np.testing.assert_allclose(p.measures["amp"], td, rtol=1e-2)
    assert 2 * np.pi / p.omega == pytest.approx(orbit.period, rel=1e-3)


def test_whirl_multipliers_against_time_domain_monodromy(tr9, whirl_h8):
    """Hill at H = 8 is right at moderate amplitude; at 300 m/s it takes H >= 12 (all 18 at H = 16)."""
    for V in (240.0, 260.0):
        p = _whirl_lco(whirl_h8, V)
        ref = time_stability(tr9, V, p.initial_state(), 2 * np.pi / p.omega)
        assert p.stable and ref.stable
        assert p.mu_max == pytest.approx(ref.mu_max, rel=1e-3)
    cont16 = Continuation(tr9, 16, "none", hopf=whirl_hopf(tr9), **WHIRL_OPTS)
    cont16.run()
    for V in (260.0, 300.0):
        q = _whirl_lco(cont16, V)
        ref = time_stability(tr9, V, q.initial_state(), 2 * np.pi / q.omega)
        hill = compute_stability("hill", cont16.problem, q.coefficients, q.omega, q.V)
        assert hill.mu_max == pytest.approx(ref.mu_max, rel=1e-4)
        assert _set_error(hill.multipliers, ref.multipliers) < 1e-3
        koop = compute_stability("koopman", cont16.problem, q.coefficients, q.omega, q.V)
        assert koop.mu_max == pytest.approx(ref.mu_max, rel=2e-3)


def test_whirl_branch_passes_three_folds(tr9):
    """To 450 m/s the whirl branch turns three times (S-shape beyond the NS point), at H = 8."""
    br = Continuation(tr9, 8, "none", hopf=whirl_hopf(tr9), v_min=150.0, v_max=450.0, amplitude_max=1.0,
                      max_points=800).run()
    assert br.status == "v_max reached", br.message
    Vf = [f["V"] for f in br.folds]
    assert len(Vf) == 3
    assert Vf[0] == pytest.approx(WHIRL_FOLD_V, abs=1e-3)
    assert 395 < Vf[1] < 415 and 340 < Vf[2] < 355
    tv = np.array([p.tangent_V for p in br.points if p.kind == "regular"])
    signs = np.sign(tv[np.abs(tv) > 1e-9])
    assert np.count_nonzero(np.diff(signs)) == 3
    # beyond the folds the (V, beta_1C amplitude) curve crosses itself: V is no function of the amplitude
    V = br.V
    assert np.count_nonzero(np.diff(np.sign(np.diff(V)))) >= 3


@pytest.mark.slow
def test_whirl_branch_at_h20(tr9, whirl_h8):
    """H = 20 (41 harmonics per DoF, Hill matrix 738 x 738): the continuation passes every fold to 450 m/s."""
    cont = Continuation(tr9, 20, "none", hopf=whirl_hopf(tr9), v_min=150.0, v_max=450.0, amplitude_max=1.0,
                        max_points=800)
    br = cont.run()
    assert br.status == "v_max reached", br.message
    assert br.folds[0]["V"] == pytest.approx(WHIRL_FOLD_V, abs=1e-4)
    assert len(br.folds) >= 3
    # the stable part is converged: H = 20 and H = 8 amplitudes agree to 1 % up to 320 m/s
    for V in (250.0, 300.0, 320.0):
        np.testing.assert_allclose(_whirl_lco(cont, V).measures["amp"], _whirl_lco(whirl_h8, V).measures["amp"],
                                   rtol=1e-2)


def _identification_run(kb2, kb3):
    """TR9 with gimbal stiffness (Kb2 N/rad^2, Kb3 N/rad^3) and the options of an identification run: the whirl
    branch from the second flutter onset over 150-350 m/s, no fold or stability-change location."""
    from flutterlab.identify.runs import build_system

    sysm = build_system("tr9", None, {"Kb2": kb2, "Kb3": kb3})
    hopf = linear_analysis(sysm, 150.0, 350.0).onsets[1]
    return sysm, dict(hopf=hopf, v_min=150.0, v_max=350.0, locate_folds=False, locate_stability_changes=False)


@pytest.mark.slow  # about 6 s: three TR9 branches at H = 5
def test_liouville_test_suspended_where_the_dense_method_confirms_it_was_wrong(monkeypatch):
    """TR9 at H = 5 (an identification run, issue #13): the truncation error of the exponent sum jumps between
    neighbouring points, and the dense Hill method gives the very exponents the Liouville test rejected.  After
    two such confirmed false alarms the tracker suspends the test on this branch (with a dense check every
    LIOUVILLE_VERIFY points).  Checked against the dense Hill method at every point: the same verdict
    everywhere and mu_max to 1e-8 relative (the two agree to ~1e-10; the tracker's own tolerance is 1e-10 omega),
    with fewer dense solves than with the test always armed."""
    from flutterlab.stability import hill_tracking

    sysm, opts = _identification_run(-27.71, 461.9)
    cont = Continuation(sysm, 5, "hill", **opts)
    br = cont.run()
    tr = cont._tracker
    dense = Continuation(sysm, 5, "hill", hill_tracking=False, **opts).run()
    assert len(br) == len(dense) > 80 and np.array_equal(br.V, dense.V)
    assert tr.n_liouville_false >= hill_tracking.LIOUVILLE_FALSE_ALARMS
    assert np.array_equal(br.stable, dense.stable)
    np.testing.assert_allclose(br.mu_max, dense.mu_max, rtol=1e-8)
    monkeypatch.setattr(hill_tracking, "LIOUVILLE_FALSE_ALARMS", 10 ** 9)  # the test always armed
    armed = Continuation(sysm, 5, "hill", **opts)
    armed.run()
    assert not armed._tracker.liouville_suspended
    assert tr.n_dense < armed._tracker.n_dense


@pytest.mark.slow  # about 10 s: four TR9 branches at H = 5, one with the dense method at every point
def test_stalled_symmetric_tracks_iterate_on_with_the_dense_verdicts(monkeypatch):
    """TR9 at H = 5 (an identification run, issue #13): some symmetric tracks wander (a root deep inside the unit
    circle takes steps of ~1 1/s for ever).  From STALL_AFTER on, a root whose step stops shrinking (STALL_RATIO) makes
    the tracker try its two rescues (deep exponents, a refined fold's double root); where neither applies it iterates
    on to max_iter (the default) or, with STALL_GIVES_UP, gives the track up at once (the asymmetric retry or the
    dense method next).  Checked against the dense Hill method at every point, all three settings (iterate on, give
    up, the stall test off): the same verdict everywhere and mu_max to 1e-8 relative.  Giving up costs dense solves
    since the dense selection keeps conjugate pairs at the strip's edge (hill.CONJUGATE_TOL): measured 14 dense solves
    and 2840 evaluations of p'/p iterating on, 19 and 2836 giving up (8 tracks given up), 14 and 2845 with the test
    off.  With the copies of the tracked roots at +-i omega only in the separation sum (SEPARATION_COPIES = 1, the
    default and the setting the rule was measured with)."""
    from flutterlab.identify.runs import build_system
    from flutterlab.stability import hill_tracking

    monkeypatch.setattr(hill_tracking, "SEPARATION_COPIES", 1)
    # the rule was measured with the whole p'/p at every root (hill_tracking.FAMILY_ITERATION, the default, iterates
    # family by family: fewer tracks stall on this run)
    monkeypatch.setattr(hill_tracking, "FAMILY_ITERATION", False)
    sysm = build_system("tr9", None, {"Kb2": -21.54, "Kb3": 317.0})
    hopf = linear_analysis(sysm, 150.0, 350.0).onsets[1]
    opts = dict(hopf=hopf, v_min=150.0, v_max=350.0, locate_folds=False, locate_stability_changes=False)
    dense = Continuation(sysm, 5, "hill", hill_tracking=False, **opts).run()
    runs = {}
    for label, gives_up, after in (("on", False, hill_tracking.STALL_AFTER), ("give up", True, hill_tracking.STALL_AFTER),
                                   ("off", False, 10 ** 9)):
        monkeypatch.setattr(hill_tracking, "STALL_GIVES_UP", gives_up)
        monkeypatch.setattr(hill_tracking, "STALL_AFTER", after)
        cont = Continuation(sysm, 5, "hill", **opts)
        br = cont.run()
        assert len(br) == len(dense) > 80 and np.array_equal(br.V, dense.V)
        assert np.array_equal(br.stable, dense.stable), label
        np.testing.assert_allclose(br.mu_max, dense.mu_max, rtol=1e-8, err_msg=label)
        runs[label] = cont._tracker
    assert runs["give up"].failures.get("stalled", 0) >= 5  # the stalls are there
    assert "stalled" not in runs["on"].failures and "stalled" not in runs["off"].failures
    assert runs["on"].failures.get("unconverged", 0) >= 3  # some of them run to max_iter
    assert runs["on"].n_dense < runs["give up"].n_dense
    assert runs["on"].n_logderiv <= runs["give up"].n_logderiv + 50


@pytest.mark.slow  # about 5 s: three TR9 branches at H = 5, one with the dense method at every point
def test_pairs_that_meet_on_the_real_axis_are_followed_with_the_dense_verdicts(monkeypatch):
    """TR9 at H = 5 (an identification run, issue #13): along the whirl branch complex pairs of exponents meet on
    the real axis and split into two real ones, and real ones meet and leave it as a pair; the symmetric iteration
    follows both (_split_pairs, _merge_reals), and a track whose only unconverged exponents are certainly deep
    (|mu| <= RESCUE_MU) is accepted with those left approximate.  Checked against the dense Hill method at every
    point: the same verdict everywhere and mu_max to 1e-8 relative; every tracked exponent with |mu| > RESCUE_MU
    is an eigenvalue of the point's Hill matrix (its multiplier to 1e-6), and equal to the exponent the dense
    selection reports unless it lies within 0.05 omega of the strip's edge |Im| = omega / 2, where two classes
    compete for the smallest |Im| (measured here: one point, V = 263.9 m/s, a pair at -4.65 +- 12.235i against the
    dense -4.05 +- 11.995i, omega / 2 = 12.246; time-domain monodromy agrees with neither at H = 5); and fewer
    dense solves and fewer tracks that do not converge than with the repairs off."""
    from flutterlab.stability import hill_matrix, hill_tracking

    # measured with the whole p'/p at every root; iterated family by family (the default, see
    # hill_tracking.FAMILY_ITERATION) the run needs fewer repairs (7 splits, 7 merges, no rescue against 12, 15, 6) and
    # as many dense solves (14)
    monkeypatch.setattr(hill_tracking, "FAMILY_ITERATION", False)
    sysm, opts = _identification_run(-27.71, 461.9)
    cont = Continuation(sysm, 5, "hill", **opts)
    br = cont.run()
    tr = cont._tracker
    assert tr.n_split >= 5 and tr.n_merged >= 5 and tr.n_rescued >= 1 and tr.n_approximate >= 1
    assert "left approximate" in br.message and f"|mu| <= {hill_tracking.RESCUE_MU:g}" in br.message
    dense = Continuation(sysm, 5, "hill", hill_tracking=False, **opts).run()
    assert len(br) == len(dense) > 80 and np.array_equal(br.V, dense.V)
    assert np.array_equal(br.stable, dense.stable)
    np.testing.assert_allclose(br.mu_max, dense.mu_max, rtol=1e-8)
    problem = cont.problem
    for p, q in zip(br.points, dense.points):
        T = 2 * np.pi / p.omega
        lam = np.asarray(p.floquet.exponents)
        lam = lam[np.abs(np.exp(lam * T)) > hill_tracking.RESCUE_MU]
        spectrum = np.exp(np.linalg.eigvals(hill_matrix(problem, problem.aft(problem.split(p.coefficients))[1],
                                                        p.omega, p.V)) * T)
        ref = np.exp(np.asarray(q.floquet.exponents) * T)
        for z in lam:
            mu = np.exp(z * T)
            assert np.min(np.abs(spectrum - mu)) < 1e-6 * max(1.0, abs(mu))
            if np.min(np.abs(ref - mu)) > 1e-6 * max(1.0, abs(mu)):
                assert abs(abs(z.imag) - p.omega / 2) < 0.05 * p.omega
    monkeypatch.setattr(hill_tracking, "RESCUE_MU", 0.0)  # the repairs off
    orig = hill_tracking.HillTracker.__init__

    def plain(self, *a, **kw):
        orig(self, *a, split_pairs=False, merge_reals=False, **kw)

    monkeypatch.setattr(hill_tracking.HillTracker, "__init__", plain)
    off = Continuation(sysm, 5, "hill", **opts)
    off.run()
    assert off._tracker.n_split == off._tracker.n_merged == off._tracker.n_rescued == 0
    # (measured, iterating on at a stall, hill_tracking.STALL_GIVES_UP: 13 dense solves and 7 tracks that did not
    # converge against 18 and 15, 3009 evaluations of p'/p against 2940, a dense solve costing as much as ~100 of them;
    # giving up: 14 and 10 stalled against 21 and 18)
    def lost(t):
        return t.failures.get("stalled", 0) + t.failures.get("unconverged", 0)

    assert tr.n_dense < off._tracker.n_dense and lost(tr) < lost(off._tracker)


def test_a_disagreement_at_the_periodic_check_rearms_the_liouville_test(monkeypatch):
    """While the Liouville test is suspended every LIOUVILLE_VERIFY-th point is also solved densely; if the dense
    exponents differ from the tracked ones the test is armed again (here the comparison is made to fail)."""
    from flutterlab.stability import hill_tracking

    sysm = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    hopf = linear_analysis(sysm, 150.0, 450.0).onsets[1]
    cont = Continuation(sysm, 5, "hill", hopf=hopf, v_min=150.0, v_max=350.0, max_points=40)
    tr = cont._tracker
    tr.liouville_suspended = True
    tr._liou_false = hill_tracking.LIOUVILLE_FALSE_ALARMS
    monkeypatch.setattr(hill_tracking.HillTracker, "_same_exponents", staticmethod(lambda a, b, omega, rel=1e-6: False))
    cont.run()
    assert tr.n_liouville_rearmed >= 1 and not tr.liouville_suspended


def test_dense_hill_keeps_conjugate_pairs_at_the_strip_edge_as_the_time_domain_does(monkeypatch):
    """TR9 at H = 5, (Kb2, Kb3) = (-26.53, 868.0): at V = 255.35 m/s a pair of exponents near -1 sits at the strip's
    edge (|Im| about omega / 2).  There the two members are within the loose copy tolerance of each other's class
    (hill.CLASS_TOL_IM), and the dense selection used to take the first member and then, in place of its conjugate,
    the next eigenvalue: a badly converged copy of the conjugate's class (mu_max off by 4e-3).  It now keeps the
    conjugate (hill.CONJUGATE_TOL), so the dense method and the Hill root tracker agree at every point of the branch
    (mu_max to 1e-6), and time-domain monodromy of the shooting-converged orbit is the judge at the point where they
    differed: it agrees with both to 1e-3 (the H = 5 truncation: 1.5e-4 measured), and not with the old selection,
    which is restored here to show that this check can fail."""
    from flutterlab.identify.runs import build_system
    from flutterlab.stability import hill

    sysm = build_system("tr9", None, {"Kb2": -26.53, "Kb3": 868.0})
    hopf = linear_analysis(sysm, 150.0, 350.0).onsets[1]
    opts = dict(hopf=hopf, v_min=150.0, v_max=350.0, locate_folds=False, locate_stability_changes=False)
    br = Continuation(sysm, 5, "hill", **opts).run()
    dense = Continuation(sysm, 5, "hill", hill_tracking=False, **opts).run()
    assert np.array_equal(br.V, dense.V) and np.array_equal(br.stable, dense.stable)
    np.testing.assert_allclose(dense.mu_max, br.mu_max, rtol=0, atol=1e-6)
    for pt in dense.points:  # every dense selection is closed under conjugation
        mu = np.asarray(pt.floquet.multipliers)
        assert np.abs(mu[:, None] - mu.conj()[None, :]).min(axis=1).max() < 1e-9
    monkeypatch.setattr(hill, "CONJUGATE_TOL", -1.0)  # the old selection
    old = Continuation(sysm, 5, "hill", hill_tracking=False, **opts).run()
    assert np.array_equal(old.V, dense.V)
    d = np.abs(np.asarray(old.mu_max) - np.asarray(dense.mu_max))
    i = int(np.argmax(d))
    assert d[i] > 1e-3 and abs(dense.V[i] - 255.35) < 0.05
    p = dense.points[i]
    ref = time_stability(sysm, p.V, p.initial_state(), 2 * np.pi / p.omega)
    assert ref.trivial_error < 1e-6
    assert abs(dense.mu_max[i] - ref.mu_max) < 1e-3 < abs(old.mu_max[i] - ref.mu_max)
    assert abs(br.mu_max[i] - ref.mu_max) < 1e-3


def test_copies_at_two_omega_in_the_separation_cut_the_whirl_branch_dense_fallbacks(monkeypatch):
    """TR9's whirl branch at H = 8 (omega = 24 rad/s, modes up to 50 rad/s): copies s_j +- 2 i omega of other
    classes lie next to the central strip, and iterates that are not kept from them wander (stalled, unconverged
    tracks, then the dense method).  With them in the Aberth separation (SEPARATION_COPIES = 2; not the default, see
    hill_tracking.SEPARATION_COPIES) the dense fallbacks drop (measured 14 -> 6 before the predictor kept the roots
    whose conjugate structure changed within its history, hill_tracking.structure_changed; 3 and 3 since: no more),
    and the multipliers stay the dense method's at every point (mu_max to 1e-6: the tracker's tolerance at the fold's
    double root, measured 2.6e-8; the same verdicts away from mu = 1).  Since Liouville's test allows for the strip
    edge's split copies (hill_tracking.EDGE_REACH) there are none left with either setting (0 and 0)."""
    from flutterlab.stability import hill_tracking
    from flutterlab.stability.hill import hill_stability

    sysm = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    hopf = linear_analysis(sysm, 150.0, 450.0).onsets[1]
    opts = dict(hopf=hopf, v_min=150.0, v_max=350.0, amplitude_max=1.0, check_stability_changes=False)
    dense = {}
    for k in (1, 2):
        monkeypatch.setattr(hill_tracking, "SEPARATION_COPIES", k)
        cont = Continuation(sysm, 8, "hill", **opts)
        br = cont.run()
        dense[k] = cont._tracker.n_dense
        if k == 2:
            p = cont.problem
            for q in br.points:
                ref = hill_stability(p, p.aft(q.coefficients)[1], q.omega, q.V)
                assert abs(ref.mu_max - q.mu_max) <= 1e-6
                if abs(ref.mu_max - 1.0) > 1e-6:
                    assert (ref.mu_max < 1.0) == (q.mu_max < 1.0)
    assert dense[2] <= dense[1] <= 3  # measured 3 and 3 (see the docstring)


def test_the_dense_selection_keeps_liouvilles_sum_at_the_strip_edge(monkeypatch):
    """TR9's whirl branch at H = 8, 345.3 m/s: a deep conjugate pair (|mu| ~ 1.5e-6) sits at the strip's edge, where its
    copies differ by 1.6e-3 omega in the real part.  The plain "imag" selection takes that class twice and drops the
    pair near -5 +- 12.3i (|mu| ~ 0.27), so the exponents' sum misses the mean trace of the periodic Jacobian (the Hill
    matrix's trace over 2H+1, Liouville's formula) by ~90 1/s; the selection checked against it (hill._edge_classes)
    keeps the sum to its truncation error (measured 0.02 1/s) and has the -5 pair.  Tolerances: 1 1/s for the sum
    (a class taken twice misses by ~90), the pair's real part within 0.5 of -5.0 1/s."""
    from flutterlab.stability import hill
    from flutterlab.stability.hill import hill_exponents, hill_matrix

    sysm = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    hopf = linear_analysis(sysm, 150.0, 450.0).onsets[1]
    cont = Continuation(sysm, 8, "none", hopf=hopf, v_min=150.0, v_max=350.0, amplitude_max=1.0,
                        check_stability_changes=False)
    cont.run()
    (pt,) = cont.points_at_speed(345.3)
    p = cont.problem
    dF = p.aft(pt.coefficients)[1]
    trace = float(np.trace(hill_matrix(p, dF, pt.omega, pt.V))) / (2 * p.harmonics + 1)

    def exponents():
        return hill_exponents(p, dF, pt.omega, pt.V)[0]

    lam = exponents()
    assert abs(lam.real.sum() - trace) < 1.0
    assert np.any((np.abs(lam.real + 5.0) < 0.5) & (np.abs(lam.imag) > 10.0))
    monkeypatch.setattr(hill, "LIOUVILLE_SELECT", np.inf)  # the plain selection: the case the check repairs
    assert abs(exponents().real.sum() - trace) > 10.0


def test_the_dense_selection_keeps_an_edge_pair_about_to_meet_on_the_negative_axis(monkeypatch):
    """TR9's whirl branch at H = 8, 347.86 m/s (its Neimark-Sacker point): the pair -5.08 +- 12.01i (|mu| ~ 0.26) lies
    0.009 omega from its conjugate's copies with no copy of its own class next to its conjugate, so the plain and the
    edge's selections count its conjugate as a copy (one self-conjugate class) and take a deep class three times:
    the sum misses the mean trace by 46.5 1/s.  hill._edge_classes' third selection, which counts exact conjugates as
    pair members, keeps it to the truncation error (measured 0.017 1/s) with both members of the -5.08 pair.
    Tolerances as the test above: 1 1/s for the sum, 10 1/s for the miss without the third selection."""
    from flutterlab.stability import hill
    from flutterlab.stability.hill import hill_exponents, hill_matrix

    sysm = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    cont = Continuation(sysm, 8, "none", hopf=whirl_hopf(sysm), v_min=150.0, v_max=350.0, amplitude_max=1.0,
                        check_stability_changes=False)
    cont.run()
    (pt,) = cont.points_at_speed(347.86)
    p = cont.problem
    dF = p.aft(pt.coefficients)[1]
    trace = float(np.trace(hill_matrix(p, dF, pt.omega, pt.V)).real) / (2 * p.harmonics + 1)
    lam = hill_exponents(p, dF, pt.omega, pt.V)[0]
    assert abs(lam.real.sum() - trace) < 1.0
    pair = lam[(np.abs(lam.real + 5.08) < 0.1) & (np.abs(lam.imag) > 10.0)]
    assert len(pair) == 2 and abs(pair[0] - pair[1].conjugate()) < 1e-6
    select = hill.select_exponents
    monkeypatch.setattr(hill, "select_exponents", lambda *a, conjugate_members=False, **k: select(*a, **k))
    assert abs(hill_exponents(p, dF, pt.omega, pt.V)[0].real.sum() - trace) > 10.0


def test_tracks_that_follow_the_other_copy_of_an_edge_pair_pass_liouvilles_test(monkeypatch):
    """TR9's whirl branch at H = 8: near 345-349 m/s a conjugate pair at the strip's edge (-5.0 +- 12.3i, |mu| ~ 0.27,
    and a deep one) comes within 0.011-0.021 omega of its conjugate's copies, which the truncation splits from it by up
    to 1.7e-3 omega in the real part.  A track that follows the other copy keeps the multipliers (conjugates of each
    other in exact arithmetic) but moves Liouville's sum by 0.03-0.08 1/s, beyond liouville_tol (0.03 1/s there):
    without the edge's allowance (hill_tracking.EDGE_REACH = 0) the three such points are solved densely, and with it
    none.  At every point of the branch the tracked multipliers are the dense method's: mu_max to 1e-6 (the refined
    fold's double root, measured 7.1e-7) and the sorted moduli to 5e-3 (the edge copies' truncation error in the real
    part, measured 2.2e-3; a lost or doubled multiplier moves a modulus by 0.01 or more there, 0.26 at 347.86 m/s
    before the dense selection's third candidate, hill._edge_classes)."""
    from flutterlab.stability import hill_tracking
    from flutterlab.stability.hill import hill_stability

    sysm = get_model("tr9", Kb2=-20.04, Kb3=379.0)
    opts = dict(hopf=whirl_hopf(sysm), v_min=150.0, v_max=350.0, amplitude_max=1.0, check_stability_changes=False)
    monkeypatch.setattr(hill_tracking, "EDGE_REACH", 0.0)
    off = Continuation(sysm, 8, "hill", **opts)
    off.run()
    assert off._tracker.n_dense == 3 and off._tracker.failures == {"liouville": 3}
    monkeypatch.undo()
    cont = Continuation(sysm, 8, "hill", **opts)
    br = cont.run()
    assert cont._tracker.n_dense == 0 and not cont._tracker.failures
    p = cont.problem
    for q in br.points:
        ref = hill_stability(p, p.aft(q.coefficients)[1], q.omega, q.V)
        assert abs(ref.mu_max - q.mu_max) <= 1e-6, q.V
        if abs(ref.mu_max - 1.0) > 1e-6:
            assert (ref.mu_max < 1.0) == (q.mu_max < 1.0), q.V
        np.testing.assert_allclose(np.sort(np.abs(q.floquet.multipliers)), np.sort(np.abs(ref.multipliers)),
                                   rtol=0, atol=5e-3, err_msg=f"V = {q.V}")
