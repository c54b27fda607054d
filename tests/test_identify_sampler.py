"""A user-written sampler runs from ``Identification(..., sampler=MySampler())`` (issue #11).

The runs are a closed-form stand-in for HBM branches (``V = 15 + g(theta) + 40 A``, one well at
``C``), so the scheme runs in seconds; the sampler is resolved once with
:func:`flutterlab.inference.registry.get_sampler` (a name, a :class:`Sampler` or a callable).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp

from flutterlab.errors import ParameterError
from flutterlab.execution import get_executor
from flutterlab.identify import Identification, Observations
from flutterlab.inference import Posterior, tmcmc
from flutterlab.inference.registry import Sampler

C, R = np.array([0.3, -0.2]), 0.5


def one_well_branch(item):
    """Closed-form run with the keys of flutterlab.identify.runs.hbm_branch."""
    t = np.array([item["params"]["Ka2"], item["params"]["Ka3"]])
    A = np.linspace(0.001, 0.06, 40)
    V = 15.0 + np.sum((t - C) ** 2) / R ** 2 + 40.0 * A
    return {"V": V, "amp": A, "mu_max": np.full(A.size, 0.5), "stable": np.ones(A.size, bool),
            "omega": np.full(A.size, 20.0), "status": "amplitude reached", "message": "closed form",
            "n_points": A.size, "hopf_V": 15.0, "wall_time_s": 0.0}


def _ident(sampler, **kw):
    A = np.array([0.01, 0.02, 0.03, 0.04])
    obs = Observations(V=15.0 + 40.0 * A, amplitude=A, stable=np.ones(4, bool), dof="h")
    return Identification("rig-cfg1", "h", ("Ka2", "Ka3"), {"Ka2": (-1, 1), "Ka3": (-1, 1)}, obs, method="sdb",
                          sampler=sampler, sigma=0.05, seed=3, executor=get_executor("serial"),
                          run_function=one_well_branch, mirror=False, stability_weight=0.0, v_max=40.0,
                          n_increment=20, n_validation=10, max_train=60, min_train=20, n_band_samples=100, **kw)


class PriorImportance(Sampler):
    """Importance sampling with the prior as proposal (weights = likelihood), evidence = mean likelihood."""

    name = "prior-importance"
    default_samples = 3000

    def __init__(self):
        self.calls = []

    def __call__(self, log_likelihood, prior, n_samples=1000, rng=None, progress=None, cancel=None, **options):
        self.calls.append({"n_samples": n_samples, **options})
        gen = np.random.default_rng(rng)
        x = prior.sample(int(n_samples), gen)
        ll = np.asarray(log_likelihood(x), dtype=float)
        if progress is not None:
            progress(1.0, "importance weights")
        w = np.exp(ll - np.max(ll))
        return Posterior(samples=x, weights=w, log_evidence=float(logsumexp(ll) - np.log(x.shape[0])),
                         method=self.name, names=getattr(prior, "names", ()),
                         diagnostics={"status": "completed", "ess": float(w.sum() ** 2 / np.sum(w ** 2))})


class WrappedTMCMC(Sampler):
    """The built-in TMCMC behind a user's own object."""

    name = "my-tmcmc"

    def __call__(self, log_likelihood, prior, n_samples=1000, rng=None, progress=None, cancel=None, **options):
        return tmcmc(log_likelihood, prior, n_samples=n_samples, rng=rng, progress=progress, cancel=cancel, **options)


def test_user_sampler_object_gives_a_posterior():
    mine = PriorImportance()
    res = _ident(mine).run()
    assert mine.calls and mine.calls[0]["n_samples"] == 3000  # its own default population
    assert res.sampler == "prior-importance" and res.summary()["sampler"] == "prior-importance"
    post = res.posterior
    assert post is not None and post.method == "prior-importance"
    m = post.mean()
    assert np.all(np.abs(m - C) < 0.25), m  # the well's centre, inside the prior
    assert np.all(post.std() > 0) and np.isfinite(res.last.log_evidence)
    for j in range(2):
        assert res.last.ci95_low[j] < C[j] < res.last.ci95_high[j]


def test_sampler_object_wrapping_tmcmc_matches_the_name():
    by_name = _ident("tmcmc", n_samples=300).run()
    by_object = _ident(WrappedTMCMC(), n_samples=300).run()
    np.testing.assert_array_equal(by_name.posterior.samples, by_object.posterior.samples)
    assert by_name.last.log_evidence == by_object.last.log_evidence
    assert by_object.sampler == "my-tmcmc"


def test_plain_callable_sampler_and_bad_samplers():
    seen = []

    def my_sampler(log_likelihood, prior, n_samples=1000, rng=None, progress=None, cancel=None, **options):
        seen.append(n_samples)
        return tmcmc(log_likelihood, prior, n_samples=n_samples, rng=rng, progress=progress, cancel=cancel)

    res = _ident(my_sampler, n_samples=200).run()
    assert seen and set(seen) == {200} and res.sampler == "my_sampler" and res.posterior is not None
    with pytest.raises(ParameterError, match="sampler"):
        _ident("nuts")
    with pytest.raises(ParameterError, match="instance"):
        _ident(PriorImportance)
