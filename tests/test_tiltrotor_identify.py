"""Arclength-normalised surrogates, curve-distance likelihood and pseudo data (thesis §6.4-6.5, issue #5).

Resampling is checked on the TR9 whirl branch (truth set 2, second Hopf point 296.2 m/s) continued
twice with different start amplitudes and step limits (as the thesis' runs 1 and 2 of Fig. 6.9):
the raw point counts differ, the 50 resampled points agree.  The surrogate and the likelihood are
checked on a synthetic family of curves on which V is not a function of the amplitude (nor the
amplitude of V), where every value is known exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.continuation import Continuation
from flutterlab.errors import ParameterError, ShapeError
from flutterlab.linear import linear_analysis
from flutterlab.identify.model import CurveLikelihood
from flutterlab.identify.pseudo import arclength_pseudo_data, tr9_pseudo_data
from flutterlab.surrogate.arclength import (
    TIP_DEFLECTION,
    ArclengthSurrogate,
    Ellipse,
    branch_quantity,
    clip_branch,
    resample_branch,
    resample_branches,
)

V_RANGE = (150.0, 350.0)


# --------------------------------------------------------------------------- synthetic curves
def s_curve(theta, n_raw=400, rng=None):
    """Closed-form branch: V and amplitude both fold back; unstable near the ends, stable in the middle.

    theta_1 scales the amplitude, theta_2 the speed (as a flutter-speed shift would).

    ``u`` in [0, 1] is the curve parameter (not the normalised arclength); raw points at random u
    when ``rng`` is given (different raw point counts and spacings per run).
    """
    t1, t2 = theta
    if rng is None:
        u = np.linspace(0.0, 1.0, n_raw)
    else:
        u = np.sort(np.concatenate([[0.0, 1.0], rng.random(n_raw - 2)]))
    amp = t1 * (0.05 + u + 0.25 * np.sin(2 * np.pi * u))
    V = 20.0 * t2 * (1.0 + 0.15 * np.sin(2 * np.pi * u))
    mu = np.exp(0.3 * np.cos(2 * np.pi * u) - 0.1)
    return V, amp, mu


def s_predictor(theta):
    """Exact 'surrogate' of the synthetic family: curves on a fine arclength grid, zero std."""
    theta = np.atleast_2d(theta)
    rows = [resample_branch(s_curve(t, 4001), 400, V_scale=4.0, amp_scale=0.5, kind="linear") for t in theta]
    V = np.array([r.V for r in rows])
    amp = np.array([r.amp for r in rows])
    mu = np.array([r.mu_max for r in rows])
    return {"s": rows[0].s, "V": V, "amp": amp, "mu_max": mu, "p_stable": (mu < 1).astype(float)}


# --------------------------------------------------------------------------- TR9 branches
def _whirl(system):
    return linear_analysis(system, 150.0, 450.0).onsets[1]


@pytest.fixture(scope="module")
def tr9():
    return get_model("tr9", Kb2=-20.04, Kb3=379.0)


@pytest.fixture(scope="module")
def two_runs(tr9):
    """The same whirl branch, run 1 and run 2 with different start amplitudes and step limits (H = 5, Koopman)."""
    hopf = _whirl(tr9)
    a = Continuation(tr9, 5, "koopman", hopf=hopf, v_min=150.0, v_max=350.0, amplitude_max=1.0).run()
    b = Continuation(tr9, 5, "koopman", hopf=hopf, v_min=150.0, v_max=350.0, amplitude_max=1.0,
                     start_amplitude=4e-3, max_step=0.03).run()
    return a, b


def test_resampled_runs_line_up(two_runs):
    a, b = two_runs
    assert a.status == b.status == "v_max reached"
    assert len(a) != len(b)  # 101 and 164 raw points
    assert not np.isclose(a.s[-1], b.s[-1], rtol=1e-4)  # raw arclengths differ
    ra, rb = (resample_branch(x, 50, "beta_1C", V_scale=100.0, amp_scale=0.1, v_range=V_RANGE) for x in (a, b))
    assert len(ra) == len(rb) == 50 and (ra.n_raw, rb.n_raw) == (len(a), len(b))
    np.testing.assert_array_equal(ra.s, np.linspace(0, 1, 50))
    assert ra.V[0] == pytest.approx(a.V[0]) and ra.V[-1] == pytest.approx(350.0)
    for name, tol in (("V", 2e-3), ("amp", 2e-3), ("mu_max", 3e-2)):
        x, y = getattr(ra, name), getattr(rb, name)
        assert np.max(np.abs(x - y)) < tol * np.ptp(x), name
    # the stable stretch lines up: same stability at all but the grid points next to a stability change
    assert np.count_nonzero(ra.stable != rb.stable) <= 2
    # without cutting at v_max the overshoot of the last step shifts every s (what clip_branch removes)
    ua, ub = (resample_branch(x, 50, "beta_1C", V_scale=100.0, amp_scale=0.1) for x in (a, b))
    assert np.max(np.abs(ua.V - ub.V)) > 2 * np.max(np.abs(ra.V - rb.V))


def test_resample_branches_share_one_metric(two_runs):
    V, A, M, (sv, sa) = resample_branches(two_runs, 30, "beta_1C", v_range=V_RANGE)
    assert V.shape == A.shape == M.shape == (2, 30)
    assert sv == pytest.approx(np.median([np.ptp(clip_branch(b.V, b.V, b.V, V_RANGE)[0]) for b in two_runs]))
    assert sa > 0
    with pytest.raises(ParameterError, match="quantity"):
        resample_branch(two_runs[0], 50)
    with pytest.raises(ParameterError, match="unknown quantity"):
        resample_branch(two_runs[0], 50, "beta_9")


def test_clip_branch_cuts_at_the_limit():
    V = np.array([300.0, 320.0, 340.0, 360.0, 380.0])
    amp = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    Vc, ac, mc = clip_branch(V, amp, amp, v_range=(150.0, 350.0))
    np.testing.assert_allclose(Vc, [300, 320, 340, 350])
    np.testing.assert_allclose(ac, [0.1, 0.2, 0.3, 0.35])
    Vc, ac, _ = clip_branch(V, amp, amp, amp_max=0.25)
    np.testing.assert_allclose(Vc, [300, 320, 330]) and np.testing.assert_allclose(ac, [0.1, 0.2, 0.25])
    Vc, _, _ = clip_branch(V, amp, amp)
    assert Vc.size == 5


def test_tip_deflection_is_semispan_times_q1(tr9, two_runs):
    a = two_runs[0]
    w = branch_quantity(a, TIP_DEFLECTION)
    np.testing.assert_allclose(w, 5.092 * a.measure("amp", "q1"), rtol=1e-14)
    np.testing.assert_allclose(branch_quantity(a, TIP_DEFLECTION, system=tr9), w)
    assert 0.05 < np.max(w) < 1.0  # m: the whirl LCO bends the wing tip by decimetres


# --------------------------------------------------------------------------- likelihood
def test_curve_likelihood_is_the_normalised_distance():
    """On a straight segment the term is -d^2/2 - log(2 pi sV sA) with d the perpendicular distance."""
    s = np.linspace(0, 1, 11)
    pred = {"s": s, "V": (10 + 10 * s)[None], "amp": (0.1 + 0.1 * s)[None]}
    sV, sA = 0.5, 0.005
    # point displaced perpendicularly (in noise units) by d from the mid point of the line
    d = 1.7
    n = np.array([-0.1 / sA, 10 / sV])
    n /= np.linalg.norm(n)  # unit normal of the line in noise units (dV/sV, dA/sA)
    V0, A0 = 15.0 + d * n[0] * sV, 0.15 + d * n[1] * sA
    L = CurveLikelihood(lambda th: pred, [V0], [A0], sigma_V=sV, sigma_amp=sA, n_fine=None)
    const = -np.log(2 * np.pi * sV * sA)
    assert L.terms(np.zeros((1, 1)))[0, 0] == pytest.approx(const - 0.5 * d * d, rel=1e-12)
    # beyond the end of the curve the distance is to the end point
    L2 = CurveLikelihood(lambda th: pred, [22.0], [0.2], sigma_V=sV, sigma_amp=sA, n_fine=None)
    assert L2(np.zeros((1, 1)))[0] == pytest.approx(const - 0.5 * (2.0 / sV) ** 2, rel=1e-12)


def test_curve_likelihood_where_v_is_no_function_of_amplitude():
    theta = np.array([[1.0, 1.0]])
    V, A, mu = s_curve(theta[0], 4001)
    # two LCOs at 21 m/s and two at 19 m/s, on the four monotone parts of V(u)
    j = [np.argmin(np.abs(V[a:b] - Vt)) + a
         for (a, b), Vt in zip(((0, 1000), (1000, 2000), (2000, 3000), (3000, 4001)), (21.0, 21.0, 19.0, 19.0))]
    assert abs(V[j[0]] - V[j[1]]) < 0.01 and abs(V[j[2]] - V[j[3]]) < 0.01
    assert abs(A[j[0]] - A[j[1]]) > 0.2 and abs(A[j[2]] - A[j[3]]) > 0.2
    obs_V, obs_A, stable = V[j], A[j], mu[j] < 1
    assert stable.tolist() == [False, True, True, False]
    L = CurveLikelihood(s_predictor, obs_V, obs_A, stable, label_error=0.01)
    terms = L.terms(theta)[0]
    const = -np.log(2 * np.pi * L.sigma_V * L.sigma_amp) + np.log(0.99)
    np.testing.assert_allclose(terms, const, atol=2e-3)  # every observation sits on the curve
    near = L.nearest(theta[0])
    assert np.all(near["distance"] < 0.05) and np.all(np.diff(near["s"]) > 0.1)
    # a wrong stability label costs log((1 - eps) / eps) when no matching part is close
    Lw = CurveLikelihood(s_predictor, obs_V[1:2], obs_A[1:2], ~stable[1:2], label_error=0.01)
    assert Lw.terms(theta)[0, 0] < terms[1] - 3.0
    # ignoring stability the label does not matter
    Ln = CurveLikelihood(s_predictor, obs_V[1:2], obs_A[1:2], None)
    assert Ln.terms(theta)[0, 0] == pytest.approx(terms[1] - np.log(0.99), abs=2e-3)


def test_curve_likelihood_identifies_the_parameters():
    """Noisy observations (5 %) of the synthetic family: the maximum over a grid is near the truth.

    (40 points, so that a fixed tolerance holds for any seed; the thesis' 6 points leave ~5 % spread.)"""
    rng = np.random.default_rng(3)
    truth = np.array([1.05, 1.1])
    pd = arclength_pseudo_data(s_curve(truth, 4001), k=40, noise=0.05, rng=rng, quantity="amp")
    L = CurveLikelihood(s_predictor, pd.V, pd.amplitude, pd.stable)
    g1, g2 = np.meshgrid(np.linspace(0.85, 1.25, 21), np.linspace(0.9, 1.3, 21))
    grid = np.c_[g1.ravel(), g2.ravel()]
    ll = L(grid)
    best = grid[np.argmax(ll)]
    assert abs(best[0] - truth[0]) < 0.041 and abs(best[1] - truth[1]) < 0.021
    assert L(truth[None])[0] > np.percentile(ll, 90)
    # mixture form: also finite and peaked near the truth
    Lm = CurveLikelihood(s_predictor, pd.V, pd.amplitude, pd.stable, method="mixture")
    llm = Lm(grid)
    assert np.all(np.isfinite(llm)) and np.all(np.abs(grid[np.argmax(llm)] - truth) < [0.061, 0.041])


def test_curve_likelihood_errors():
    pred = {"s": np.linspace(0, 1, 5), "V": np.ones((1, 5)), "amp": np.ones((1, 5))}
    with pytest.raises(ShapeError):
        CurveLikelihood(lambda t: pred, [1.0, 2.0], [1.0])
    with pytest.raises(ParameterError, match="method"):
        CurveLikelihood(lambda t: pred, [1.0], [1.0], method="closest")
    with pytest.raises(ParameterError, match="sigma_V"):
        CurveLikelihood(lambda t: pred, [1.0], [1.0], sigma_V=-1.0)
    nan_pred = {"s": np.linspace(0, 1, 5), "V": np.full((1, 5), np.nan), "amp": np.ones((1, 5))}
    assert CurveLikelihood(lambda t: nan_pred, [1.0], [1.0])(np.zeros((1, 1)))[0] == -np.inf


# --------------------------------------------------------------------------- surrogate
@pytest.fixture(scope="module")
def s_surrogate():
    rng = np.random.default_rng(0)
    g1, g2 = np.meshgrid(np.linspace(0.8, 1.2, 5), np.linspace(0.8, 1.2, 5))
    theta = np.c_[g1.ravel(), g2.ravel()]
    branches = [s_curve(t, int(rng.integers(40, 200)), rng) for t in theta]  # 40-200 raw points each
    return ArclengthSurrogate(50, V_scale=4.0, amp_scale=0.5).fit(theta, branches)


def test_arclength_surrogate_predicts_unseen_curves(s_surrogate):
    sur = s_surrogate
    assert sur.V_scale_ == 4.0 and len(set(sur.n_raw_)) > 10
    t = np.array([1.05, 1.1])
    pr = sur.predict(t)
    ex = resample_branch(s_curve(t, 4001), 50, V_scale=4.0, amp_scale=0.5)
    assert pr.V.shape == (1, 50)
    assert np.max(np.abs(pr.V[0] - ex.V)) < 0.05 * 3.3  # 5 % of the V half-range
    assert np.max(np.abs(pr.amp[0] - ex.amp)) < 0.01
    assert np.max(np.abs(np.log(pr.mu_max[0] / ex.mu_max))) < 0.02
    # probability of stability: 0 near the ends (mu > 1), 1 in the middle (mu < 1)
    far = np.abs(np.log(ex.mu_max)) > 0.05
    np.testing.assert_array_equal(pr.p_stable[0][far] > 0.5, ex.mu_max[far] < 1)
    # the predictive std is small inside the training box and grows outside it
    assert pr.V_std.max() < 0.01 * np.ptp(ex.V) and pr.amp_std.max() < 0.01 * np.ptp(ex.amp)
    p_out = sur.predict(np.array([1.6, 1.6]))
    assert p_out.amp_std.max() > 3 * pr.amp_std.max()


def test_prediction_ellipses(s_surrogate):
    sur = s_surrogate
    t = np.array([1.05, 1.1])
    el = sur.predict_point(t, [0.0, 0.37, 0.5, 1.0])
    assert [e.s for e in el] == [0.0, 0.37, 0.5, 1.0] and all(isinstance(e, Ellipse) for e in el)
    pr = sur.predict(t)
    assert el[2].V == pytest.approx(np.interp(0.5, pr.s, pr.V[0]), abs=0.05)
    assert el[0].p_stable < 0.05 and el[2].p_stable > 0.95
    e = el[1]
    x, y = e.polygon(k=2.0, n=32)
    assert x.shape == (33,) and np.max(x) == pytest.approx(e.V + 2 * e.V_std)
    assert e.contains(e.V + 0.5 * e.V_std, e.amp) and not e.contains(e.V + 1.5 * e.V_std, e.amp)
    env = sur.envelope(np.array([[1.0, 1.0], [1.1, 1.1]]))
    assert len(env) == 50
    p0, p1 = sur.predict(np.array([1.0, 1.0])), sur.predict(np.array([1.1, 1.1]))
    j = 20
    lo = min(p0.V[0, j] - p0.V_std[0, j], p1.V[0, j] - p1.V_std[0, j])
    hi = max(p0.V[0, j] + p0.V_std[0, j], p1.V[0, j] + p1.V_std[0, j])
    assert env[j].V - env[j].V_std == pytest.approx(lo) and env[j].V + env[j].V_std == pytest.approx(hi)
    assert env[j].p_stable == pytest.approx(0.5 * (p0.p_stable[0, j] + p1.p_stable[0, j]))
    with pytest.raises(ParameterError):
        sur.predict_point(t, [1.5])


def test_surrogate_likelihood_peaks_near_the_truth(s_surrogate):
    rng = np.random.default_rng(7)
    truth = np.array([0.95, 0.9])
    pd = arclength_pseudo_data(s_curve(truth, 4001), k=40, noise=0.05, rng=rng, quantity="amp")
    L = CurveLikelihood(s_surrogate.curve_predictor(), pd.V, pd.amplitude, pd.stable)
    g1, g2 = np.meshgrid(np.linspace(0.8, 1.2, 21), np.linspace(0.8, 1.2, 21))
    grid = np.c_[g1.ravel(), g2.ravel()]
    best = grid[np.argmax(L(grid))]
    assert abs(best[0] - truth[0]) < 0.041 and abs(best[1] - truth[1]) < 0.021


def test_surrogate_errors():
    sur = ArclengthSurrogate(10)
    with pytest.raises(ParameterError, match="not fitted"):
        sur.predict([1.0, 2.0])
    with pytest.raises(ShapeError):
        sur.fit(np.zeros((3, 2)), [s_curve((1.0, 1.0))] * 2)
    with pytest.raises(ParameterError):
        ArclengthSurrogate(2)


# --------------------------------------------------------------------------- pseudo data
def test_pseudo_data_generator_is_seeded_and_stratified():
    br = s_curve((1.0, 1.0), 4001)
    a = arclength_pseudo_data(br, k=6, noise=0.05, rng=11, quantity="amp")
    b = arclength_pseudo_data(br, k=6, noise=0.05, rng=np.random.default_rng(11), quantity="amp")
    c = arclength_pseudo_data(br, k=6, noise=0.05, rng=12, quantity="amp")
    np.testing.assert_array_equal(a.V, b.V) and np.testing.assert_array_equal(a.amplitude, b.amplitude)
    assert not np.array_equal(a.V, c.V)
    assert len(a) == 6 and a.dof == "amp"
    # one point per stratum of [0.05, 0.95]
    edges = np.linspace(0.05, 0.95, 7)
    assert np.all((a.s >= edges[:-1]) & (a.s <= edges[1:]))
    # noise-free points lie on the curve, labels from mu_max
    z = arclength_pseudo_data(br, k=6, noise=0.0, rng=11, quantity="amp")
    np.testing.assert_array_equal(z.s, a.s)
    np.testing.assert_array_equal(z.V, z.V_true)
    rb = resample_branch(br, 2001, kind="linear")
    np.testing.assert_allclose(z.amplitude, np.interp(z.s, rb.s, rb.amp))
    np.testing.assert_array_equal(z.stable, np.interp(z.s, rb.s, rb.mu_max) < 1)
    assert z.stable.any() and (~z.stable).any()
    # 5 % relative Gaussian noise on V and on the amplitude, independently
    big = arclength_pseudo_data(br, k=4000, noise=0.05, rng=1, quantity="amp")
    eV = big.V / big.V_true - 1
    eA = big.amplitude / big.amplitude_true - 1
    assert np.std(eV) == pytest.approx(0.05, rel=0.05) and np.std(eA) == pytest.approx(0.05, rel=0.05)
    assert abs(np.mean(eV)) < 0.004 and abs(np.corrcoef(eV, eA)[0, 1]) < 0.06
    f = a.observation_fields()
    assert set(f) == {"V", "amplitude", "stable", "frequency_hz", "dof", "source", "meta"}
    with pytest.raises(ParameterError):
        arclength_pseudo_data(br, k=0)
    with pytest.raises(ParameterError, match="stability"):
        arclength_pseudo_data((br[0], br[1], np.full(br[0].size, np.nan)), k=3, quantity="amp")


def test_pseudo_data_on_a_tr9_branch(tr9, two_runs):
    br = two_runs[0]
    d1 = arclength_pseudo_data(br, k=6, rng=5, quantity="beta_1C")
    d2 = arclength_pseudo_data(br, k=6, rng=5, quantity=TIP_DEFLECTION, system=tr9)
    assert d1.meta["truth"] == {"Kb2": -20.04, "Kb3": 379.0}
    assert np.all((d1.V_true >= 150.0) & (d1.V_true <= 353.0))
    assert np.all(np.isfinite(d1.frequency_hz)) and np.all(np.abs(d1.frequency_hz * 2 * np.pi / 48 - 0.51) < 0.03)
    # same seed -> same arclengths on the same branch; the tip deflection is y_Tw q1 there
    np.testing.assert_array_equal(d1.s, d2.s)
    rb = resample_branch(br, 2001, "q1", kind="linear")
    np.testing.assert_allclose(d2.amplitude_true, 5.092 * np.interp(d2.s, rb.s, rb.amp), rtol=1e-3)
    assert d1.stable.any() and (~d1.stable).any()


def test_tr9_pseudo_datasets():
    """Thesis Table 6.2: dataset 1 -> (-31.32, 590.6) on beta_1C; dataset 2 -> (-20.04, 379.0) on the tip deflection."""
    d1, br1 = tr9_pseudo_data(1, rng=0, harmonics=5, stability="koopman", return_branch=True)
    assert d1.dof == "beta_1C" and d1.meta["truth"] == {"Kb2": -31.32, "Kb3": 590.6}
    assert br1.folds[0]["V"] < 180.0  # set 1's whirl branch folds at 172.9 m/s
    assert len(d1) == 6 and d1.stable.any()
    d1b = tr9_pseudo_data(1, rng=0, harmonics=5, stability="koopman")
    np.testing.assert_array_equal(d1.V, d1b.V)
    with pytest.raises(ParameterError):
        tr9_pseudo_data(3)
