"""Tests of sampling, Kriging surrogates, branch features and the Algorithm 1 loop."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.gaussian_process import GaussianProcessRegressor

from flutterlab.errors import ParameterError, ShapeError
from flutterlab.sampling import latin_hypercube
from flutterlab.surrogate import (
    MultiOutputKriging,
    StabilitySurrogate,
    amplitude_grid_features,
    arclength_features,
    iter_training,
    probability_stable,
    rrms,
    train_surrogate,
)
from flutterlab.surrogate.kriging import _SharedKernelGPR

BRANIN_LO, BRANIN_HI = [-5.0, 0.0], [10.0, 15.0]


def branin(X):
    x1, x2 = X[:, 0], X[:, 1]
    b, c, t = 5.1 / (4 * np.pi**2), 5 / np.pi, 1 / (8 * np.pi)
    return (x2 - b * x1**2 + c * x1 - 6) ** 2 + 10 * (1 - t) * np.cos(x1) + 10


def sin_products(X, p=8):
    a = np.linspace(0.0, 1.0, p)
    return np.sin(3 * X[:, [0]] + a) * np.cos(2 * X[:, [1]] * (1 + a)) + 3 * a + 1


# ---------------------------------------------------------------- sampling
def test_lhs_stratified_and_reproducible():
    X = latin_hypercube([0.0, 10.0, -1.0], [1.0, 20.0, 1.0], 16, np.random.default_rng(3))
    assert X.shape == (16, 3)
    lo, hi = np.array([0.0, 10.0, -1.0]), np.array([1.0, 20.0, 1.0])
    U = (X - lo) / (hi - lo)
    for j in range(3):  # exactly one point in each of the 16 strata per dimension
        assert sorted(np.floor(U[:, j] * 16).astype(int)) == list(range(16))
    Y = latin_hypercube(lo, hi, 16, np.random.default_rng(3))
    np.testing.assert_array_equal(X, Y)
    Z = latin_hypercube(lo, hi, 16, np.random.default_rng(4))
    assert not np.allclose(X, Z)


@pytest.mark.parametrize(
    "lower, upper, n",
    [([0, 1], [1], 3), ([1.0], [1.0], 3), ([0.0], [np.nan], 3), ([0.0], [1.0], 0), ([0.0], [1.0], 2.5), ([], [], 2)],
)
def test_lhs_validation(lower, upper, n):
    with pytest.raises(ParameterError):
        latin_hypercube(lower, upper, n, np.random.default_rng(0))


# ---------------------------------------------------------------- kriging
def test_fast_likelihood_matches_sklearn():
    rng = np.random.default_rng(0)
    X = rng.random((30, 3))
    Y = np.c_[np.sin(4 * X[:, 0]), np.cos(3 * X[:, 1]) * X[:, 2], X[:, 1] ** 2]
    for nu in (0.5, 1.5, 2.5, np.inf, 1.2):
        k = MultiOutputKriging(nu=nu)._make_kernel(np.array([0.3, 0.5, 0.7]))
        ref = GaussianProcessRegressor(k, optimizer=None).fit(X, Y)
        fast = _SharedKernelGPR(k, optimizer=None).fit(X, Y)
        theta = k.theta + 0.1
        l1, g1 = ref.log_marginal_likelihood(theta, eval_gradient=True)
        l2, g2 = fast.log_marginal_likelihood(theta, eval_gradient=True)
        assert l2 == pytest.approx(l1, rel=1e-10, abs=1e-8)
        np.testing.assert_allclose(g2, g1, rtol=1e-8, atol=1e-8)


def test_kriging_reproduces_branin():
    rng = np.random.default_rng(1)
    X = latin_hypercube(BRANIN_LO, BRANIN_HI, 60, rng)
    Xt = latin_hypercube(BRANIN_LO, BRANIN_HI, 400, rng)
    model = MultiOutputKriging(random_state=0).fit(X, branin(X))
    assert model.predict(Xt).shape == (400,)  # 1-D target -> 1-D predictions
    assert rrms(branin(Xt), model.predict(Xt)) < 0.02


def test_kriging_multi_output_shapes_and_accuracy():
    rng = np.random.default_rng(2)
    X = latin_hypercube([0, 0], [1, 1], 80, rng)
    Xt = rng.random((300, 2))
    model = MultiOutputKriging(random_state=0).fit(X, sin_products(X))
    mean, std = model.predict(Xt, return_std=True)
    assert mean.shape == std.shape == (300, 8)
    assert rrms(sin_products(Xt), mean) < 1e-3
    # one shared GP std, scaled per output
    ratio = std / model.y_scale_
    np.testing.assert_allclose(ratio, np.repeat(ratio[:, [0]], 8, axis=1), rtol=1e-10)
    assert model.length_scale_.shape == (2,)


def test_std_zero_at_training_points_and_grows_away():
    rng = np.random.default_rng(3)
    X = latin_hypercube([0, 0], [1, 1], 25, rng)
    Y = sin_products(X, p=3)
    model = MultiOutputKriging(random_state=0).fit(X, Y)
    _, s_train = model.predict(X, return_std=True)
    assert np.all(s_train < 1e-3 * model.y_scale_)
    # moving away from a training point the std grows monotonically
    x0 = X[np.argmin(np.linalg.norm(X - 0.5, axis=1))]
    direction = np.array([0.6, 0.8])
    steps = np.array([0.0, 0.01, 0.03, 0.1, 1.0, 3.0, 10.0])
    _, s_path = model.predict(x0 + steps[:, None] * direction, return_std=True)
    assert np.all(np.diff(s_path[:, 0]) > 0)
    # far away it approaches the prior std sqrt(C) * scale
    np.testing.assert_allclose(s_path[-1], np.sqrt(model.constant_value_) * model.y_scale_, rtol=0.05)


def test_coverage_on_held_out_points():
    rng = np.random.default_rng(4)
    X = latin_hypercube(BRANIN_LO, BRANIN_HI, 40, rng)
    Xt = latin_hypercube(BRANIN_LO, BRANIN_HI, 500, rng)
    model = MultiOutputKriging(random_state=0).fit(X, branin(X))
    mean, std = model.predict(Xt, return_std=True)
    z = np.abs(mean - branin(Xt)) / std
    cover95 = np.mean(z < 1.96)
    cover50 = np.mean(z < 0.674)
    assert 0.85 <= cover95 <= 1.0
    assert 0.3 <= cover50 <= 1.0


def test_nan_policies():
    rng = np.random.default_rng(5)
    X = latin_hypercube([0, 0], [1, 1], 50, rng)
    Y = sin_products(X, p=4)
    Y_nan = Y.copy()
    Y_nan[:8, 3] = np.nan  # runs that did not reach the last grid point
    Y_nan[8:10, :] = np.nan  # failed runs
    Xt = rng.random((100, 2))
    drop = MultiOutputKriging(random_state=0).fit(X, Y_nan)
    assert drop.n_dropped_ == 10 and drop.n_train_ == 40
    assert rrms(sin_products(Xt, p=4), drop.predict(Xt)) < 1e-2
    imp = MultiOutputKriging(random_state=0, nan_policy="impute").fit(X, Y_nan)
    assert imp.n_train_ == 50
    pred = imp.predict(Xt)
    assert np.all(np.isfinite(pred))
    assert rrms(sin_products(Xt, p=4), pred) < 1e-2
    with pytest.raises(ParameterError):
        MultiOutputKriging(nan_policy="raise").fit(X, Y_nan)
    with pytest.raises(ParameterError):
        MultiOutputKriging().fit(X, np.full((50, 2), np.nan))
    # a grid point no run reached: that column is left out and predicted NaN
    Y_col = Y.copy()
    Y_col[:, 0] = np.nan
    Y_col[:5, 2] = np.nan
    m = MultiOutputKriging(random_state=0).fit(X, Y_col)
    assert list(m.output_mask_) == [False, True, True, True] and m.n_dropped_ == 5
    mean, std = m.predict(Xt, return_std=True)
    assert np.all(np.isnan(mean[:, 0])) and np.all(np.isnan(std[:, 0]))
    assert rrms(sin_products(Xt, p=4)[:, 1:], mean[:, 1:]) < 1e-2 and np.all(std[:, 1:] >= 0)


def test_kriging_is_an_sklearn_estimator():
    model = MultiOutputKriging(nu=1.5, n_restarts=1, random_state=7)
    params = model.get_params()
    assert params["nu"] == 1.5 and params["n_restarts"] == 1
    other = clone(model)
    assert other.get_params() == params and not hasattr(other, "alpha_")
    X = np.random.default_rng(0).random((12, 2))
    assert model.fit(X, X.sum(axis=1)) is model
    with pytest.raises(ShapeError):
        model.predict(np.zeros((3, 3)))
    with pytest.raises(ShapeError):
        MultiOutputKriging().fit(X, np.zeros((11, 1)))


def test_probability_stable():
    assert probability_stable(1.0, 0.1) == pytest.approx(0.5)
    assert probability_stable(0.8, 0.1) == pytest.approx(0.9772498680518208)
    assert probability_stable(1.2, 0.1) == pytest.approx(1 - 0.9772498680518208)
    p = probability_stable(np.array([0.9, 1.1, 1.0, np.nan]), np.array([0.0, 0.0, 0.0, 0.1]))
    np.testing.assert_array_equal(p[:3], [1.0, 0.0, 0.5])
    assert np.isnan(p[3])
    with pytest.raises(ParameterError):
        probability_stable(1.0, -1.0)


def test_stability_surrogate():
    rng = np.random.default_rng(6)
    X = latin_hypercube([0, 0], [1, 1], 40, rng)
    grid = np.linspace(0, 1, 5)
    mu = 0.7 + 0.6 * X[:, [0]] + 0.1 * grid  # unstable where x0 > 0.5 - grid/6
    model = StabilitySurrogate(random_state=0).fit(X, mu)
    p = model.predict_proba_stable(np.array([[0.1, 0.5], [0.9, 0.5]]))
    assert p.shape == (2, 5)
    assert np.all(p[0] > 0.99) and np.all(p[1] < 0.01)


# ---------------------------------------------------------------- features
def _subcritical_branch(n):
    """Amplitude rises monotonically; V falls to a fold at amp=1/3 then rises."""
    t = np.linspace(0.0, 1.0, n) ** 1.5
    amp = 0.2 * t
    V = 10.0 - 4.0 * t + 6.0 * t**2
    mu = 1.0 + 0.9 * (1.0 / 3.0 - t)  # unstable (>1) before the fold, stable after
    return V, amp, mu


def test_amplitude_grid_features_known_answers():
    V, amp, mu = _subcritical_branch(400)
    grid = np.array([0.0, 0.02, 0.2 / 3, 0.1, 0.2, 0.25])
    Vg, mg = amplitude_grid_features(V, amp, mu, grid)
    t = grid / 0.2
    exact_V = 10.0 - 4.0 * t + 6.0 * t**2
    exact_mu = 1.0 + 0.9 * (1.0 / 3.0 - t)
    np.testing.assert_allclose(Vg[:5], exact_V[:5], atol=2e-4)
    np.testing.assert_allclose(mg[:5], exact_mu[:5], atol=1e-9)
    assert np.isnan(Vg[5]) and np.isnan(mg[5])  # beyond the branch's reach
    assert mg[2] == pytest.approx(1.0)  # fold = change of stability


def test_amplitude_grid_features_uses_monotone_part_only():
    amp = np.array([0.0, 0.1, 0.2, 0.3, 0.25, 0.35])
    V = np.array([10.0, 9.0, 9.5, 11.0, 12.0, 13.0])
    mu = np.array([1.2, 1.1, 0.9, 0.8, 0.7, 0.6])
    Vg, mg = amplitude_grid_features(V, amp, mu, [0.05, 0.3, 0.32])
    np.testing.assert_allclose(Vg[:2], [9.5, 11.0])
    np.testing.assert_allclose(mg[:2], [1.15, 0.8])
    assert np.isnan(Vg[2])
    # failed points (NaN) end the usable branch
    Vn = V.copy()
    Vn[2] = np.nan
    Vg, _ = amplitude_grid_features(Vn, amp, mu, [0.05, 0.15])
    assert Vg[0] == pytest.approx(9.5) and np.isnan(Vg[1])
    with pytest.raises(ShapeError):
        amplitude_grid_features(V, np.c_[amp, amp], mu, [0.1])
    Vd, _ = amplitude_grid_features(V, np.c_[2 * amp, amp], mu, [0.05], dof=1)  # column of one DoF
    assert Vd[0] == pytest.approx(9.5)
    with pytest.raises(ShapeError):
        amplitude_grid_features(V[:-1], amp, mu, [0.1])


def test_arclength_features_independent_of_point_density():
    f_coarse = arclength_features(*_subcritical_branch(60), n=50)
    f_fine = arclength_features(*_subcritical_branch(600), n=50)
    for a, b in zip(f_coarse, f_fine):
        assert a.shape == (50,)
        np.testing.assert_allclose(a, b, atol=2e-3 * np.ptp(b))
    V_s, amp_s, mu_s = f_fine
    V, amp, mu = _subcritical_branch(600)
    assert V_s[0] == pytest.approx(V[0]) and V_s[-1] == pytest.approx(V[-1])
    assert amp_s[0] == pytest.approx(0.0) and amp_s[-1] == pytest.approx(0.2)
    assert np.all(np.diff(amp_s) > 0)


def test_arclength_features_straight_line():
    # Along a straight line in normalised coordinates s is proportional to
    # each coordinate, so the features are exactly linear.
    V = np.linspace(10.0, 12.0, 7)
    amp = np.linspace(0.0, 0.1, 7)
    mu = np.linspace(1.2, 0.8, 7)
    V_s, amp_s, mu_s = arclength_features(V, amp, mu, n=11)
    s = np.linspace(0, 1, 11)
    np.testing.assert_allclose(V_s, 10 + 2 * s, atol=1e-12)
    np.testing.assert_allclose(amp_s, 0.1 * s, atol=1e-12)
    np.testing.assert_allclose(mu_s, 1.2 - 0.4 * s, atol=1e-12)
    V_l, _, _ = arclength_features(V, amp, mu, n=11, kind="linear", V_scale=1.0, amp_scale=0.1)
    np.testing.assert_allclose(V_l, 10 + 2 * s, atol=1e-12)
    nan = arclength_features([10.0], [0.0], [1.0], n=5)
    assert all(np.all(np.isnan(a)) for a in nan)
    with pytest.raises(ParameterError):
        arclength_features(V, amp, mu, n=1)


# ---------------------------------------------------------------- Algorithm 1
def test_training_loop_converges_on_smooth_function():
    calls = []

    def run_batch(thetas):
        calls.append(len(thetas))
        return sin_products(thetas, p=5)

    states = []
    res = train_surrogate(
        run_batch, [0, 0], [1, 1], 10, n_validation=30, accuracy=1e-3, rng=0, progress=lambda f, m: states.append((f, m))
    )
    assert res.converged and res.status == "converged"
    assert calls[0] == 40  # validation + first increment in one batch
    assert all(c == 10 for c in calls[1:])
    n_train = [h[0] for h in res.history]
    assert n_train == list(range(10, 10 * len(n_train) + 1, 10))
    assert len(states) == len(res.history) >= 2
    assert all(0 <= f <= 1 and isinstance(m, str) for f, m in states) and states[-1][0] == 1.0
    assert abs(res.history[-1][1] - res.history[-2][1]) <= 1e-3
    assert res.history[-1][1] < 0.02
    assert res.mean_std.shape == (5,) and np.all(res.mean_std > 0)
    assert res.X_train.shape == (n_train[-1], 2) and res.X_val.shape == (30, 2)
    assert res.n_runs == n_train[-1] + 30
    Xt = np.random.default_rng(9).random((50, 2))
    assert rrms(sin_products(Xt, p=5), res.surrogate.predict(Xt)) < 0.02


def test_training_loop_is_reproducible():
    f = lambda th: sin_products(th, p=3)  # noqa: E731
    a = train_surrogate(f, [0, 0], [1, 1], 8, accuracy=1e-3, rng=np.random.default_rng(11))
    b = train_surrogate(f, [0, 0], [1, 1], 8, accuracy=1e-3, rng=np.random.default_rng(11))
    assert a.history == b.history
    np.testing.assert_array_equal(a.X_train, b.X_train)


def test_training_loop_limits_and_generator():
    rough = lambda th: np.sin(40 * th[:, :1]) * np.cos(37 * th[:, 1:2])  # noqa: E731
    res = train_surrogate(rough, [0, 0], [1, 1], 5, accuracy=0.0, max_train=15, rng=1)
    assert res.status == "max_train" and not res.converged
    assert res.history[-1][0] == 15
    gen = iter_training(rough, [0, 0], [1, 1], 5, accuracy=0.0, max_train=50, rng=1, cancel=lambda: True)
    states = list(gen)
    assert states[-1].status == "cancelled" and len(states) == 1
    with pytest.raises(ParameterError):
        train_surrogate(rough, [0, 0], [1, 1], 0)
