"""Continuation from the Hopf point: folds, amplitudes and stop rules against independent truth.

Truth: the fold of rig-cfg1-lee from a high-accuracy collocation run (14.6854 m/s, issue #2) and
LCO amplitudes from time integration (timedomain.settle_to_lco, 0.02703 m / 0.08134 rad at 16 m/s).
"""

import json

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.continuation import Continuation, continue_lco, harmonic_convergence
from flutterlab.errors import ConvergenceError, NoHopfError, ParameterError
from flutterlab.linear import linear_analysis
from flutterlab.timedomain import settle_to_lco

FOLD_COLLOCATION = 14.6854  # m/s, high-accuracy collocation (issue #2)


def test_starts_at_the_linear_hopf_point(rig, rig_h8):
    br = rig_h8.branch
    hopf = linear_analysis(rig, 0, 30).first_flutter()
    assert br.hopf[0]["V"] == pytest.approx(hopf.V, abs=2e-8)  # both refined to 1e-8 m/s
    first = br.points[0]
    assert first.kind == "hopf-start"
    # small-amplitude LCO: V and omega within O(eps^2) of the Hopf values
    assert first.V == pytest.approx(hopf.V, rel=1e-5)
    assert first.omega == pytest.approx(hopf.omega, rel=1e-5)


def test_fold_matches_collocation(rig_h8):
    """Fold located to solver tolerance; agrees with collocation to 1e-4 relative (issue #2)."""
    br = rig_h8.branch
    assert len(br.folds) == 1
    Vf = br.folds[0]["V"]
    assert Vf == pytest.approx(FOLD_COLLOCATION, rel=1e-4)
    # refined, not just flagged: no branch point lies below the fold speed
    assert br.V.min() >= Vf - 1e-8 * Vf
    fold_pt = [p for p in br.points if p.kind == "fold"][0]
    assert abs(fold_pt.tangent_V) < 1e-6


def test_fold_is_converged_in_harmonics():
    """Harmonic-convergence study: the fold speed settles to < 1e-7 relative by H = 8."""
    study = harmonic_convergence(get_model("rig-cfg1-lee"), harmonics=(1, 3, 5, 8, 12), speeds=(16.0,), v_max=18.5)
    t = study.table()
    dV = np.abs(np.array(t["fold_dV"]))
    assert dV[0] > 1e-2  # H = 1 is visibly off (13.6 m/s)
    assert dV[3] < 1e-7 * FOLD_COLLOCATION  # H = 8 against H = 12
    assert np.all(np.diff(dV[:-1]) < 0)  # monotone convergence


def test_stable_lco_amplitudes_match_time_integration(rig_h8):
    """Half peak-to-peak amplitudes within 0.1 % of the time-domain values at 16 and 17 m/s."""
    dofs = rig_h8.system.dofs
    for V, h_ref, a_ref in [(16.0, 0.02703, 0.08134), (17.0, 0.03088, 0.08762)]:
        pts = rig_h8.points_at_speed(V)
        assert len(pts) == 2  # unstable (small) and stable (large) LCO coexist
        small, large = sorted(pts, key=lambda p: p.measures["amp"][1])
        assert not small.stable and large.stable
        assert large.V == pytest.approx(V, abs=1e-9)
        assert large.measures["amp"][dofs.index("h")] == pytest.approx(h_ref, rel=1e-3)
        assert large.measures["amp"][dofs.index("alpha")] == pytest.approx(a_ref, rel=1e-3)


def test_stable_lco_matches_direct_simulation(rig, rig_h8):
    """Same LCO from settle_to_lco: amplitude and frequency agree to 1e-5 relative at H = 8."""
    orbit = settle_to_lco(rig, 16.0, np.array([0, 0, 0, 0, 0.15, 0.0]))
    large = max(rig_h8.points_at_speed(16.0), key=lambda p: p.measures["amp"][1])
    assert large.omega == pytest.approx(orbit.omega, rel=1e-5)
    assert large.measures["amp"][1] == pytest.approx(orbit.amplitude("alpha"), rel=1e-5)


def test_one_stability_change_at_the_fold(rig_h8):
    br = rig_h8.branch
    assert len(br.stability_changes) == 1
    sc = br.stability_changes[0]
    assert sc["kind"] == "fold"
    assert sc["V"] == pytest.approx(br.folds[0]["V"], rel=1e-6)
    # unstable before the fold, stable after (subcritical Hopf)
    Vs, stable = br.V, br.stable
    i_fold = [i for i, p in enumerate(br.points) if p.kind == "fold"][0]
    assert not stable[1:i_fold - 2].any()
    assert stable[i_fold + 2:].all()


def test_freeplay_branch_against_time_integration():
    """Freeplay (K_alpha = 0): stable-branch amplitudes against time integration.

    Gibbs error of the AFT on the kinked force (thesis §3.4) limits the agreement; at H = 12 it is
    below 0.5 %, stated against settle_to_lco at 25 m/s and the spec's readings at 20/25/29 m/s.
    """
    sys_ = get_model("aerofoil-r1-freeplay")
    cont = Continuation(sys_, 12, "none", v_max=30.0)
    br = cont.run()
    assert br.status == "v_max reached"
    orbit = settle_to_lco(sys_, 25.0, np.array([0, 0, 0, 0.1]))
    amps = {V: max(p.measures["amp"][1] for p in cont.points_at_speed(V)) for V in (20.0, 25.0, 29.0)}
    assert amps[25.0] == pytest.approx(orbit.amplitude("alpha"), rel=5e-3)
    for V, ref in [(20.0, 0.055), (25.0, 0.096), (29.0, 0.255)]:
        assert amps[V] == pytest.approx(ref, rel=0.02)  # readings given to 2-3 figures


def test_passes_two_folds_in_opposite_directions():
    """Ka3 < 0, Ka5 > 0, Ka7 < 0 ... an S-shaped branch: folds with dV/ds turning both ways."""
    from flutterlab.models import Polynomial

    base = get_model("rig-cfg1-lee")
    nl = Polynomial("alpha", (3, 5, 7), (-3000.0, 2.0e6, -3.0e8))
    sys_ = base.with_nonlinearities([nl])
    br = continue_lco(sys_, 7, "none", v_max=30.0, amplitude_max=0.12, max_points=600)
    assert br.status in ("amplitude limit", "v_max reached"), br.message
    assert len(br.folds) >= 2
    # tangent V component changes sign at each fold, in alternating directions
    tv = np.array([p.tangent_V for p in br.points if p.kind == "regular"])
    signs = np.sign(tv[np.abs(tv) > 1e-9])
    changes = np.flatnonzero(np.diff(signs))
    assert len(changes) == len(br.folds)
    assert signs[changes[0]] != signs[changes[1]]


def test_an_orbit_is_snapped_onto_the_symmetric_one_only_when_that_solves_the_equations(monkeypatch):
    """The symmetric snap (solver.SYMMETRIC_SNAP) must never touch an orbit whose even harmonics are real: the rig with
    a small quadratic pitch stiffness (Ka2 = 0.01 N m/rad^2 beside Ka3 = 5007 N m/rad^3) has even harmonics of 1e-8 to
    4e-6 of its orbit, inside the snap's window.  Their projection does not solve the equations (its even residual is
    the dropped content times the stiffness), so it is refused, the snap is switched off for the run, and the branch
    is bit for bit the one without the snap.  With the cubic alone (Ka2 = 0, an odd force) the orbits are symmetric to
    rounding and nothing is snapped."""
    from flutterlab.continuation import solver
    from flutterlab.hbm.fourier import row_harmonics

    H = 5
    even = row_harmonics(H) % 2 == 0
    quad = get_model("rig-cfg1-lee", Ka2=0.01)
    cont = Continuation(quad, H, "hill", v_max=22.0)
    br = cont.run()
    content = [np.max(np.abs(np.asarray(q.coefficients)[even])) / np.max(np.abs(q.coefficients)) for q in br.points]
    assert 1e-13 < min(content) and max(content) < solver.SYMMETRIC_SNAP  # inside the window: the snap was tried
    assert cont.n_snapped == 0 and cont._snap is False
    monkeypatch.setattr(solver, "SYMMETRIC_SNAP", 0.0)
    ref = Continuation(quad, H, "hill", v_max=22.0).run()
    assert np.array_equal(br.V, ref.V) and np.array_equal(br.coefficients, ref.coefficients)
    assert np.array_equal(br.mu_max, ref.mu_max)
    monkeypatch.undo()
    odd = Continuation(get_model("rig-cfg1-lee", Ka2=0.0), H, "hill", v_max=22.0)
    odd.run()
    assert odd.n_snapped == 0 and odd._snap is True


def test_deterministic():
    sys_ = get_model("rig-cfg1-lee")
    a = continue_lco(sys_, 5, "none", v_max=20.0)
    b = continue_lco(sys_, 5, "none", v_max=20.0)
    assert np.array_equal(a.V, b.V) and np.array_equal(a.coefficients, b.coefficients)


def test_stop_rules_and_partial_results(rig):
    br = continue_lco(rig, 5, "none", v_max=22.0, max_points=10)
    assert br.status == "max points" and len(br) == 10
    br = continue_lco(rig, 5, "none", v_max=22.0, amplitude_max=0.03)
    assert br.status == "amplitude limit"
    assert np.hypot(br.points[-2].coefficients[1], br.points[-2].coefficients[2]).max() <= 0.03
    # a corrector that cannot converge: the points found so far are returned with a status
    br = continue_lco(rig, 5, "none", v_max=22.0, max_newton=1, min_step=1e-3)
    assert br.status == "failed" and len(br) >= 1 and "corrector failed" in br.message


def test_cancel_returns_what_was_found(rig):
    cont = Continuation(rig, 5, "none", v_max=22.0)
    for n, _ in enumerate(cont, 1):
        if n == 5:
            cont.cancel()
    assert cont.branch.status == "cancelled" and len(cont.branch) == 5


def test_errors(rig):
    with pytest.raises(NoHopfError, match="no flutter"):
        continue_lco(rig, 5, v_max=15.0)
    with pytest.raises(ParameterError, match="stability"):
        Continuation(rig, 5, "wrong")
    with pytest.raises(ParameterError, match="unknown continuation option"):
        Continuation(rig, 5, max_pionts=3)
    with pytest.raises(ParameterError, match="v_min < v_max"):
        Continuation(rig, 5, v_min=20.0, v_max=10.0)
    with pytest.raises(ParameterError, match="finite"):
        Continuation(rig, 5, step=float("nan"))
    for bad in (-1, 0.5, True, float("nan"), float("inf"), "1"):
        with pytest.raises(ParameterError, match="hopf_index"):
            Continuation(rig, 5, hopf_index=bad)
    with pytest.raises(NoHopfError, match="onset number 2 .* it has 1 there"):
        continue_lco(rig, 5, v_max=30.0, hopf_index=1)  # the rig flutters once below 30 m/s (17.96)
    with pytest.raises(ConvergenceError, match="Hopf"):
        # Newton allowed 2 iterations at the start cannot converge: a clear error, not a hang
        continue_lco(rig, 5, v_max=22.0, max_newton=1, newton_tol=1e-14)


def test_branch_files(tmp_path, rig_h8):
    br = rig_h8.branch
    br.save(tmp_path)
    header = (tmp_path / "branch.csv").read_text().splitlines()[0].split(",")
    for col in ["s", "V", "omega", "stable", "mu_max"]:
        assert col in header
    for d in ("h", "alpha", "w"):
        for m in ("a1", "amp", "max", "min"):
            assert f"{m}_{d}" in header
    summ = json.loads((tmp_path / "summary.json").read_text())
    for key in ["status", "message", "hopf", "folds", "stability_changes", "n_points", "harmonics", "wall_time_s"]:
        assert key in summ
    assert summ["n_points"] == len(br) and summ["folds"][0]["a1_alpha"] > 0


def test_branch_round_trip(tmp_path, rig_h8):
    """save/load keeps every point's coefficients, multipliers and the special points."""
    from flutterlab.continuation import Branch

    br = rig_h8.branch
    br.save(tmp_path)
    again = Branch.load(tmp_path)
    assert len(again) == len(br) and again.folds == json.loads(json.dumps(br.folds))
    assert np.array_equal(again.coefficients, br.coefficients)
    assert np.allclose(again.multipliers(), br.multipliers())
    assert np.array_equal(again.stable, br.stable)
    assert np.allclose(again.measure("amp", "alpha"), br.measure("amp", "alpha"))


def test_orbit_at_speed_is_the_higher_order_branch_point(rig, rig_h8):
    """The stability-change check re-converges an orbit at H' from the padded H coefficients at its own speed
    (continuation/resolution.py): it is the point of a whole H' = 10 continuation at that speed, to Newton's
    tolerance (frequency 1e-9, coefficients 1e-7 relative), and its dense Hill verdicts are those of that branch."""
    from flutterlab.continuation.resolution import check_stability_change, orbit_at_speed
    from flutterlab.hbm.residual import HBMProblem

    cont10 = Continuation(rig, 10, "hill", v_max=22.0)
    cont10.run()
    p10 = HBMProblem(rig, 10)
    for V in (15.0, 17.0):
        for p in rig_h8.points_at_speed(V):
            a0 = np.zeros((21, 1))
            a0[:17] = p.coefficients
            a, w, _ = orbit_at_speed(p10, a0, p.omega, p.V)
            q = min(cont10.points_at_speed(V), key=lambda q: abs(q.coefficients[1:3] - a[1:3]).max())
            assert w == pytest.approx(q.omega, rel=1e-9)
            assert np.abs(a - q.coefficients).max() < 1e-7 * np.abs(a).max()
    # two neighbouring points on either side of nothing: the check repeats both verdicts
    pts = [p for p in rig_h8.branch.points if p.kind == "regular" and 15.0 < p.V < 16.0]
    chk = check_stability_change(rig, 8, pts[0], pts[1])
    assert chk.harmonics == 10 and chk.confirmed is True and chk.stable == (pts[0].stable, pts[1].stable)


def test_truncation_is_said_where_the_highest_harmonics_are_not_small(rig):
    """H = 1 (describing function: fold 13.598 m/s against 14.685, 7 % off) and H = 3 (13 % in harmonics 2-3) say
    that the truncation may matter; H = 8 (harmonics 7-8 below 1e-4 of the first) does not."""
    msg = {H: Continuation(rig, H, "none", v_max=22.0).run().message for H in (1, 2, 3, 8)}
    assert "single-harmonic (describing-function) approximation" in msg[1]
    assert "the second harmonic reaches 12.5 % of the first" in msg[2]  # not the first harmonic itself (100 %)
    assert "the truncation at H = 3 may move folds and amplitudes" in msg[3]
    assert "truncation" not in msg[8] and "describing" not in msg[8]


def test_a_widened_check_keeps_a_definite_verdict_when_the_orbit_fails_further_out(monkeypatch):
    """Widening a 'not confirmed' check tries points further out; where Newton fails at H' there, the side keeps
    its last verdict: the check stays 'not confirmed' (it became 'could not be checked', and the warning was lost)."""
    import math
    from types import SimpleNamespace as NS

    import flutterlab.continuation.resolution as res

    monkeypatch.setattr(res, "_problem_at", lambda system, H2: (object(), ""))
    monkeypatch.setattr(res, "_tracker", lambda problem, sorting: None)
    monkeypatch.setattr(res, "_verdict", lambda problem, q, sorting, tracker=None: (None, math.nan,
                                                                                   f"the orbit at V = {q.V:g}: failed"))
    chk = res.ChangeCheck(5, False, (10.0, 10.01), (False, False), (1.01, 1.02))
    before, after = NS(V=10.0, stable=False), NS(V=10.01, stable=True)
    got = res.widen_check(None, 3, chk, before, after, [], [NS(V=10.02, stable=True), NS(V=10.024, stable=True)], 10.005)
    assert got.confirmed is False and got.stable == (False, False)
