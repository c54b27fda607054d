"""Linear analysis: flutter speeds of the presets (aerofoil.md §0, §5, §6), eigenvalues, root loci, errors.

Reference speeds are the spec's values (aerofoil.md §5.1 table, §5.2, §6.2), quoted to 3 decimals,
so a tolerance of 1e-3 m/s covers their rounding (<= 5e-4) with margin; the analysis itself refines
to 1e-8 m/s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flutterlab import NoHopfError, ParameterError, get_model
from flutterlab.linear import eigenvalues, linear_analysis, root_locus

# Jones constants of the Wagner function (aerofoil.md §1 item 4)
C1, C2, C3, C4 = 0.165, 0.0455, 0.335, 0.3


def spec_rig_Q(V, *, b=0.15, a=-0.5, m_w=5.3, m_T=16.9, x_alpha=0.24, I_alpha=0.1724, rho=1.204,
               K_h=3529.4, K_alpha=54.1162, c_h=14.5756, c_alpha=0.5628):
    """Q(V) of the 3x3 Wagner model written out from aerofoil.md §3.1-§3.4, independent of flutterlab."""
    pi = math.pi
    phi0 = 1 - C1 - C3
    e, g = 0.5 - a, a + 0.5
    cc, cw = C1 * C2 + C3 * C4, C2 * C4 * (C1 + C3)
    M = np.array([[m_T, m_w * x_alpha * b, 0], [m_w * x_alpha * b, I_alpha, 0], [0, 0, 1]])
    D = np.diag([c_h, c_alpha, 0.0])
    K = np.diag([K_h, K_alpha, 0.0])
    A = rho * np.array([[-pi * b**2, a * pi * b**3, 0], [a * pi * b**3, -pi * (1 / 8 + a**2) * b**4, 0], [0, 0, 0]])
    B = np.array([
        [-2 * pi * rho * V * b * phi0, -pi * rho * V * b**2 * (1 + 2 * phi0 * e), -2 * pi * rho * V**2 * b * cc],
        [2 * pi * rho * V * b**2 * g * phi0, -pi * rho * V * b**3 * e * (1 - 2 * phi0 * g), 2 * pi * rho * V**2 * b**2 * g * cc],
        [1 / b, e, -(C2 + C4) * V / b],
    ])
    C = np.array([
        [0, -2 * pi * rho * V**2 * b * phi0, -2 * pi * rho * V**3 * cw],
        [0, 2 * pi * rho * V**2 * b**2 * g * phi0, 2 * pi * rho * V**3 * b * g * cw],
        [0, V / b, -C2 * C4 * V**2 / b**2],
    ])
    Minv = np.linalg.inv(M - A)
    n = 3
    return np.block([[Minv @ (B - D), Minv @ (C - K)], [np.eye(n), np.zeros((n, n))]])


def _sorted(lam):
    lam = np.asarray(lam)
    return lam[np.lexsort((lam.imag, np.round(lam.real, 9)))]


# ----------------------------------------------------------------------------- flutter speeds
@pytest.mark.parametrize(
    "name, overrides, v_ref",
    [
        ("rig-cfg1-lee", {}, 17.957),  # aerofoil.md §6.1 (Lee's code: 17.9572)
        ("rig-cfg1", {}, 17.946),  # §5.1, Table B.1 with m_T = 16.9, rho = 1.204
        ("rig-cfg2", {}, 25.966),  # §5.1
        ("aerofoil-r1", {"K_alpha": 37.547}, 31.450),  # §5.2 / §6.2 (R1 reconstruction)
    ],
)
def test_flutter_speed_presets(name, overrides, v_ref):
    sys = get_model(name, **overrides)
    la = linear_analysis(sys, 0.0, 60.0)
    first = la.first_flutter()
    assert first.V == pytest.approx(v_ref, abs=1e-3)
    assert first.direction == +1
    assert first.omega > 0
    assert la.divergence == []


def test_rig_flutter_frequency():
    # aerofoil.md §6.1: 2.464 Hz at V_f (quoted to 3 decimals)
    first = linear_analysis(get_model("rig-cfg1-lee"), 0.0, 40.0).first_flutter()
    assert first.frequency_hz == pytest.approx(2.464, abs=1e-3)


def test_freeplay_structural_zero_is_not_flutter_or_divergence():
    # aerofoil.md §3.5/§6.2: K_alpha = 0 gives a structural zero eigenvalue for every V (round-off
    # +-1e-14 with a random sign); a naive max-Re test flags V ~ 0.5 m/s.  The true flutter speed of
    # R1 with K_alpha = 0 is 10.53 m/s (quoted to 2 decimals, hence abs 5e-3).
    sys = get_model("aerofoil-r1-freeplay")
    lam0 = np.linalg.eigvals(sys.Q(5.0))
    assert np.min(np.abs(lam0)) < 1e-9  # the structural zero really is there
    la = linear_analysis(sys, 0.0, 30.0)
    assert la.divergence == []
    assert all(c.omega > 1.0 for c in la.flutter)
    first = la.first_flutter()
    assert first.V == pytest.approx(10.53, abs=5e-3)
    assert la.locus.zero_mask.any()


# ----------------------------------------------------------------------------- eigenvalues
@pytest.mark.parametrize("V", [0.0, 5.0, 17.957, 30.0])
def test_eigenvalues_match_independent_spec_matrices(V):
    # Q written out from the spec's formulas and a direct numpy eig; 1e-9 relative to the spectral
    # radius (double-precision eig of a 6x6 matrix is good to ~1e-13 relative).
    sys = get_model("rig-cfg1-lee")
    Qs = spec_rig_Q(V)
    assert np.allclose(sys.Q(V), Qs, rtol=1e-12, atol=1e-12 * np.abs(Qs).max())
    ours = _sorted(eigenvalues(sys, V))
    ref = _sorted(np.linalg.eigvals(Qs))
    assert np.max(np.abs(ours - ref)) < 1e-9 * np.max(np.abs(ref))


def test_eigenvalues_r1_spec_numbers():
    # aerofoil.md §5.2: R1 (K_alpha = 37.34) at V = 31.45 m/s: eig(Q) = 0.209 +- 41.22i, -10.51 +- 38.05i
    # (printed to 3-4 significant figures, hence the tolerances), q_n = [2.26228, -86.9194, 0, 0].
    sys = get_model("aerofoil-r1")
    lam = eigenvalues(sys, 31.45)
    up = np.sort_complex(lam[lam.imag > 0])
    assert up[0].real == pytest.approx(-10.51, abs=5e-3) and up[0].imag == pytest.approx(38.05, abs=5e-3)
    assert up[1].real == pytest.approx(0.209, abs=5e-4) and up[1].imag == pytest.approx(41.22, abs=5e-3)
    assert np.allclose(sys.q_n(31.45)[:, 0], [2.26228, -86.9194, 0, 0], rtol=1e-5, atol=1e-12)


def test_eigenvalues_sorted_by_real_part():
    lam = eigenvalues(get_model("rig-cfg1-lee"), 10.0)
    assert lam.shape == (6,)
    assert np.all(np.diff(np.round(lam.real, 12)) <= 0)


# ----------------------------------------------------------------------------- refinement
@pytest.mark.parametrize("name, overrides", [("rig-cfg1-lee", {}), ("aerofoil-r1", {"K_alpha": 37.547})])
def test_crossing_refined_to_tolerance(name, overrides):
    # Brent refinement to tol = 1e-8 m/s: Re(psi) at the reported V is ~ dRe/dV * 1e-8 (< 1e-8 1/s
    # for these models), it changes sign across V +- 1e-6, and dRe/dV agrees with a finite difference.
    sys = get_model(name, **overrides)
    c = linear_analysis(sys, 0.0, 50.0, tol=1e-8).first_flutter()

    def lam_near(V):
        lam = np.linalg.eigvals(sys.Q(V))
        return lam[np.argmin(np.abs(lam - c.eigenvalue))]

    assert abs(lam_near(c.V).real) < 1e-8 * max(1.0, abs(c.dRe_dV)) + 1e-12
    assert abs(c.eigenvalue.real) < 1e-8 * max(1.0, abs(c.dRe_dV)) + 1e-12
    assert lam_near(c.V - 1e-6).real < 0 < lam_near(c.V + 1e-6).real
    assert c.omega == pytest.approx(lam_near(c.V).imag, rel=1e-10)
    h = 1e-4
    fd = (lam_near(c.V + h).real - lam_near(c.V - h).real) / (2 * h)
    assert c.dRe_dV == pytest.approx(fd, rel=1e-5)
    assert c.dRe_dV > 0


def test_flutter_eigenvector_normalised_and_an_eigenvector():
    sys = get_model("rig-cfg1-lee")
    c = linear_analysis(sys, 0.0, 30.0).first_flutter()
    v = c.eigenvector
    assert v.shape == (sys.n_state,)
    assert v[sys.nl_state_index[0]] == 1.0 + 0.0j  # alpha displacement entry exactly 1
    Q = sys.Q(c.V)
    assert np.linalg.norm(Q @ v - c.eigenvalue * v) < 1e-9 * np.linalg.norm(Q, 2) * np.linalg.norm(v)


# ----------------------------------------------------------------------------- root locus
def test_root_locus_shapes():
    sys = get_model("rig-cfg1-lee")
    rl = root_locus(sys, 0.0, 30.0, n=61)
    assert rl.V.shape == (61,)
    for arr in (rl.eigenvalues, rl.frequency_hz, rl.damping_ratio, rl.natural_frequency_hz, rl.zero_mask):
        assert arr.shape == (61, 6)
    assert rl.V[0] == 0.0 and rl.V[-1] == 30.0
    # tracked columns are continuous: each step changes an eigenvalue by far less than its size
    step = np.abs(np.diff(rl.eigenvalues, axis=0))
    assert np.max(step) < 0.2 * np.max(np.abs(rl.eigenvalues))
    # each row is the spectrum at that speed
    for i in (0, 30, 60):
        assert np.allclose(_sorted(rl.eigenvalues[i]), _sorted(np.linalg.eigvals(sys.Q(rl.V[i]))), atol=1e-9)
    d = rl.to_dict()
    assert len(d["V"]) == 61 and np.array(d["real"]).shape == (61, 6)


def test_linear_analysis_locus_and_dict():
    la = linear_analysis(get_model("rig-cfg1-lee"), 0.0, 30.0, dv=0.1)
    assert la.locus.V.shape == (301,)
    assert la.locus.eigenvalues.shape == (301, 6)
    d = la.to_dict()
    assert d["flutter"][0]["V"] == pytest.approx(17.957, abs=1e-3)
    assert set(d) == {"flutter", "divergence"}


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(v_min=20.0, v_max=10.0),
        dict(v_min=10.0, v_max=10.0),
        dict(v_min=float("nan"), v_max=10.0),
        dict(v_min=0.0, v_max=float("inf")),
        dict(v_min=0.0, v_max=10.0, dv=0.0),
        dict(v_min=0.0, v_max=10.0, dv=-1.0),
        dict(v_min=0.0, v_max=10.0, tol=float("nan")),
    ],
)
def test_linear_analysis_bad_input(kwargs):
    with pytest.raises(ParameterError):
        linear_analysis(get_model("rig-cfg1-lee"), **kwargs)


@pytest.mark.parametrize("args", [(20.0, 10.0), (float("nan"), 1.0), (0.0, 10.0, 1)])
def test_root_locus_bad_input(args):
    with pytest.raises(ParameterError):
        root_locus(get_model("rig-cfg1-lee"), *args)


def test_eigenvalues_bad_speed():
    with pytest.raises(ParameterError):
        eigenvalues(get_model("rig-cfg1-lee"), float("nan"))


def test_first_flutter_raises_when_none_in_range():
    la = linear_analysis(get_model("rig-cfg1-lee"), 0.0, 10.0)
    assert la.flutter == [] and la.onsets == []
    with pytest.raises(NoHopfError, match="no flutter"):
        la.first_flutter()


def _python_track_list(Vs, raws):
    """The scan's tracking without the compiled rows (flutterlab.linear._track_list's numpy loop)."""
    import flutterlab.linear as lin

    saved, lin._track_rows = lin._track_rows, None
    try:
        return lin._track_list(Vs, raws)
    finally:
        lin._track_rows = saved


def test_the_compiled_scan_tracking_is_the_numpy_one_bit_for_bit():
    """flutterlab._scan.track_rows (the common case of the speed scan's eigenvalue tracking) gives the numpy loop's
    ordering exactly: on the rig, TR9 and the quasi-steady aerofoil over their scans (with uneven steps), and on
    eigenvalues that cross (the nearest ones are then not a permutation and the optimal assignment decides) or are not
    finite (refused on both paths)."""
    import flutterlab.linear as lin
    from flutterlab.models.modelfile import load_model

    if lin._track_rows is None:
        pytest.skip("compiled kernels not built")
    example = Path(__file__).resolve().parents[1] / "assets" / "example_model.toml"
    rng = np.random.default_rng(3)
    for sys_, v_max in ((get_model("rig-cfg1-lee"), 22.0), (get_model("tr9"), 450.0), (load_model(example), 60.0)):
        Vs = np.sort(np.concatenate([[0.0, v_max], rng.uniform(0.0, v_max, 150)])).tolist()
        raws = np.linalg.eigvals(lin._Q_stack(sys_, np.array(Vs)))
        got = lin._track_list(Vs, raws)
        assert np.array_equal(got, _python_track_list(Vs, raws))
        assert not np.array_equal(got, raws)  # the tracking reorders
    # two eigenvalues that pass each other: at the crossing both predictions are nearest to one of them
    Vs = np.linspace(0.0, 1.0, 41).tolist()
    raws = [np.array([complex(v, 1.0), complex(1.0 - v, 1.0), -2.0 + 0.0j])[rng.permutation(3)] for v in Vs]
    got = lin._track_list(Vs, raws)
    assert np.array_equal(got, _python_track_list(Vs, raws))
    bad = [r.copy() for r in raws]
    bad[7][1] = complex(np.nan, 0.0)
    for track in (_python_track_list, lin._track_list):  # both hand the row to the assignment, which refuses it
        with pytest.raises(ValueError, match="non-finite"):
            track(Vs, bad)


def test_the_scan_masks_from_the_norms_where_needed_are_those_of_the_two_norms():
    """linear._two_norms_where_needed (the SVD only where a threshold could depend on it) gives the structural-zero
    and neutral masks of the 2-norms at every speed, on models with structural zeros (freeplay), undamped samples
    (V = 0) and neither; the helper's eigenvalues are np.linalg.eigvals' bit for bit, and a non-finite matrix is
    refused as there."""
    import flutterlab.linear as lin

    for name, v_max in (("aerofoil-r1-freeplay", 60.0), ("rig-cfg1-lee", 22.0), ("tr9", 450.0), ("rig-cfg2-lee-2dof", 40.0)):
        sys_ = get_model(name)
        Vs = np.linspace(0.0, v_max, 121)
        Qs = lin._Q_stack(sys_, Vs)
        lam = lin._tracked_eigenvalues(sys_, Vs, Qs)
        masks = []
        for norms in (np.linalg.norm(Qs, 2, axis=(1, 2)), lin._two_norms_where_needed(Qs, lam, lin.ZERO_TOL,
                                                                                        lin.NEUTRAL_TOL)):
            zero = np.abs(lam) < lin.ZERO_TOL * np.maximum(1.0, norms)[:, None]
            masks.append((zero, lin._neutral_mask(Vs, lam, zero, norms, lin.NEUTRAL_TOL)))
        assert np.array_equal(masks[0][0], masks[1][0]) and np.array_equal(masks[0][1], masks[1][1])
        Q = sys_.Q(0.5 * v_max)
        assert np.array_equal(lin._eigvals(Q), np.linalg.eigvals(Q).astype(complex))
    # synthetic speeds with an undamped pair (neutral), a structural zero and damped modes, at several scales of Q
    rng = np.random.default_rng(5)
    Qs = []
    for v in np.linspace(0.1, 3.0, 30):
        k = 10.0 ** rng.uniform(-3, 6)
        Qs.append(np.array([[0.0, 1.0, 0, 0, 0], [-k, 0.0, 0, 0, 0], [0, 0, 0.0, 0, 0], [0, 0, 0, -v, 1.0],
                            [0, 0, 0, -1.0, -v]]))
    Qs = np.array(Qs)
    lam = np.linalg.eigvals(Qs)
    got, want = lin._two_norms_where_needed(Qs, lam, lin.ZERO_TOL, lin.NEUTRAL_TOL), np.linalg.norm(Qs, 2, axis=(1, 2))
    for norms in (got, want):
        zero = np.abs(lam) < lin.ZERO_TOL * np.maximum(1.0, norms)[:, None]
        masks.append((zero, lin._neutral_mask(None, lam, zero, norms, lin.NEUTRAL_TOL)))
    assert masks[-1][0].any() and masks[-1][1].any()  # the synthetic speeds exercise both thresholds
    assert np.array_equal(masks[-1][0], masks[-2][0]) and np.array_equal(masks[-1][1], masks[-2][1])
    with pytest.raises(np.linalg.LinAlgError):
        lin._eigvals(np.array([[1.0, np.nan], [0.0, 1.0]]))


def test_the_compiled_sign_changes_are_the_python_ones():
    """flutterlab._scan.sign_changes equals linear._sign_changes' Python loop on random real parts with runs of
    structural zeros (longer and shorter than max_gap), neutral samples and exact zeros."""
    import flutterlab.linear as lin

    if lin._sign_changes_c is None:
        pytest.skip("compiled kernels not built")
    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.integers(1, 60))
        re = rng.normal(size=n) * (rng.random(n) < 0.9)  # some exact zeros
        zero = rng.random(n) < rng.uniform(0.0, 0.5)
        neutral = rng.random(n) < rng.uniform(0.0, 0.3) if rng.random() < 0.7 else None
        gap = int(rng.integers(0, 4))
        got = lin._sign_changes(re, zero, gap, neutral)
        saved, lin._sign_changes_c = lin._sign_changes_c, None
        try:
            want = lin._sign_changes(re, zero, gap, neutral)
        finally:
            lin._sign_changes_c = saved
        assert got == want


def test_the_nogil_eigenvalues_are_numpys_to_rounding():
    """flutterlab._scan.eigvals (LAPACK's dgeev with the GIL released, for the threaded scan of large models) against
    numpy's eigvals (dgeev too, another build): the same spectrum to 1e-12 of the largest modulus (rounding; the
    matrices' eigenvalue condition numbers are modest), and None, not garbage, for a non-finite matrix."""
    from flutterlab import linear as lin

    ev = lin._nogil_eigvals()
    if ev is None:
        pytest.skip("flutterlab._scan or LAPACK's pointers are not available")
    rng = np.random.default_rng(4)
    for n in (1, 7, 150):
        Q = rng.standard_normal((n, n))
        got, ref = np.sort_complex(ev(Q)), np.sort_complex(np.linalg.eigvals(Q))
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    Q[3, 4] = np.nan
    assert ev(Q) is None


def test_the_threaded_scan_finds_the_serial_scans_flutter_speeds(monkeypatch):
    """The adaptive scan of a 140-state model (above SCAN_THREADS_MIN_STATE) on two threads and on one: both take
    flutterlab._scan.eigvals at every scan speed, so the flutter and divergence speeds must be the same bits."""
    import importlib.util

    from flutterlab import linear as lin

    ev = lin._nogil_eigvals()
    if ev is None:
        pytest.skip("flutterlab._scan or LAPACK's pointers are not available")
    spec = importlib.util.spec_from_file_location("random_model", Path(__file__).resolve().parents[1] / "bench" /
                                                  "random_model.py")
    rm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rm)
    s = rm.random_second_order(70, seed=1)
    assert s.n_state >= lin.SCAN_THREADS_MIN_STATE
    calls = []

    def counted(Q):
        calls.append(1)
        return ev(Q)

    monkeypatch.setattr(lin, "_NOGIL", counted)
    monkeypatch.setattr(lin, "_cpus", lambda: 2)
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(lin, "SCAN_THREADS", threads)
        calls.clear()
        runs[threads] = linear_analysis(s)
        assert len(calls) == runs[threads].locus.V.size >= 7  # every scan speed through the GIL-free routine
    a, b = runs[1], runs[2]
    assert len(a.flutter) == len(b.flutter) >= 1 and len(a.divergence) == len(b.divergence)
    for x, y in zip(a.flutter + a.divergence, b.flutter + b.divergence):
        assert (y.V, y.omega, y.direction) == (x.V, x.omega, x.direction)
