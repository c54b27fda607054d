"""The surrogate contract: every registered surrogate passes scikit-learn's estimator checks
(``sklearn.utils.estimator_checks.parametrize_with_checks``) where they apply, and the
surrogate-specific clauses below.

Checks expected to fail, and why (``EXPECTED_FAILED``; they run as xfail, so a fix shows up):

* ``check_fit1d``: a 1-D ``X`` is accepted as ``n`` samples of ONE input (``(n,) -> (n, 1)``),
  the package's convention for one-parameter designs (a 1-D ``Y`` is likewise one output);
  scikit-learn wants 1-D ``X`` rejected.
* ``check_non_transformer_estimators_n_iter``: there is ``max_iter`` (the cap of each L-BFGS-B
  run of the hyperparameter fit) but no single iteration count ``n_iter_`` to report: the fit
  runs ``1 + n_restarts`` optimisations.

Non-finite *outputs* follow the documented ``nan_policy`` (rows dropped by default); the checks
feed non-finite *inputs*, which raise as they ask.  ``check_array_api_input`` skips itself unless
``SCIPY_ARRAY_API`` is set (the estimator works on NumPy arrays only).

Surrogate clauses (every registered class): ``fit`` returns self; ``predict(X)`` gives the mean
and ``predict(X, return_std=True)`` the pair ``(mean, std)`` of one shape, ``std >= 0``, the
same mean; 1-D ``Y`` gives 1-D results, ``(n, p)`` gives ``(m, p)``; at the training inputs the
latent std is below 1e-3 of the output scale (the GP interpolates; measured ~1e-5); the same
``random_state`` gives identical predictions after ``clone``; ``get_params`` / ``set_params``
round-trip.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

from flutterlab.errors import ParameterError
from flutterlab.surrogate.registry import get_surrogate, is_surrogate, register_surrogate, surrogate_names

EXPECTED_FAILED = {
    "check_fit1d": "1-D X is one input variable by the package's convention (see the module docstring)",
    "check_non_transformer_estimators_n_iter": "max_iter caps each L-BFGS-B run; there is no single n_iter_",
}

ESTIMATORS = [get_surrogate(name, random_state=0) for name in surrogate_names()]


@parametrize_with_checks(ESTIMATORS, expected_failed_checks=lambda est: EXPECTED_FAILED)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


@pytest.fixture(params=surrogate_names())
def name(request):
    return request.param


def _design(n=30, d=2, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0.0, 1.0, (n, d))
    Y = np.column_stack([np.sin(3 * X[:, 0]) + X[:, 1] ** 2, np.cos(2 * X[:, 1]) - X[:, 0]])
    return X, Y


def test_fit_predict_contract(name):
    X, Y = _design()
    est = get_surrogate(name, random_state=0)
    assert is_surrogate(est)
    assert est.fit(X, Y) is est
    Xt = np.random.default_rng(1).uniform(0.0, 1.0, (7, 2))
    mean = est.predict(Xt)
    m2, std = est.predict(Xt, return_std=True)
    assert mean.shape == m2.shape == std.shape == (7, 2)
    np.testing.assert_array_equal(mean, m2)
    assert np.all(std >= 0) and np.all(np.isfinite(std))
    # interpolation: tiny latent std at the training inputs
    _, s_train = est.predict(X, return_std=True)
    assert np.all(s_train < 1e-3 * Y.std(axis=0))
    # 1-D output in, 1-D results out
    e1 = get_surrogate(name, random_state=0).fit(X, Y[:, 0])
    m1, s1 = e1.predict(Xt, return_std=True)
    assert m1.shape == s1.shape == (7,)


def test_same_random_state_same_predictions(name):
    X, Y = _design(seed=3)
    a = get_surrogate(name, random_state=5, n_restarts=1).fit(X, Y)
    b = clone(a).fit(X, Y)
    Xt = np.random.default_rng(2).uniform(0.0, 1.0, (5, 2))
    for ra, rb in zip(a.predict(Xt, return_std=True), b.predict(Xt, return_std=True)):
        np.testing.assert_array_equal(ra, rb)


def test_params_round_trip(name):
    est = get_surrogate(name)
    params = est.get_params()
    assert "random_state" in params
    est.set_params(nu=1.5, random_state=3)
    assert est.get_params()["nu"] == 1.5 and est.get_params()["random_state"] == 3
    other = get_surrogate(est, nu=0.5)
    assert other is not est and other.get_params()["nu"] == 0.5 and est.get_params()["nu"] == 1.5
    assert get_surrogate(est) is est
    assert isinstance(get_surrogate(type(est)), type(est))


def test_registry_errors():
    with pytest.raises(ParameterError, match="must be one of"):
        get_surrogate("polynomial-chaos")
    with pytest.raises(ParameterError, match="already registered"):
        register_surrogate("kriging", type(get_surrogate("kriging")))
    with pytest.raises(ParameterError, match="estimator class"):
        register_surrogate("thing", object)
    with pytest.raises(ParameterError, match="estimator"):
        get_surrogate(42)
