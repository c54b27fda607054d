"""The sampler contract: every registered sampler and a user-written :class:`Sampler` pass it.

Each implementation runs at its registered population and options (``SamplerSpec``), with a
fixed seed, on closed-form problems of :mod:`flutterlab.inference.benchmarks`:

* ``linear_regression`` (conjugate normal: evidence and moments analytic) and ``box_gaussian``
  (a correlated Gaussian cut by the box prior: evidence from the normal CDF).  Both are
  unimodal, so the random-walk MCMC is held to the same bar (tests/test_inference.py leaves
  it out of the bimodal problems for that reason).

Tolerances, and why (single seed; tests/test_inference.py measures the spread over 10 seeds):

* log-evidence within ``max(EVIDENCE_FLOOR, 4 * log_evidence_error)`` nats of the exact value:
  the sampler's own standard error (TMCMC's importance stage: spread <= 0.01 nats measured;
  SMC's island error: spread 0.11-0.19 nats, calibrated to within a factor 2.5), with a floor of
  0.1 nats for estimators whose error is (nearly) zero by chance;
* posterior means within MEAN_TOL = 0.25 true posterior sd (per-seed errors measured below
  0.15 sd for TMCMC, ~0.1 sd RMS for SMC, below 0.25 sd for MCMC, whose ESS is ~1000);
* posterior sd within SD_TOL = 20 % (measured within 3-8 % for TMCMC and 5 % for MCMC on average).

The other clauses hold exactly: the same seed gives identical samples and evidence; a
likelihood of the wrong shape raises :class:`ShapeError`, one returning +inf or only -inf
raises :class:`ParameterError`, as does ``n_samples = 0``; ``progress`` is called as
``(fraction, message)`` with fractions in [0, 1] ending at 1; ``cancel()`` returning True stops
the run with the package's cancellation convention for samplers: a Posterior whose
``diagnostics["status"]`` is ``"cancelled"`` (no exception), after fewer evaluations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

from flutterlab.errors import ParameterError, ShapeError
from flutterlab.inference import Posterior, Uniform
from flutterlab.inference import benchmarks as B
from flutterlab.inference.registry import Sampler, get_sampler, sampler_names

EVIDENCE_FLOOR = 0.1
MEAN_TOL = 0.25
SD_TOL = 0.2
SEED = 0


class PriorImportance(Sampler):
    """A user-written sampler: self-normalised importance sampling from the prior.

    Evidence ``log mean L`` over the prior draws, its standard error by the delta method
    (``sd(L) / (sqrt(n) mean L)``); progress and cancel are checked between batches.
    """

    name = "prior-importance"
    default_samples = 20000

    def __call__(self, log_likelihood, prior, n_samples=20000, rng=None, progress=None, cancel=None,
                 batch: int = 2000):
        if not (isinstance(n_samples, (int, np.integer)) and n_samples >= 2):
            raise ParameterError(f"parameter 'n_samples' must be an integer >= 2, got {n_samples!r}")
        rng = np.random.default_rng(rng)
        theta = prior.sample(int(n_samples), rng)
        ll = np.full(len(theta), -np.inf)
        status, done = "completed", 0
        for i in range(0, len(theta), batch):
            if cancel is not None and cancel():
                status = "cancelled"
                break
            rows = theta[i:i + batch]
            v = np.asarray(log_likelihood(rows), dtype=float)
            if v.shape != (len(rows),):
                raise ShapeError(f"log_likelihood returned shape {v.shape}; expected ({len(rows)},)")
            if np.any(np.isposinf(v)):
                raise ParameterError("log_likelihood returned +inf")
            ll[i:i + batch] = np.where(np.isnan(v), -np.inf, v)
            done = i + len(rows)
            if progress is not None:
                progress(done / len(theta), f"{done} of {len(theta)} prior draws")
        theta, ll = theta[:done], ll[:done]
        if done == 0 or not np.any(np.isfinite(ll)):
            if status == "cancelled":
                return Posterior(theta[:1] if done else prior.sample(1, rng), None, None, None, done,
                                 diagnostics={"status": status, "message": "cancelled before any draw"},
                                 method=self.name, names=prior.names)
            raise ParameterError("every prior draw has -inf log-likelihood (zero likelihood)")
        lz = float(logsumexp(ll) - math.log(done))
        w = np.exp(ll - ll.max())
        err = float(np.std(w) / (math.sqrt(done) * np.mean(w)))
        finished = status == "completed"
        return Posterior(theta, w, lz if finished else None, err if finished else None, done,
                         diagnostics={"status": status, "message": "" if finished else f"cancelled after {done} draws"},
                         method=self.name, names=prior.names)


IMPLEMENTATIONS = [*sampler_names(), PriorImportance()]
IDS = [s if isinstance(s, str) else s.name for s in IMPLEMENTATIONS]


def _run(sampler, log_likelihood, prior, **kw):
    spec = get_sampler(sampler)
    opts = {"n_samples": spec.default_samples, **spec.default_options, **kw}
    return spec.fn(log_likelihood, prior, **opts)


def _small(sampler):
    """A small population for the checks that do not measure accuracy."""
    return {"mcmc": {"n_samples": 200, "burn_in": 20, "evidence": False}}.get(get_sampler(sampler).name,
                                                                              {"n_samples": 200})


def _gauss2(mu, sd):
    mu = np.asarray(mu, float)
    return lambda t: -0.5 * np.sum(((t - mu) / sd) ** 2, axis=1)


@pytest.fixture(scope="module", params=IMPLEMENTATIONS, ids=IDS)
def sampler(request):
    return request.param


@pytest.fixture(scope="module")
def accuracy_runs(sampler):
    runs = {}
    for name in ("linear_regression", "box_gaussian"):
        p = B.problem(name)
        runs[name] = (p, _run(sampler, p.log_likelihood, p.prior, rng=SEED))
    return runs


@pytest.mark.parametrize("name", ["linear_regression", "box_gaussian"])
def test_evidence_on_closed_form_problems(accuracy_runs, name):
    p, r = accuracy_runs[name]
    assert r.diagnostics["status"] == "completed"
    assert r.log_evidence is not None and math.isfinite(r.log_evidence)
    assert r.log_evidence_error is not None and r.log_evidence_error >= 0
    tol = max(EVIDENCE_FLOOR, 4 * r.log_evidence_error)
    assert abs(r.log_evidence - p.log_evidence) < tol, (r.log_evidence, p.log_evidence, tol)


@pytest.mark.parametrize("name", ["linear_regression", "box_gaussian"])
def test_moments_on_closed_form_problems(accuracy_runs, name):
    p, r = accuracy_runs[name]
    z = (r.mean() - p.mean) / p.std
    assert np.all(np.abs(z) < MEAN_TOL), z
    np.testing.assert_allclose(r.std() / p.std, 1.0, atol=SD_TOL)
    assert r.samples.shape[1] == 2 and r.n_evaluations > 0


def test_same_seed_same_samples(sampler):
    p = B.problem("box_gaussian")
    a = _run(sampler, p.log_likelihood, p.prior, rng=7, **_small(sampler))
    b = _run(sampler, p.log_likelihood, p.prior, rng=np.random.default_rng(7), **_small(sampler))
    np.testing.assert_array_equal(a.samples, b.samples)
    assert (a.weights is None) == (b.weights is None)
    if a.weights is not None:
        np.testing.assert_array_equal(a.weights, b.weights)
    assert a.log_evidence == b.log_evidence
    c = _run(sampler, p.log_likelihood, p.prior, rng=8, **_small(sampler))
    assert not np.array_equal(a.samples, c.samples)


@pytest.mark.parametrize("bad", [
    lambda t: np.zeros((t.shape[0], 1)),
    lambda t: np.zeros((t.shape[0], 3)),
    lambda t: np.zeros(t.shape[0] + 1),
    lambda t: 0.0,
], ids=["column", "per-observation", "one-too-many", "scalar"])
def test_wrong_shape_likelihood(sampler, bad):
    with pytest.raises(ShapeError):
        _run(sampler, bad, Uniform([0, 0], [1, 1]), rng=0, **_small(sampler))


def test_non_finite_likelihood(sampler):
    pr = Uniform([0, 0], [1, 1])
    with pytest.raises(ParameterError, match=r"\+inf"):
        _run(sampler, lambda t: np.full(t.shape[0], np.inf), pr, rng=0, **_small(sampler))
    with pytest.raises(ParameterError, match="zero likelihood"):
        _run(sampler, lambda t: np.full(t.shape[0], -np.inf), pr, rng=0, **_small(sampler))


@pytest.mark.parametrize("n", [0, -5, 2.5])
def test_bad_n_samples(sampler, n):
    with pytest.raises(ParameterError, match="n_samples"):
        _run(sampler, _gauss2([0.5, 0.5], 0.2), Uniform([0, 0], [1, 1]), rng=0, **{**_small(sampler), "n_samples": n})


def test_progress_and_cancel(sampler):
    ll, pr = _gauss2([0.5, 0.5], 0.05), Uniform([0, 0], [1, 1])
    seen = []
    r = _run(sampler, ll, pr, rng=0, progress=lambda frac, msg: seen.append((frac, msg)))
    assert r.diagnostics["status"] == "completed"
    assert seen, "progress was never called"
    fr = [f for f, _ in seen]
    assert all(isinstance(f, float) and 0.0 <= f <= 1.0 for f in fr), fr
    assert fr[-1] == 1.0
    assert all(isinstance(m, str) for _, m in seen)
    calls = {"n": 0}

    def cancel():
        calls["n"] += 1
        return calls["n"] > 3

    rc = _run(sampler, ll, pr, rng=0, cancel=cancel)
    assert rc.diagnostics["status"] == "cancelled"
    assert "cancel" in rc.diagnostics["message"]
    assert rc.n_evaluations < r.n_evaluations
    assert isinstance(rc, Posterior) and rc.samples.ndim == 2


def test_user_sampler_is_resolved_like_a_builtin():
    spec = get_sampler(PriorImportance())
    assert spec.name == "prior-importance" and spec.default_samples == 20000
    with pytest.raises(ParameterError, match="instance"):
        get_sampler(PriorImportance)
