"""Identification with arclength-normalised surrogates (issue #5, "Identification of complex branches").

The mechanics run on the rig (a monotone branch, cheap); a TR9 smoke test (second flutter onset,
folded subcritical branch) is marked slow.
"""

from __future__ import annotations

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.errors import ParameterError
from flutterlab.execution import LocalExecutor
from flutterlab.identify import Identification, IdentificationResult, Observations
from flutterlab.identify.cli import parse_settings
from flutterlab.identify.model import ArclengthLCOSurrogate
from flutterlab.identify.pbox import ARCLENGTH_BAND_KEYS
from flutterlab.identify.pseudo import pseudo_data
from flutterlab.identify.select import prediction_quality
from flutterlab.identify.sensitivity import sigma_sensitivity
from flutterlab.identify.runs import RunSpec, arclength_branch_features, is_monotone

PRIOR = {"Ka2": (300.0, 1200.0), "Ka3": (1000.0, 9000.0)}
TINY = dict(n_increment=6, n_validation=4, max_train=12, min_train=6, n_samples=200, n_band_samples=100,
            n_arclength=16)


@pytest.fixture(scope="module")
def rig_obs():
    return pseudo_data(get_model("rig-cfg1-lee"), k=6, noise=0.02, rng=1, dof="h", harmonics=5)


def test_arclength_identification_runs_end_to_end(rig_obs, tmp_path):
    ex = LocalExecutor(max_workers=2)
    try:
        ident = Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs, method="sdb", sigma=0.5, seed=2,
                               executor=ex, store=tmp_path / "runs.sqlite", features="arclength", **TINY)
        res = ident.run()
    finally:
        ex.close()
    assert res.status in ("completed", "not converged")  # a tiny budget may not converge (issue #14)
    rec = res.last
    assert rec.settings["features"] == "arclength"
    assert isinstance(rec.surrogate, ArclengthLCOSurrogate)
    assert rec.posterior is not None and np.all(np.isfinite(rec.mean)) and np.all(rec.std > 0)
    assert np.all(rec.mean >= rec.prior_lower) and np.all(rec.mean <= rec.prior_upper)
    assert np.isfinite(rec.surrogate_std) and rec.surrogate_std > 0
    assert set(rec.bands) == set(ARCLENGTH_BAND_KEYS)
    b = rec.bands
    assert b["s"].shape == (16,) and b["s"][0] == 0.0 and b["s"][-1] == 1.0
    assert np.all(b["V_polymorphic_lo"] <= b["V_aleatory_lo"] + 1e-9)
    assert np.all(b["amp_polymorphic_hi"] >= b["amp_aleatory_hi"] - 1e-9)
    assert np.all((b["stability_probability"] >= 0) & (b["stability_probability"] <= 1))
    assert rec.in_band.shape == (len(rig_obs),)
    q = prediction_quality(rec, rig_obs, n_draws=50)
    assert q["mean"].shape == (len(rig_obs),) and np.all(np.isfinite(q["mean"]))
    assert np.all(np.abs(q["mean"] / rig_obs.V - 1) < 0.2)
    # width sensitivity on the curve-distance likelihood: at the identification's own width it
    # reproduces its posterior (same likelihood, another sampler seed), wider widths widen it
    np.testing.assert_allclose(rec.settings["sigma_amp_per_sigma"], 0.05 * rig_obs.amplitude / 0.5)
    sens = sigma_sensitivity(rec, [0.5, 2.0], n_samples=200, seed=1)
    # (the sampler's posterior: rec.mean is the widened one when the tiny budget did not converge)
    assert np.all(np.abs(sens.mean[0] - rec.posterior.mean()) < 0.5 * rec.posterior.std())
    assert np.all(sens.width_fraction()[1] > sens.width_fraction()[0])
    with pytest.raises(ParameterError, match="amp_per_sigma"):
        sigma_sensitivity(rec, [0.5], amp_per_sigma=-1.0)
    # the files are written and read back
    out = res.save(tmp_path / "out", full=True)
    head = (out / "bands.csv").read_text().splitlines()[0].split(",")
    assert head == list(ARCLENGTH_BAND_KEYS)
    back = IdentificationResult.load(out)
    np.testing.assert_allclose(back.last.bands["V_mean"], b["V_mean"])


def test_settings_reach_the_run_spec_and_the_cli(rig_obs):
    st = parse_settings(["features=arclength", "hopf_index=1", "v_min=5", "n_arclength=30", "sigma_amp=0.001"])
    assert st == {"features": "arclength", "hopf_index": 1, "v_min": 5, "n_arclength": 30, "sigma_amp": 0.001}
    base = Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs, v_max=25.0)
    other = Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs, v_max=25.0, hopf_index=1)
    item0, item1 = base.spec.item([500.0, 3000.0]), other.spec.item([500.0, 3000.0])
    assert "hopf_index" not in item0["options"] and item1["options"]["hopf_index"] == 1
    assert base.spec.key(item0) != other.spec.key(item1)
    auto = Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs, v_max=25.0, features="auto")
    assert auto.features is None  # decided on the first batch of runs
    with pytest.raises(ParameterError, match="features"):
        Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs, features="arc")
    with pytest.raises(ParameterError, match="hopf_index"):
        Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), PRIOR, rig_obs, hopf_index=-1)


def test_monotone_check_and_arclength_features():
    u = np.linspace(0, 1, 200)
    mono = {"V": 15 - 2 * u, "amp": 0.03 * u, "mu_max": np.full(200, 0.9)}
    folded = {"V": 15 + np.sin(3 * u), "amp": 0.03 * (u + 0.3 * np.sin(2 * np.pi * u)), "mu_max": np.full(200, 0.9)}
    assert is_monotone(mono) and not is_monotone(folded) and is_monotone(None)
    V, A, M = arclength_branch_features(folded, 20, 1.0, 0.03)
    assert V.shape == A.shape == M.shape == (20,)
    assert V[0] == pytest.approx(15.0) and A[-1] == pytest.approx(folded["amp"][-1])
    assert np.all(np.isnan(arclength_branch_features(None, 20, 1.0, 0.03)[0]))


@pytest.mark.slow
def test_tr9_arclength_smoke(tmp_path):
    """TR9 dataset-1-like observations on the second onset's branch, H = 5, a handful of runs."""
    from flutterlab.continuation import Continuation
    from flutterlab.linear import linear_analysis
    from flutterlab.identify.pseudo import arclength_pseudo_data

    m = get_model("tr9", Kb2=-31.32, Kb3=590.6)
    hopf = linear_analysis(m, 150, 450).onsets[1]
    br = Continuation(m, 5, "hill", hopf=hopf, v_min=150.0, v_max=350.0, amplitude_max=1.0, max_step=0.1,
                      max_points=150, locate_folds=False, locate_stability_changes=False).run()
    pd = arclength_pseudo_data(br, k=6, noise=0.05, rng=1, quantity="beta_1C", system=m)
    obs = Observations(**pd.observation_fields())
    ex = LocalExecutor(max_workers=2)
    try:
        ident = Identification("tr9", "beta_1C", ("Kb2", "Kb3"), {"Kb2": (-40.0, -20.0), "Kb3": (400.0, 800.0)}, obs,
                               method="sdb", sigma=5.0, seed=1, harmonics=5, executor=ex, features="auto",
                               hopf_index=1, v_min=150.0, v_max=350.0, n_increment=4, n_validation=3, max_train=8,
                               min_train=4, n_samples=200, n_band_samples=50, n_arclength=20)
        assert ident.features == "arclength"
        res = ident.run()
    finally:
        ex.close()
    assert res.status in ("completed", "not converged")  # a tiny budget may not converge (issue #14)
    rec = res.last
    assert rec.settings["features"] == "arclength" and np.all(np.isfinite(rec.mean))
    assert set(rec.bands) == set(ARCLENGTH_BAND_KEYS)


def test_tip_deflection_is_an_observable_of_models_with_wing_bending():
    with pytest.raises(ParameterError, match="q1"):
        RunSpec("rig-cfg1-lee", ("Ka2",), "tip_deflection")
    spec = RunSpec("tr9", ("Kb2", "Kb3"), "tip_deflection")  # TR9 dataset 2 observes y_Tw * q1
    assert spec.item([-20.04, 379.0])["dof"] == "tip_deflection"


@pytest.mark.parametrize("method", ["nearest", "mixture"])
@pytest.mark.parametrize("labelled", [False, True])
@pytest.mark.parametrize("predictive_std", [True, False])
def test_curve_likelihood_in_batches_equals_row_by_row(method, labelled, predictive_std):
    """The batched curve likelihood (issue #13: 77 s of a 90 s TR9 PIDB run was this likelihood, one row at a
    time) gives the numbers of one row at a time bit for bit, non-finite curves (-inf) included, across batch
    edges.  (That the arithmetic itself is unchanged is checked by tests/test_identify_reference.py, whose
    arclength and tr9_auto records were made with the row-by-row code.)"""
    from flutterlab.identify.model import CurveLikelihood

    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, 37)

    def predictor(theta):
        V = 100 + 50 * s[None, :] * theta[:, :1] + 5 * np.sin(6 * s[None, :] + theta[:, 1:2])
        A = 0.1 * np.sqrt(s)[None, :] * (1 + theta[:, :1])
        V[theta[:, 0] < 0.15, 3] = np.nan  # a curve the surrogate cannot give
        P = 1 / (1 + np.exp(-10 * (s[None, :] - theta[:, 1:2])))
        return {"s": s, "V": V, "amp": A, "V_std": 0.5 + 0 * V, "amp_std": 0.01 + 0 * A, "p_stable": P}

    stable = np.array([1, 0, 1, 1, 0, 0], bool) if labelled else None
    L = CurveLikelihood(predictor, rng.uniform(100, 160, 6), rng.uniform(0, 0.15, 6), stable, sigma_V=3.0,
                        sigma_amp=0.01, method=method, n_fine=None, include_predictive_std=predictive_std)
    theta = rng.random((CurveLikelihood.BATCH * 2 + 17, 2))
    batched = L.terms(theta)
    rows = np.array([L.terms(theta[r:r + 1])[0] for r in range(theta.shape[0])])
    assert np.array_equal(batched, rows)
    bad = theta[:, 0] < 0.15
    assert bad.any() and (~bad).any()
    assert np.isneginf(batched[bad]).all() and np.isfinite(batched[~bad]).all()


@pytest.mark.parametrize("labelled", [False, True])
@pytest.mark.parametrize("predictive_std", [True, False])
@pytest.mark.parametrize("shared_sigma", [True, False])
def test_pruned_nearest_likelihood_equals_every_candidate(labelled, predictive_std, shared_sigma):
    """The nearest-candidate term with the segment bound (issue #13: only the feet that can beat the best curve
    point are computed) is the maximum over every candidate of ``_candidates`` bit for bit: curves that loop
    and fold back, observations near and far from them, narrow and wide noise, surrogate stds up to ten times
    the noise, label error 0 (impossible labels give -inf) and 0.05, curves with repeated points; the block bound
    (whole blocks of 8 points and their segments skipped, the last block padded) and the segment bound alone."""
    from flutterlab.identify.model import CurveLikelihood

    rng = np.random.default_rng(7)
    n_obs = 7
    for trial, g in enumerate((60, 60, 203, 200, 13, 60, 61, 200)):  # blocks of 8 points, padded; 13: no blocks
        s = np.linspace(0.0, 1.0, g)
        r = 50
        k = rng.uniform(1, 12, (r, 1))
        V = 200 + 60 * np.sin(k * s[None, :]) + 20 * s[None, :] * rng.normal(size=(r, 1))
        A = 0.3 * s[None, :] + 0.05 * np.cos(3 * k * s[None, :])
        V[:, 10] = V[:, 11]  # a zero-length segment
        A[:, 10] = A[:, 11]
        sV = np.abs(rng.normal(0, 10 * (trial % 3), (r, g)))
        sA = np.abs(rng.normal(0, 0.02 * (trial % 2), (r, g)))
        P = 1 / (1 + np.exp(-rng.normal(0, 20, (r, 1)) * (s[None, :] - rng.random((r, 1)))))
        if trial in (5, 7):
            P[:, :5] = 1.0  # with label error 0 an unstable label cannot sit there
        obs_V = rng.uniform(120, 290, n_obs)
        obs_A = rng.uniform(-0.05, 0.4, n_obs)
        stable = rng.random(n_obs) < 0.5 if labelled else None
        sig_V = 3.0 if shared_sigma else rng.uniform(1.0, 20.0, n_obs)
        sig_A = 0.01 if shared_sigma else rng.uniform(0.002, 0.05, n_obs)
        L = CurveLikelihood(lambda th: None, obs_V, obs_A, stable, sigma_V=sig_V, sigma_amp=sig_A,
                            label_error=0.0 if trial in (5, 7) else 0.05, n_fine=None, include_predictive_std=predictive_std)
        full = np.max(L._candidates(s, V, A, sV, sA, P), axis=2)
        pruned = L._nearest_terms(V, A, sV, sA, P)
        assert np.array_equal(full, pruned), (trial, np.max(np.abs(full - pruned)))
        assert np.array_equal(full, L._nearest_terms_all(V, A, sV, sA, P)), trial


def test_row_interpolation_is_numpys_interp_bit_for_bit():
    """``interp_rows`` (the refinement of predicted curves to n_fine points, issue #13) gives ``np.interp`` row by
    row exactly: grids uniform and random, points outside the grid, one-point grids, NaN and infinite values."""
    from flutterlab.surrogate.arclength import interp_rows

    rng = np.random.default_rng(0)
    for trial in range(200):
        n = int(rng.integers(1, 60))
        xp = np.sort(rng.random(n)) if trial % 3 else np.linspace(0, 1, n)
        x = np.linspace(-0.1, 1.1, int(rng.integers(1, 300))) if trial % 2 else np.linspace(0, 1, 200)
        fp = rng.normal(size=(7, n)) * 10 ** rng.uniform(-5, 5)
        if trial % 5 == 0:
            fp[1, rng.integers(n)] = np.nan
        if trial % 7 == 0:
            fp[2, :] = np.inf
        ref = np.array([np.interp(x, xp, r) for r in fp])
        assert np.array_equal(ref, interp_rows(x, xp, fp), equal_nan=True), trial


def test_refinement_by_products_equals_the_spline_and_interp():
    """The refinement of predicted curves (issue #13) as two fixed linear maps: the not-a-knot cubic spline and
    np.interp row by row, to rounding (1e-13 of the curves' scale), on uniform and non-uniform grids; non-finite
    curves still go through np.interp's rule."""
    from scipy.interpolate import CubicSpline

    from flutterlab.surrogate.arclength import ArclengthPrediction

    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 1.0, 200)
    for s in (np.linspace(0.0, 1.0, 50), np.r_[0.0, np.sort(rng.random(30)), 1.0]):
        q, g = 40, s.size
        V = 200 + 50 * np.sin(3 * s[None, :] * rng.uniform(0.5, 2, (q, 1)))
        A = 0.3 * s[None, :] ** 2 + 0.01 * rng.random((q, g))
        mu = np.exp(rng.normal(0, 0.1, (q, g)))
        sd = np.abs(rng.normal(0, 1, (q, g)))
        P = rng.random((q, g))
        pr = ArclengthPrediction(s, V, A, mu, sd, 0.01 * sd, 0.1 * sd, P).refine(200)
        cs = CubicSpline(s, V, axis=1, bc_type="not-a-knot")(t)
        np.testing.assert_allclose(pr.V, cs, rtol=0, atol=1e-13 * np.abs(V).max())
        np.testing.assert_allclose(pr.amp, CubicSpline(s, A, axis=1, bc_type="not-a-knot")(t), rtol=0, atol=1e-13)
        np.testing.assert_allclose(pr.V_std, [np.interp(t, s, r) for r in sd], rtol=0, atol=1e-13)
        np.testing.assert_allclose(pr.p_stable, np.clip([np.interp(t, s, r) for r in P], 0, 1), rtol=0, atol=1e-13)
        V[3, 5] = np.nan  # a curve the surrogate cannot give: linear interpolation, NaN kept where numpy puts it
        bad = ArclengthPrediction(s, V, A, mu, sd, 0.01 * sd, 0.1 * sd, P).refine(200)
        assert np.array_equal(bad.V, np.array([np.interp(t, s, r) for r in V]), equal_nan=True)
