"""Tests of flutterlab.inference: priors, Posterior, metrics and the MCMC / TMCMC / SMC samplers.

Accuracy tests run each sampler with fixed seeds on the 2-D problems of
:mod:`flutterlab.inference.benchmarks`, whose evidence and posterior moments are known exactly
(analytic, normal CDF over the box, or dense quadrature).  Tolerances and their reasons:

* TMCMC log-evidence: bias (mean error over 10 seeds) and spread (sample sd over the seeds) each
  below 0.03 nats with at most 30 000 likelihood rows per run -- the project's bar.  Measured
  (bench/bench_inference.py, 20 seeds): |bias| <= 0.002, sd <= 0.01, so with 10 seeds the bar has
  a margin of > 3x even allowing for the ~25 % sampling error of a 10-seed sd.
* TMCMC posterior means: the seed-averaged error below 0.05 true posterior sd (bar); measured
  <= 0.011.  Per-seed errors are below 0.15 sd (Monte Carlo error of ~5000 weighted draws).
* SMC (tempering estimator, 1000 particles, one MH move per stage, 10-20k rows): measured spread
  0.11-0.19 nats and |bias| <= 0.08 nats; tested at |bias| < 0.15 (about 2.5 standard errors of a
  10-seed mean at the worst spread) and spread < 0.3.  Posterior means averaged over 10 seeds within
  0.1 sd (measured <= 0.03; per-seed RMS ~0.1, so the 10-seed mean has s.e. ~0.03).
* MCMC (unimodal problems only: random-walk chains do not cross between separated modes):
  seed-averaged means within 0.1 sd, per-seed within 0.25 sd (ESS ~ 1000), sd within 5 %.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm

from flutterlab.errors import ParameterError, ShapeError
from flutterlab.inference import (Gaussian, GaussianLikelihood, Posterior, SamplePrior, Uniform, mcmc, metrics,
                                  smc, tmcmc, vectorize)
from flutterlab.inference import benchmarks as B

PROBLEMS = ["linear_regression", "box_gaussian", "bimodal", "banana"]
SEEDS = range(10)


def _gauss2(mu, sd):
    mu = np.asarray(mu, float)

    def ll(t):
        return -0.5 * np.sum(((t - mu) / sd) ** 2, axis=1)
    return ll


# --------------------------------------------------------------------------- priors
def test_uniform_basic():
    p = Uniform([0, -1], [2, 3], names=["a", "b"])
    assert p.dim == 2 and p.names == ("a", "b")
    x = p.sample(1000, np.random.default_rng(0))
    assert x.shape == (1000, 2)
    assert np.all(p.contains(x))
    lp = p.logpdf(np.array([[1.0, 0.0], [3.0, 0.0], [2.0, 3.0]]))
    assert lp[0] == pytest.approx(-math.log(8.0)) and lp[1] == -np.inf and np.isfinite(lp[2])
    assert p.logpdf([1.0, 1.0]).shape == (1,)
    np.testing.assert_allclose(p.mean(), [1.0, 1.0])
    np.testing.assert_allclose(np.diag(p.cov()), [4 / 12, 16 / 12])


@pytest.mark.parametrize("lo, hi, err, word", [
    ([0, 1], [1, 1], ParameterError, "lower < upper"),
    ([2, 0], [1, 1], ParameterError, "lower < upper"),
    ([0, np.nan], [1, 1], ParameterError, "finite"),
    ([0, 0], [1, np.inf], ParameterError, "finite"),
    ([0, 0, 0], [1, 1], ShapeError, "same length"),
])
def test_uniform_bad_bounds(lo, hi, err, word):
    with pytest.raises(err, match=word):
        Uniform(lo, hi)


def test_prior_shape_errors():
    p = Uniform([0, 0], [1, 1])
    with pytest.raises(ShapeError):
        p.logpdf(np.zeros((3, 3)))
    with pytest.raises(ShapeError):
        Uniform([0, 0], [1, 1], names=["a"])
    with pytest.raises(ParameterError):
        p.sample(-1)


def test_gaussian_prior():
    cov = np.array([[2.0, 0.3], [0.3, 0.5]])
    g = Gaussian([1.0, -1.0], cov)
    x = np.random.default_rng(1).normal(size=(5, 2))
    np.testing.assert_allclose(g.logpdf(x), multivariate_normal([1.0, -1.0], cov).logpdf(x))
    s = g.sample(20000, 3)
    np.testing.assert_allclose(np.cov(s.T), cov, atol=0.06)
    with pytest.raises(ParameterError, match="positive definite"):
        Gaussian([0, 0], [[1, 2], [2, 1]])
    with pytest.raises(ParameterError, match="symmetric"):
        Gaussian([0, 0], [[1, 0.5], [0.1, 1]])
    with pytest.raises(ShapeError):
        Gaussian([0, 0], np.eye(3))


def test_sample_prior_normalised_and_truncated():
    rng = np.random.default_rng(2)
    x = rng.normal([0.5, 0.0], [0.3, 1.0], size=(400, 2))
    sp = SamplePrior(x)
    # integrates to one (midpoint rule over +-6 sd; cell edges fall on the box edge 0.5 below)
    h1, h2 = 6 / 120, 14 / 140
    g1, g2 = np.meshgrid(-2.5 + h1 * (np.arange(120) + 0.5), -7 + h2 * (np.arange(140) + 0.5), indexing="ij")
    pts = np.column_stack([g1.ravel(), g2.ravel()])
    dx = h1 * h2
    assert np.exp(sp.logpdf(pts)).sum() * dx == pytest.approx(1.0, abs=5e-3)
    # truncated to a box that cuts ~half of the mass in theta0
    box = Uniform([0.5, -5], [3, 5])
    spt = SamplePrior(x, support=box)
    s = spt.sample(3000, 4)
    assert s.shape == (3000, 2) and np.all(box.contains(s))
    inside = box.contains(pts)
    assert np.all(spt.logpdf(pts[~inside]) == -np.inf)
    assert np.exp(spt.logpdf(pts[inside])).sum() * dx == pytest.approx(1.0, abs=1e-2)
    # weights: all mass on one cluster
    w = (x[:, 0] > 0.5).astype(float)
    spw = SamplePrior(x, weights=w)
    assert spw.mean()[0] > 0.6
    with pytest.raises(ShapeError):
        SamplePrior(x, weights=np.ones(3))
    with pytest.raises(ParameterError):
        SamplePrior(x, bandwidth=-1.0)


# --------------------------------------------------------------------------- benchmark problems
def test_benchmark_answers_are_consistent():
    bg = B.problem("box_gaussian")
    assert bg.extra["log_evidence_quadrature"] == pytest.approx(bg.log_evidence, abs=1e-10)
    ban = B.problem("banana")
    # truncated mass is below 1 % of the untruncated analytic normaliser
    assert 0 < ban.extra["log_evidence_untruncated"] - ban.log_evidence < 0.01
    lr = B.problem("linear_regression")
    # analytic posterior mean = quadrature of likelihood x prior
    lz, mean, std = B.quadrature_moments(lambda t: lr.log_likelihood(t) + lr.prior.logpdf(t),
                                         lr.mean - 10 * lr.std, lr.mean + 10 * lr.std, n_panels=20)
    assert lz == pytest.approx(lr.log_evidence, abs=1e-9)
    np.testing.assert_allclose(mean, lr.mean, rtol=1e-9)
    np.testing.assert_allclose(std, lr.std, rtol=1e-9)


# --------------------------------------------------------------------------- TMCMC accuracy
@pytest.fixture(scope="module")
def tmcmc_runs():
    out = {}
    for name in PROBLEMS:
        p = B.problem(name)
        out[name] = (p, [tmcmc(p.log_likelihood, p.prior, rng=s) for s in SEEDS])
    return out


@pytest.mark.parametrize("name", PROBLEMS)
def test_tmcmc_evidence_bias_spread_budget(tmcmc_runs, name):
    p, runs = tmcmc_runs[name]
    err = np.array([r.log_evidence - p.log_evidence for r in runs])
    assert abs(err.mean()) < 0.03, err
    assert err.std(ddof=1) < 0.03, err
    assert max(r.n_evaluations for r in runs) <= 30_000
    # the reported standard error is calibrated: within a factor 2 of the measured spread
    se = np.mean([r.log_evidence_error for r in runs])
    assert 0.5 < se / max(err.std(ddof=1), 1e-4) < 2.0 or np.all(np.abs(err) < 3 * se)
    for r in runs:
        assert r.diagnostics["status"] == "completed"
        assert r.diagnostics["betas"][0] == 0.0 and r.diagnostics["betas"][-1] == 1.0
        assert np.all(np.diff(r.diagnostics["betas"]) > 0)


@pytest.mark.parametrize("name", PROBLEMS)
def test_tmcmc_posterior_moments(tmcmc_runs, name):
    p, runs = tmcmc_runs[name]
    z = np.array([(r.mean() - p.mean) / p.std for r in runs])
    assert np.all(np.abs(z.mean(axis=0)) < 0.05), z.mean(axis=0)
    assert np.all(np.abs(z) < 0.15)
    # posterior sd: the banana's theta1 = theta0^2 - 1 + noise is heavy-tailed (chi-square-like, kurtosis
    # ~15), so one seed's sd estimate scatters by ~7 % (measured) and a 10-seed mean by ~2 %: 0.08 there
    sd_ratio = np.mean([r.std() / p.std for r in runs], axis=0)
    np.testing.assert_allclose(sd_ratio, 1.0, atol=0.08 if name == "banana" else 0.03)
    # the TMCMC particles themselves (equal weights) are a posterior sample too
    zp = np.array([(r.diagnostics["particles"].mean(0) - p.mean) / p.std for r in runs])
    assert np.all(np.abs(zp.mean(axis=0)) < 0.1)


def test_tmcmc_acceptance_and_scales(tmcmc_runs):
    p, runs = tmcmc_runs["box_gaussian"]
    for r in runs:
        acc = np.array(r.acceptance_rates)
        assert acc.shape == (r.diagnostics["n_stages"],)
        assert np.all((acc > 0.1) & (acc < 0.5))
        assert len(r.diagnostics["proposal_scales"]) == acc.size
        assert all(n >= 2 for n in r.diagnostics["n_steps"])


def test_tmcmc_tempering_estimator():
    # the thesis' Eq 4.7 product alone: unbiased but noisier; its reported error is the
    # delta-method sum of stage COV^2 / N.  10 seeds, 1000 particles.
    p = B.problem("box_gaussian")
    runs = [tmcmc(p.log_likelihood, p.prior, n_samples=1000, rng=s, evidence="tempering") for s in SEEDS]
    err = np.array([r.log_evidence - p.log_evidence for r in runs])
    se = np.mean([r.log_evidence_error for r in runs])
    assert all(r.weights is None for r in runs)
    assert abs(err.mean()) < 3 * se / math.sqrt(len(err)) + 0.02
    assert err.std(ddof=1) < 3 * se
    # islands: the spread of the island products gives the error
    r = tmcmc(p.log_likelihood, p.prior, n_samples=1000, rng=0, evidence="tempering", n_islands=10)
    assert len(r.diagnostics["log_evidence_islands"]) == 10
    assert abs(r.log_evidence - p.log_evidence) < 4 * r.log_evidence_error


def test_tmcmc_reproducible():
    p = B.problem("banana")
    a = tmcmc(p.log_likelihood, p.prior, rng=123)
    b = tmcmc(p.log_likelihood, p.prior, rng=np.random.default_rng(123))
    assert a.log_evidence == b.log_evidence
    np.testing.assert_array_equal(a.samples, b.samples)


def test_tmcmc_neg_inf_likelihood_region():
    # likelihood zero (-inf) for theta0 < 1: 60 % of the prior samples are dead at stage 0
    prior = Uniform([-5, -5], [5, 5])
    mu, s = np.array([1.5, 0.0]), 0.5

    def ll(t):
        v = norm.logpdf(t[:, 0], mu[0], s) + norm.logpdf(t[:, 1], mu[1], s)
        return np.where(t[:, 0] >= 1.0, v, -np.inf)

    logz = math.log(norm.sf(1.0, mu[0], s)) - math.log(100.0)
    r = tmcmc(ll, prior, rng=0)
    assert r.diagnostics["n_zero_likelihood_stage0"] > 0.5 * 500
    assert abs(r.log_evidence - logz) < 0.03
    assert np.all(r.samples[:, 0] >= 1.0)
    rt = tmcmc(ll, prior, rng=0, n_samples=1000, evidence="tempering")
    assert abs(rt.log_evidence - logz) < 4 * rt.log_evidence_error
    rs = smc(ll, prior, rng=0)
    assert abs(rs.log_evidence - logz) < 4 * rs.log_evidence_error


# --------------------------------------------------------------------------- SMC
@pytest.fixture(scope="module")
def smc_runs():
    out = {}
    for name in PROBLEMS:
        p = B.problem(name)
        out[name] = (p, [smc(p.log_likelihood, p.prior, rng=s) for s in SEEDS])
    return out


@pytest.mark.parametrize("name", PROBLEMS)
def test_smc_evidence_and_means(smc_runs, name):
    p, runs = smc_runs[name]
    err = np.array([r.log_evidence - p.log_evidence for r in runs])
    assert abs(err.mean()) < 0.15, err
    assert err.std(ddof=1) < 0.3
    se = np.mean([r.log_evidence_error for r in runs])
    assert 0.4 < se / err.std(ddof=1) < 2.5  # island error is roughly calibrated
    z = np.array([(r.mean() - p.mean) / p.std for r in runs])
    assert np.all(np.abs(z.mean(axis=0)) < 0.1), z.mean(axis=0)
    assert max(r.n_evaluations for r in runs) <= 30_000
    for r in runs:
        assert r.method == "smc" and r.diagnostics["betas"][-1] == 1.0


def test_smc_with_importance_stage_meets_bar():
    p = B.problem("bimodal")
    runs = [smc(p.log_likelihood, p.prior, rng=s, evidence="importance") for s in range(5)]
    err = np.array([r.log_evidence - p.log_evidence for r in runs])
    assert np.all(np.abs(err) < 0.03)
    assert max(r.n_evaluations for r in runs) <= 30_000


# --------------------------------------------------------------------------- MCMC
@pytest.mark.parametrize("name", ["linear_regression", "box_gaussian"])
def test_mcmc_posterior(name):
    p = B.problem(name)
    runs = [mcmc(p.log_likelihood, p.prior, rng=s) for s in range(5)]
    z = np.array([(r.mean() - p.mean) / p.std for r in runs])
    assert np.all(np.abs(z.mean(axis=0)) < 0.1)
    assert np.all(np.abs(z) < 0.25)
    np.testing.assert_allclose(np.mean([r.std() / p.std for r in runs], axis=0), 1.0, atol=0.05)
    for r in runs:
        assert r.samples.shape == (10000, 2)
        assert len(r.acceptance_rates) == 8
        assert 0.15 < np.mean(r.acceptance_rates) < 0.4
        assert r.ess() > 500
        assert max(r.diagnostics["rhat"]) < 1.05
        assert r.diagnostics["warnings"] == []  # mixed chains: nothing to warn about
        assert r.log_evidence is None and r.log_evidence_error is None


def test_mcmc_warns_when_its_chains_split_between_modes():
    """Two modes of mass 0.3 and 0.7 at (-4, -4) and (4, 4), sd 0.5, uniform prior on [-10, 10]^2.  Random-walk
    chains started in both stay where they started: the pooled sample's mode masses are then the chains' split,
    not the posterior's.  Split R-hat sees chains that disagree; the result must say so (it printed log Z and
    mode masses with no word).  The true masses are exact; the seeds 1-3 put chains in both modes."""
    lo, hi = np.array([-10.0, -10.0]), np.array([10.0, 10.0])

    def loglik(x):
        x = np.atleast_2d(x)
        a = np.log(0.3) + norm.logpdf(x, -4.0, 0.5).sum(axis=1)
        b = np.log(0.7) + norm.logpdf(x, 4.0, 0.5).sum(axis=1)
        return np.logaddexp(a, b)

    prior = Uniform(lo, hi, ("x", "y"))
    split = 0
    for seed in (1, 2, 3):
        r = mcmc(loglik, prior, rng=seed, evidence=True)
        minor = float(r._w()[r.samples.sum(axis=1) < 0].sum())
        if 0.0 < minor < 1.0:  # chains in both modes: the split is the chains', R-hat must show it
            split += 1
            assert max(r.diagnostics["rhat"]) > 1.1
            assert any("chains have not mixed" in w for w in r.diagnostics["warnings"]), (seed, r.diagnostics["rhat"])
    assert split >= 2  # these seeds start chains in both modes (measured: all three)


def test_mcmc_evidence_option_and_initial():
    p = B.problem("linear_regression")
    r = mcmc(p.log_likelihood, p.prior, rng=0, evidence=True)
    assert abs(r.log_evidence - p.log_evidence) < 0.03
    init = np.tile(p.mean, (4, 1))
    r2 = mcmc(p.log_likelihood, p.prior, n_samples=2000, rng=1, n_chains=4, initial=init, burn_in=200)
    assert r2.samples.shape == (2000, 2)
    with pytest.raises(ShapeError):
        mcmc(p.log_likelihood, p.prior, rng=1, n_chains=4, initial=np.zeros((3, 2)))


# --------------------------------------------------------------------------- errors
SAMPLERS = [
    lambda ll, pr, **k: tmcmc(ll, pr, n_samples=100, **k),
    lambda ll, pr, **k: smc(ll, pr, n_samples=100, n_islands=1, **k),
    lambda ll, pr, **k: mcmc(ll, pr, n_samples=100, burn_in=10, **k),
]


@pytest.mark.parametrize("sampler", SAMPLERS)
@pytest.mark.parametrize("bad, word", [
    (lambda t: np.zeros((t.shape[0], 1)), r"shape \(\d+, 1\).*expected \(\d+,\)"),
    (lambda t: 0.0, r"shape \(\).*scalar"),
    (lambda t: np.zeros((t.shape[0], 3)), r"shape \(\d+, 3\).*sum over observations"),
    (lambda t: np.zeros(t.shape[0] + 1), r"expected"),
    (lambda t: ["a"] * t.shape[0], r"does not convert"),
])
def test_wrong_likelihood_shape(sampler, bad, word):
    with pytest.raises(ShapeError, match=word):
        sampler(bad, Uniform([0, 0], [1, 1]), rng=0)


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_all_neg_inf_likelihood(sampler):
    with pytest.raises(ParameterError, match=r"-inf.*zero likelihood"):
        sampler(lambda t: np.full(t.shape[0], -np.inf), Uniform([0, 0], [1, 1]), rng=0)


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_pos_inf_and_nan(sampler):
    with pytest.raises(ParameterError, match=r"\+inf"):
        sampler(lambda t: np.full(t.shape[0], np.inf), Uniform([0, 0], [1, 1]), rng=0)
    ll = _gauss2([0.5, 0.5], 0.2)

    def with_nan(t):
        v = ll(t)
        return np.where(t[:, 0] < 0.1, np.nan, v)
    with pytest.warns(RuntimeWarning, match="NaN"):
        r = sampler(with_nan, Uniform([0, 0], [1, 1]), rng=0)
    assert r.diagnostics["n_nan"] > 0


def test_bad_options():
    ll, pr = _gauss2([0.5, 0.5], 0.2), Uniform([0, 0], [1, 1])
    with pytest.raises(ParameterError, match="n_samples"):
        tmcmc(ll, pr, n_samples=0)
    with pytest.raises(ParameterError, match="resample"):
        tmcmc(ll, pr, resample="stratified")
    with pytest.raises(ParameterError, match="evidence"):
        tmcmc(ll, pr, evidence="harmonic")
    with pytest.raises(ParameterError, match="prior"):
        tmcmc(ll, "uniform")
    with pytest.raises(ParameterError, match="target_ess"):
        smc(ll, pr, target_ess=1.5)
    with pytest.raises(ParameterError, match="n_islands"):
        smc(ll, pr, n_samples=50, n_islands=10)
    with pytest.raises(ParameterError, match="rng"):
        mcmc(ll, pr, rng="seed")
    with pytest.raises(ParameterError, match="callable"):
        tmcmc(None, pr)


# --------------------------------------------------------------------------- progress / cancel
@pytest.mark.parametrize("which", ["tmcmc", "smc", "mcmc"])
def test_progress_and_cancel(which):
    ll, pr = _gauss2([0.5, 0.5], 0.02), Uniform([0, 0], [1, 1])
    f = {"tmcmc": tmcmc, "smc": smc, "mcmc": mcmc}[which]
    seen = []
    r = f(ll, pr, rng=0, progress=lambda frac, msg: seen.append((frac, msg)))
    assert r.diagnostics["status"] == "completed"
    fr = [s[0] for s in seen]
    assert fr[-1] == 1.0 and all(0.0 <= a <= 1.0 for a in fr)
    assert all(isinstance(s[1], str) for s in seen)
    calls = {"n": 0}

    def cancel():
        calls["n"] += 1
        return calls["n"] > 3

    rc = f(ll, pr, rng=0, cancel=cancel)
    assert rc.diagnostics["status"] == "cancelled"
    assert "cancel" in rc.diagnostics["message"]
    assert rc.n_evaluations < r.n_evaluations
    if which != "mcmc":
        assert rc.log_evidence is None
    assert rc.samples.ndim == 2 and rc.samples.shape[1] == 2


# --------------------------------------------------------------------------- Posterior
def test_posterior_weighted_statistics(tmp_path):
    rng = np.random.default_rng(5)
    x = rng.normal(size=(4000, 2)) * [1.0, 2.0] + [3.0, -1.0]
    w = rng.random(4000)
    post = Posterior(samples=x, weights=w, log_evidence=-1.5, log_evidence_error=0.01, n_evaluations=4000,
                     acceptance_rates=[0.3], diagnostics={"note": np.arange(3), "beta": np.float64(1.0)},
                     method="tmcmc", names=("a", "b"))
    wn = w / w.sum()
    np.testing.assert_allclose(post.mean(), wn @ x)
    np.testing.assert_allclose(post.cov(), np.cov(x.T, aweights=w), rtol=1e-2)
    np.testing.assert_allclose(post.std(), np.sqrt(np.diag(post.cov())))
    med = post.quantile(0.5)
    assert med.shape == (2,)
    np.testing.assert_allclose(med, [3.0, -1.0], atol=0.1)
    q = post.quantile([0.1, 0.9])
    assert q.shape == (2, 2)
    lo, hi = post.interval(0.95)
    np.testing.assert_allclose(lo, [3 - 1.96, -1 - 3.92], atol=0.15)
    np.testing.assert_allclose(hi, [3 + 1.96, -1 + 3.92], atol=0.15)
    assert post.ess() == pytest.approx(1 / np.sum(wn ** 2))
    rs = post.resample(1000, 0)
    assert rs.shape == (1000, 2)
    # dict / JSON round trip
    d = post.to_dict()
    back = Posterior.from_dict(json.loads(json.dumps(d)))
    np.testing.assert_allclose(back.samples, x)
    np.testing.assert_allclose(back.weights, wn)
    assert back.log_evidence == -1.5 and back.names == ("a", "b") and back.method == "tmcmc"
    # CSV round trip: columns names..., weight
    path = tmp_path / "post.csv"
    post.to_csv(path)
    header = path.read_text().splitlines()[0]
    assert header == "a,b,weight"
    c = Posterior.from_csv(path)
    np.testing.assert_allclose(c.samples, x)
    np.testing.assert_allclose(c.weights, wn)
    with pytest.raises(ParameterError):
        post.interval(1.5)
    with pytest.raises(ShapeError):
        Posterior(samples=x, weights=np.ones(3))


def test_posterior_unweighted_and_mcmc_ess():
    x = np.random.default_rng(0).normal(size=(500, 2))
    p = Posterior(samples=x)
    assert p.ess() == 500 and p.names == ("theta0", "theta1")
    np.testing.assert_allclose(p.cov(), np.cov(x.T))
    pm = Posterior(samples=x, method="mcmc", diagnostics={"ess": [300.0, 200.0]})
    assert pm.ess() == 200.0


# --------------------------------------------------------------------------- metrics
def test_quality_metrics_thesis_definitions():
    # Eq 4.13-4.14: bias = |mu - e| / e, cov = std / mu, quality = sqrt(bias^2 + cov^2)
    assert metrics.bias(105.0, 100.0) == pytest.approx(0.05)
    assert metrics.cov(10.0, 200.0) == pytest.approx(0.05)
    assert metrics.quality(0.03, 0.04) == pytest.approx(0.05)
    q = metrics.quality_metrics(np.array([517.2, 2555.8]), np.array([28.55, 241.3]), np.array([500.0, 2500.0]))
    np.testing.assert_allclose(q["cov"], [28.55 / 517.2, 241.3 / 2555.8])
    np.testing.assert_allclose(q["quality"], np.hypot(q["bias"], q["cov"]))
    x = np.random.default_rng(0).normal(10.0, 1.0, size=(20000, 1))
    assert metrics.cov(samples=x)[0] == pytest.approx(0.1, rel=0.03)
    assert metrics.bias(0.0, 0.0) == 0.0 and metrics.bias(1.0, 0.0) == np.inf


def test_ess_and_acceptance():
    rng = np.random.default_rng(1)
    iid = rng.normal(size=(4, 5000, 1))
    assert metrics.effective_sample_size(iid)[0] == pytest.approx(20000, rel=0.1)
    rho = 0.9
    ar = np.zeros((4, 20000))
    e = rng.normal(size=(4, 20000))
    for t in range(1, 20000):
        ar[:, t] = rho * ar[:, t - 1] + e[:, t]
    expected = 80000 * (1 - rho) / (1 + rho)
    assert metrics.effective_sample_size(ar[:, :, None])[0] == pytest.approx(expected, rel=0.15)
    assert metrics.split_rhat(iid)[0] == pytest.approx(1.0, abs=0.01)
    stuck = np.stack([rng.normal(0, 1, 1000), rng.normal(5, 1, 1000)])[:, :, None]
    assert metrics.split_rhat(stuck)[0] > 2.0
    assert metrics.acceptance_rate(np.array([True, False, True, True])) == 0.75
    chain = np.array([[0.0], [0.0], [1.0], [1.0], [2.0]])
    assert metrics.acceptance_rate(chain) == 0.5
    assert metrics.kish_ess(np.ones(10)) == pytest.approx(10)


# --------------------------------------------------------------------------- likelihood helpers
def test_gaussian_likelihood_eq_4_3():
    x = np.linspace(0, 1, 7)
    y = 2.0 * x + 0.5
    model = lambda xx, th: th[:, :1] * xx[None, :] + th[:, 1:2]
    L = GaussianLikelihood(model, x, y, sigma=0.1)
    th = np.array([[2.0, 0.5], [1.0, 0.0]])
    expect = [np.sum(norm.logpdf(y, model(x, th[i:i + 1])[0], 0.1)) for i in range(2)]
    np.testing.assert_allclose(L(th), expect)
    with pytest.raises(ParameterError):
        GaussianLikelihood(model, x, y, sigma=0.0)
    bad = GaussianLikelihood(lambda xx, th: np.zeros((th.shape[0], 3)), x, y, 0.1)
    with pytest.raises(ShapeError, match="one prediction per observation"):
        bad(th)
    v = vectorize(lambda t: -float(np.sum(t ** 2)))
    np.testing.assert_allclose(v(th), -np.sum(th ** 2, axis=1))
    # end to end: the regression slope and intercept are recovered
    r = tmcmc(L, Uniform([0, -1], [4, 2]), rng=0)
    np.testing.assert_allclose(r.mean(), [2.0, 0.5], atol=0.05)


@pytest.mark.parametrize("which", ["tmcmc", "smc", "mcmc"])
def test_never_evaluates_outside_box_and_results_serialise(which):
    # a likelihood peaked at the corner of the box: many proposals fall outside and must be rejected
    # without evaluating the likelihood (prior logpdf = -inf there)
    prior = Uniform([0, 0], [1, 1])
    base = _gauss2([0.02, 0.98], 0.05)

    def ll(t):
        assert np.all(prior.contains(t)), "likelihood evaluated outside the prior box"
        return base(t)

    f = {"tmcmc": tmcmc, "smc": smc, "mcmc": mcmc}[which]
    r = f(ll, prior, rng=3)
    assert np.all(prior.contains(r.samples))
    d = json.loads(json.dumps(r.to_dict()))
    assert d["method"] == which and d["n_evaluations"] == r.n_evaluations
    assert Posterior.from_dict(d).samples.shape == r.samples.shape


def test_row_sums_of_the_mixture_fits_are_numpys_bit_for_bit():
    """``row_sum`` (issue #13: the Gaussian-mixture EM of the importance-sampling evidence summed its short rows
    with ``np.sum(axis=1)``, ten times slower than column additions) equals ``np.sum(a, axis=1)`` exactly for 1 to
    20 columns, values spanning 30 orders of magnitude with both signs, -inf and NaN included, so that the
    evidence of every identification is unchanged."""
    from flutterlab.inference._mixture import row_sum

    rng = np.random.default_rng(3)
    for K in range(1, 21):
        for trial in range(20):
            a = rng.normal(size=(300, K)) * 10.0 ** rng.uniform(-15, 15, (300, K))
            if trial % 4 == 0:
                a[rng.integers(300, size=5), rng.integers(K, size=5)] = -np.inf
            if trial % 7 == 0:
                a[rng.integers(300), rng.integers(K)] = np.nan
            assert np.array_equal(row_sum(a), np.sum(a, axis=1), equal_nan=True), (K, trial)
    assert row_sum(np.zeros((4, 0))).shape == (4,)
